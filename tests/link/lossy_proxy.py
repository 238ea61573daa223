"""A TCP proxy that loses, duplicates, reorders and delays whole MAVLink frames in both directions
(sitl.faults.FaultyChannel per direction), between a client and the emulator's TCP port."""
from __future__ import annotations

import select
import socket
import threading
import time
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.faults import FaultConfig, FaultyChannel


class LossyProxy:
    def __init__(self, upstream_port: int, config: FaultConfig, *, seed: int = 1):
        self.upstream_port = upstream_port
        self.config = config
        self.seed = seed
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.frames = 0
        self.error: Exception | None = None
        # Drop everything, both ways, from the first message of the vehicle's for which this is true.
        self.cut_on: Callable[[object], bool] | None = None
        self.cut = False
        # Drop each message for which this is true (the message, True if it comes from the vehicle).
        self.drop: Callable[[object, bool], bool] | None = None

    def __enter__(self) -> "LossyProxy":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        self.server.close()

    def _run(self) -> None:
        self.server.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except socket.timeout:
                continue
            upstream = socket.create_connection(("127.0.0.1", self.upstream_port))
            try:
                self._pump(client, upstream)
            except Exception as error:  # noqa: BLE001 - a test helper: say why the link dropped
                self.error = error
                import traceback
                traceback.print_exc()
            client.close()
            upstream.close()

    def _pump(self, client: socket.socket, upstream: socket.socket) -> None:
        now = time.monotonic
        channels = {client: FaultyChannel(self.config, seed=self.seed, now=now),
                    upstream: FaultyChannel(self.config, seed=self.seed + 1, now=now)}
        parsers = {s: mavlink2.MAVLink(None) for s in channels}
        for p in parsers.values():
            p.robust_parsing = True
        other = {client: upstream, upstream: client}
        while not self._stop.is_set():
            readable, _, _ = select.select([client, upstream], [], [], 0.005)
            for sock in readable:
                data = sock.recv(65536)
                if not data:
                    return
                for msg in parsers[sock].parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        self.frames += 1
                        if sock is upstream and self.cut_on is not None and self.cut_on(msg):
                            self.cut = True
                        if self.drop is not None and self.drop(msg, sock is upstream):
                            continue
                        channels[sock].push(bytes(msg.get_msgbuf()))
            for sock, channel in channels.items():
                for frame in channel.pop_due():
                    if self.cut:
                        continue  # the radio link is gone: nothing gets through either way
                    try:
                        other[sock].sendall(frame)
                    except OSError:
                        return
