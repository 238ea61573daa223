"""Sockets in pymavlink's connection-string vocabulary: a TCP server and UDP outputs.

Each connected peer is a ``Link`` with its own MAVLink parser, its own sequence numbers and its
own telemetry intervals (like an ArduPilot serial channel or a PX4 mavlink instance).
``Transport`` owns the sockets and is polled by the server loop; it never calls the vehicle
except through the ``on_message`` callback handed to ``poll``.
"""
from __future__ import annotations

import logging
import selectors
import socket
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavwire.endpoints import Endpoint, parse_connection

log = logging.getLogger(__name__)

MAX_PENDING_BYTES = 2_000_000  # a TCP client that stops reading loses telemetry, not the vehicle


def parse_endpoint(spec: str) -> Endpoint:
    """``tcp:HOST:PORT`` (listen; port 0: any free port) or ``udpout:HOST:PORT`` (port 1..65535);
    HOST is an IPv4 address, an IPv6 address in brackets (``tcp:[::1]:5760``) or a host name, empty
    for 127.0.0.1. ``tcpin`` reads as tcp, ``udp`` as udpout. Raise ValueError naming the string."""
    return parse_connection(spec, kinds=("tcp", "udpout"), aliases={"tcpin": "tcp", "udp": "udpout"},
                            lowest_port={"tcp": 0}, default_host="127.0.0.1")


def _family(host: str) -> int:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


