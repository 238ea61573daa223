"""Telemetry log in pymavlink's .tlog format: each frame preceded by an 8-byte big-endian
microsecond timestamp (readable by mavlogdump.py and MAVExplorer)."""
from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import Callable


class TlogWriter:
    """Append every frame, in both directions, with a timestamp in simulated time.

    The timestamp is the wall-clock time at start plus simulated seconds since boot, so a log
    recorded at ``--speedup 50`` replays with the vehicle's own time line.
    """

    def __init__(self, path: str | Path, sim_now: Callable[[], float]) -> None:
        self._file = open(path, "wb")
        self._sim_now = sim_now
        self._epoch_s = time.time()
        self._lock = threading.Lock()

    def write(self, frame: bytes) -> None:
        usec = int((self._epoch_s + self._sim_now()) * 1e6)
        with self._lock:
            if not self._file.closed:
                self._file.write(struct.pack(">Q", usec) + bytes(frame))

    def close(self) -> None:
        with self._lock:
            self._file.close()
