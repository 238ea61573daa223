"""Connection strings in pymavlink's vocabulary: ``KIND:HOST:PORT`` or a serial ``DEVICE[,BAUD]``.

HOST is an IPv4 address, an IPv6 address in brackets (``tcp:[::1]:5760``) or a host name. Each
side says which kinds it serves (the link all of pymavlink's, the emulator a TCP server and UDP
outputs) and gets an ``Endpoint`` or a ``ConnectionStringError`` whose one line names the string
and what is wrong with it.
"""
from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from typing import Collection, Mapping

NETWORK_KINDS = ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")
SERIAL = "serial"
ALL_KINDS = NETWORK_KINDS + (SERIAL,)
DEFAULT_BAUD = 115200
MAX_PORT = 65535

_HOSTNAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                       r"(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*\.?$")
_SERIAL = re.compile(r"^((?:/dev/|COM)[^,\s]+)(?:,(\d+))?$")


class ConnectionStringError(ValueError):
    """A connection string that names no endpoint this side can open."""


@dataclass(frozen=True)
class Endpoint:
    """A checked connection string: ``kind`` is its scheme or ``serial``; an IPv6 ``host`` is
    without its brackets."""

    text: str
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    @property
    def ipv6(self) -> bool:
        return ":" in self.host


def is_host(host: str) -> bool:
    """An IPv4 or IPv6 address that can exist, or a host name (RFC 1123) whose last label is not
    all digits (RFC 3696 2: so 256.1.1.1 is a bad address, not a name)."""
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        pass
    return bool(_HOSTNAME.match(host)) and not host.rstrip(".").rsplit(".", 1)[-1].isdigit()


def parse_connection(spec: str, *, kinds: Collection[str] = ALL_KINDS,
                     aliases: Mapping[str, str] | None = None,
                     lowest_port: Mapping[str, int] | None = None,
                     default_host: str | None = None) -> Endpoint:
    """``spec`` as an Endpoint of one of ``kinds``; ConnectionStringError otherwise.

    ``aliases`` maps further schemes onto one of ``kinds`` (the Endpoint has the kind it maps to);
    ``lowest_port`` per kind (default 1; 0 lets a listener take any free port); ``default_host``
    stands for an empty HOST (None: a host is required)."""
    if not isinstance(spec, str):
        raise ConnectionStringError(f"connection string {spec!r}: expected text such as tcp:127.0.0.1:5760")
    if "://" in spec:
        raise ConnectionStringError(f"connection string {spec!r}: use the form udpin:0.0.0.0:14550 "
                                    "or tcp:127.0.0.1:5760, not a URL")
    aliases = aliases or {}
    serial = _SERIAL.match(spec)
    if serial and SERIAL in kinds:
        baud = int(serial.group(2)) if serial.group(2) else DEFAULT_BAUD
        if baud <= 0:
            raise ConnectionStringError(f"connection string {spec!r}: baud rate must be positive")
        return Endpoint(text=spec, kind=SERIAL, device=serial.group(1), baud=baud)
    scheme, _, rest = spec.partition(":")
    kind = aliases.get(scheme, scheme)
    parts = _host_and_port(rest)
    if parts is None or kind not in kinds or kind == SERIAL:
        raise ConnectionStringError(f"connection string {spec!r}: expected {_expected(kinds)}")
    host, port_text = parts
    if not (port_text.isascii() and port_text.isdigit()):
        raise ConnectionStringError(f"connection string {spec!r}: port {port_text!r} is not a number")
    port = int(port_text)
    lowest = (lowest_port or {}).get(kind, 1)
    if not lowest <= port <= MAX_PORT:
        raise ConnectionStringError(f"connection string {spec!r}: port {port} out of range {lowest}..{MAX_PORT}")
    if not host:
        if default_host is None:
            raise ConnectionStringError(f"connection string {spec!r}: no host before the port")
        host = default_host
    elif not is_host(host):
        raise ConnectionStringError(
            f"connection string {spec!r}: host {host!r} is neither an IP address nor a host name")
    return Endpoint(text=spec, kind=kind, host=host, port=port)


def _host_and_port(rest: str) -> tuple[str, str] | None:
    """(host, port text) of ``HOST:PORT`` or ``[IPv6]:PORT``; None if it has neither shape."""
    if rest.startswith("["):
        host, close, port_text = rest[1:].partition("]:")
        return (host, port_text) if close and ":" in host else None
    if rest.count(":") != 1:
        return None
    host, _, port_text = rest.partition(":")
    return host, port_text


def _expected(kinds: Collection[str]) -> str:
    named = [f"{k}:HOST:PORT" for k in kinds if k != SERIAL]
    if SERIAL in kinds:
        named.append("a serial device[,baud]")
    return " or ".join(named) if len(named) < 3 else ", ".join(named[:-1]) + " or " + named[-1]