class Link:
    """One peer: parses its bytes, encodes what the vehicle sends it."""

    def __init__(self, name: str, sysid: int, compid: int, writer: Callable[[bytes], None],
                 tap: Callable[[bytes], None] | None = None) -> None:
        self.name = name
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self._writer = writer
        self._tap = tap
        self.closed = False
        self.streams: dict[int, float] = {}      # msgid -> interval_s (telemetry.py fills it)
        self.next_due: dict[int, float] = {}
        self.peer_sysid: int | None = None       # last ground station seen on this link
        self.faults = None                       # sitl.faults.LinkFaults (set by Transport.on_new_link)

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        if self.closed:
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        if self._tap is not None:
            self._tap(buf)
        if self.faults is not None:
            buf = self.faults.outgoing(buf)
            if buf is None:
                return  # held back by fault injection; Transport.poll releases it
        self._writer(buf)

    def parse(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """Frames in ``data``; garbage and bad CRCs are dropped, never raised."""
        if self.faults is not None:
            data = self.faults.incoming(data)
            if not data:
                return []
        return self._parse_now(data)

    def release_faults(self) -> list[mavlink2.MAVLink_message]:
        """Fault injection: write the frames now due out, parse and return the messages now due in."""
        out, data = self.faults.release()
        for buf in out:
            if not self.closed:
                self._writer(buf)
        return self._parse_now(data) if data else []

    def _parse_now(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # a malformed frame must never stop the vehicle
            log.debug("%s: unparsable bytes dropped (%s)", self.name, exc)
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return []
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        if self._tap is not None:
            for m in good:
                self._tap(m.get_msgbuf())
        return good


class _TcpClient:
    def __init__(self, sock: socket.socket, link_factory: Callable[..., Link], name: str) -> None:
        self.sock = sock
        self.pending = bytearray()
        self.link = link_factory(name, self._write)

    def _write(self, buf: bytes) -> None:
        if self.pending:
            if len(self.pending) + len(buf) <= MAX_PENDING_BYTES:
                self.pending += buf
            return
        try:
            sent = self.sock.send(buf)
        except BlockingIOError:
            sent = 0
        except OSError:
            self.link.closed = True
            return
        if sent < len(buf):
            self.pending += buf[sent:]

    def flush(self) -> None:
        if not self.pending:
            return
        try:
            sent = self.sock.send(self.pending)
        except BlockingIOError:
            return
        except OSError:
            self.link.closed = True
            return
        del self.pending[:sent]


class Transport:
    """All sockets of one emulator; ``poll`` reads what arrived and hands each message on."""

    def __init__(self, *, sysid: int, compid: int, tap: Callable[[bytes], None] | None = None) -> None:
        self._sysid = sysid
        self._compid = compid
        self._tap = tap
        self._sel = selectors.DefaultSelector()
        self._listeners: list[socket.socket] = []
        self._clients: dict[socket.socket, _TcpClient] = {}
        self._udp: dict[socket.socket, tuple[Link, tuple[str, int]]] = {}
        self.tcp_port: int | None = None
        self.on_new_link: Callable[[Link], None] | None = None  # e.g. fault injection, signing

    # -- set-up ------------------------------------------------------------------------------------
    def _new_link(self, name: str, writer: Callable[[bytes], None]) -> Link:
        link = Link(name, self._sysid, self._compid, writer, self._tap)
        if self.on_new_link is not None:
            self.on_new_link(link)
        return link

    def listen_tcp(self, host: str, port: int) -> int:
        sock = socket.socket(_family(host), socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(8)
        sock.setblocking(False)
        self._sel.register(sock, selectors.EVENT_READ, "listen")
        self._listeners.append(sock)
        bound = sock.getsockname()[1]
        if self.tcp_port is None:
            self.tcp_port = bound
        return bound

    def add_udpout(self, host: str, port: int) -> Link:
        sock = socket.socket(_family(host), socket.SOCK_DGRAM)
        if _family(host) == socket.AF_INET6:
            bind_host = "::1" if host == "::1" else ""
        else:
            bind_host = "127.0.0.1" if host.startswith("127.") or host == "localhost" else ""
        sock.bind((bind_host, 0))
        sock.setblocking(False)
        target = (host, port)

        def write(buf: bytes, sock=sock, target=target) -> None:
            try:
                sock.sendto(buf, target)
            except OSError:
                pass  # nobody listening yet: UDP telemetry is fire-and-forget

        link = self._new_link(f"udpout:{host}:{port}", write)
        self._udp[sock] = (link, target)
        self._sel.register(sock, selectors.EVENT_READ, "udp")
        return link

    def open(self, spec: str) -> None:
        ep = parse_endpoint(spec)
        if ep.kind == "tcp":
            self.listen_tcp(ep.host, ep.port)
        else:
            self.add_udpout(ep.host, ep.port)

    # -- running -----------------------------------------------------------------------------------
    @property
    def links(self) -> list[Link]:
        return [c.link for c in self._clients.values()] + [link for link, _ in self._udp.values()]

    def poll(self, timeout_s: float,
             on_message: Callable[[mavlink2.MAVLink_message, Link], None]) -> int:
        """Serve every socket that is readable within ``timeout_s`` (one read each); returns how
        many were (0: nothing was waiting)."""
        for client in list(self._clients.values()):
            client.flush()
            if client.link.closed:
                self._drop(client.sock)
        ready = self._sel.select(timeout_s)
        for key, _ in ready:
            sock = key.fileobj
            if key.data == "listen":
                self._accept(sock)
            elif key.data == "tcp":
                self._read_tcp(sock, on_message)
            else:
                self._read_udp(sock, on_message)
        for link in self.links:
            if link.faults is not None and not link.closed:
                for msg in link.release_faults():
                    on_message(msg, link)
        return len(ready)

    def _accept(self, sock: socket.socket) -> None:
        try:
            conn, addr = sock.accept()
        except OSError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _TcpClient(conn, self._new_link, f"tcp:{addr[0]}:{addr[1]}")
        self._clients[conn] = client
        self._sel.register(conn, selectors.EVENT_READ, "tcp")
        log.info("client connected %s", client.link.name)

    def _read_tcp(self, sock, on_message) -> None:
        client = self._clients.get(sock)
        if client is None:
            return
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(sock)
            return
        for msg in client.link.parse(data):
            on_message(msg, client.link)

    def _read_udp(self, sock, on_message) -> None:
        link, _ = self._udp[sock]
        while True:
            try:
                data, _addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP port unreachable reported on a connected-less socket
            for msg in link.parse(data):
                on_message(msg, link)

    def _drop(self, sock) -> None:
        client = self._clients.pop(sock, None)
        if client is not None:
            client.link.closed = True
            log.info("client disconnected %s", client.link.name)
        try:
            self._sel.unregister(sock)
        except (KeyError, ValueError):
            pass
        sock.close()

    def close(self) -> None:
        for sock in list(self._clients):
            self._drop(sock)
        for sock in self._listeners + list(self._udp):
            try:
                self._sel.unregister(sock)
            except (KeyError, ValueError):
                pass
            sock.close()
        self._listeners.clear()
        self._udp.clear()
        self._sel.close()
