"""Seeded fault injection for one direction of a link: loss, duplication, reordering, latency with
jitter, and byte corruption, in the emulator's simulated time.

A transport pushes every outgoing (or incoming) frame into a ``FaultyChannel`` and delivers what
``pop_due`` returns. With the default ``FaultConfig`` the channel is a pass-through, so the same code
path runs with and without faults.
"""
from __future__ import annotations

import argparse
import heapq
import random
from dataclasses import dataclass, fields
from typing import Callable

from sitl.cli_checks import finite_float


@dataclass(frozen=True)
class FaultConfig:
    """Probabilities per frame, and delays in milliseconds of simulated time."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    corrupt: float = 0.0

    def __post_init__(self) -> None:
        for name, (low, high) in RANGES.items():
            value = getattr(self, name)
            if not low <= value <= high:
                raise ValueError(f"fault {name} must be in [{low:g}, {high:g}], got {value}")

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self))


# The one statement of each fault's range (FaultConfig and the command line both check it).
RANGES = {"loss": (0.0, 1.0), "duplicate": (0.0, 1.0), "reorder": (0.0, 1.0), "corrupt": (0.0, 1.0),
          "latency_ms": (0.0, 60_000.0), "jitter_ms": (0.0, 60_000.0)}

# A reordered frame is held back by this much more than the largest ordinary delay, so that at
# least the next frame overtakes it.
_REORDER_HOLD_S = 0.03


class FaultyChannel:
    """One direction of a link with faults. Not thread-safe: one owner pushes and pops."""

    def __init__(self, config: FaultConfig, *, seed: int, now: Callable[[], float]):
        self.config = config
        self._rng = random.Random(seed)
        self._now = now
        self._queue: list[tuple[float, int, bytes]] = []
        self._counter = 0
        self.stats = {"pushed": 0, "lost": 0, "duplicated": 0, "reordered": 0, "corrupted": 0}

    def push(self, frame: bytes) -> None:
        self.stats["pushed"] += 1
        config = self.config
        if not config.active:
            self._schedule(self._now(), frame)
            return
        if self._rng.random() < config.loss:
            self.stats["lost"] += 1
            return
        copies = 1
        if self._rng.random() < config.duplicate:
            self.stats["duplicated"] += 1
            copies = 2
        for _ in range(copies):
            self._schedule(self._now() + self._delay_s(), self._maybe_corrupt(frame))

    def pop_due(self) -> list[bytes]:
        """Frames whose delivery time has come, in delivery order."""
        now = self._now()
        due = []
        while self._queue and self._queue[0][0] <= now:
            due.append(heapq.heappop(self._queue)[2])
        return due

    def pending(self) -> int:
        return len(self._queue)

    def _delay_s(self) -> float:
        config = self.config
        delay_ms = config.latency_ms + self._rng.uniform(-config.jitter_ms, config.jitter_ms)
        delay_s = max(0.0, delay_ms) / 1000.0
        if self._rng.random() < config.reorder:
            self.stats["reordered"] += 1
            delay_s += (config.latency_ms + config.jitter_ms) / 1000.0 + _REORDER_HOLD_S
        return delay_s

    def _maybe_corrupt(self, frame: bytes) -> bytes:
        if not frame or self._rng.random() >= self.config.corrupt:
            return frame
        self.stats["corrupted"] += 1
        data = bytearray(frame)
        index = self._rng.randrange(len(data))
        data[index] ^= 1 << self._rng.randrange(8)
        return bytes(data)

    def _schedule(self, due_s: float, frame: bytes) -> None:
        self._counter += 1
        heapq.heappush(self._queue, (due_s, self._counter, frame))


# -- both directions of one emulator link ---------------------------------------------------------

_MAGIC_V1, _MAGIC_V2 = 0xFE, 0xFD
_SIGNED = 0x01


class FrameSplitter:
    """Cuts a byte stream into whole MAVLink 1/2 frames by their headers alone (no CRC check, so
    a frame corrupted later by a channel still reaches the real parser, which drops it). Bytes
    before a start marker are discarded."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        buf = self._buf
        buf += data
        out = []
        while buf:
            if buf[0] not in (_MAGIC_V1, _MAGIC_V2):
                start = min((i for i in (buf.find(_MAGIC_V1), buf.find(_MAGIC_V2)) if i >= 0), default=-1)
                if start < 0:
                    buf.clear()
                    break
                del buf[:start]
            if len(buf) < 3:
                break
            if buf[0] == _MAGIC_V2:
                size = 12 + buf[1] + (13 if buf[2] & _SIGNED else 0)
            else:
                size = 8 + buf[1]
            if len(buf) < size:
                break
            out.append(bytes(buf[:size]))
            del buf[:size]
        return out

    def take_rest(self) -> bytes:
        """The bytes of an unfinished frame (when switching back to pass-through)."""
        rest, self._buf = bytes(self._buf), bytearray()
        return rest


@dataclass(frozen=True)
class LinkFaultConfig:
    """Faults per direction: ``up`` is client -> vehicle, ``down`` is vehicle -> client."""

    up: FaultConfig = FaultConfig()
    down: FaultConfig = FaultConfig()
    seed: int = 0

    @property
    def active(self) -> bool:
        return self.up.active or self.down.active


class LinkFaults:
    """Both directions of one emulator link through a :class:`FaultyChannel` each.

    The transport hands outgoing frames to :meth:`outgoing` and received bytes to :meth:`incoming`
    instead of writing/parsing them, and calls :meth:`release` on every poll: it returns the
    frames now due out to the peer and the bytes now due in to the vehicle's parser. When no fault
    is configured and nothing is queued, both pass straight through (same timing as no faults).
    """

    def __init__(self, config: LinkFaultConfig, *, index: int, now: Callable[[], float]) -> None:
        seed = config.seed * 1009 + index * 2
        self.up = FaultyChannel(config.up, seed=seed, now=now)
        self.down = FaultyChannel(config.down, seed=seed + 1, now=now)
        self._splitter = FrameSplitter()

    def configure(self, config: LinkFaultConfig) -> None:
        """Change the faults of a running link (e.g. cut it: loss=1 both ways)."""
        self.up.config, self.down.config = config.up, config.down

    def outgoing(self, frame: bytes) -> bytes | None:
        """A frame the vehicle sends: returned to write now, or None when it is held back."""
        if not self.down.config.active and not self.down.pending():
            return frame
        self.down.push(frame)
        return None

    def incoming(self, data: bytes) -> bytes:
        """Bytes from the peer: returned to parse now (pass-through), or b"" when held back."""
        if not self.up.config.active and not self.up.pending():
            return self._splitter.take_rest() + data
        for frame in self._splitter.feed(data):
            self.up.push(frame)
        return b""

    def release(self) -> tuple[list[bytes], bytes]:
        """(frames due out to the peer, bytes due in to the vehicle) in simulated time."""
        return self.down.pop_due(), b"".join(self.up.pop_due())

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        return {"up": dict(self.up.stats), "down": dict(self.down.stats)}


class FaultInjector:
    """The emulator's fault injection: a :class:`LinkFaults` on every link, all reconfigurable at
    once while running (``set(LinkFaultConfig(...))``, e.g. to cut the link in flight)."""

    def __init__(self, config: LinkFaultConfig, *, now: Callable[[], float]) -> None:
        self.config = config
        self._now = now
        self._links: list = []

    def attach(self, link) -> None:
        link.faults = LinkFaults(self.config, index=len(self._links), now=self._now)
        self._links.append(link)

    def set(self, config: LinkFaultConfig) -> None:
        self.config = config
        for link in self._links:
            link.faults.configure(config)

    def cut(self) -> None:
        """Lose everything both ways (a radio out of range)."""
        self.set(LinkFaultConfig(FaultConfig(loss=1.0), FaultConfig(loss=1.0), self.config.seed))

    def stats(self) -> list[dict[str, dict[str, int]]]:
        return [link.faults.stats for link in self._links]


# -- command line (habc-sitl) ------------------------------------------------------------------------

_OPTIONS = (("loss", "probability a frame is lost"), ("duplicate", "probability a frame arrives twice"),
            ("reorder", "probability a frame is held back behind later ones"),
            ("latency-ms", "added delay, ms of simulated time"), ("jitter-ms", "uniform +- delay spread, ms"),
            ("corrupt", "probability one bit of a frame is flipped"))


def add_fault_arguments(parser) -> None:
    """--loss --duplicate --reorder --latency-ms --jitter-ms --corrupt (both directions) and the
    same with -up (client -> vehicle) or -down (vehicle -> client) for one direction."""
    group = parser.add_argument_group(
        "fault injection", "seeded by --seed, delays in simulated time; each option also exists for one "
        "direction only: --loss-up (client to vehicle), --loss-down (vehicle to client), ...")
    for name, text in _OPTIONS:
        check = finite_float(*RANGES[name.replace("-", "_")])
        group.add_argument(f"--{name}", type=check, default=0.0, metavar="X", help=f"{text} (both ways)")
        for way in ("up", "down"):
            group.add_argument(f"--{name}-{way}", type=check, default=None, metavar="X",
                               help=argparse.SUPPRESS)


def faults_from_args(args) -> tuple[FaultConfig, FaultConfig]:
    """(up, down) from the parsed options; ValueError names a value out of range."""
    result = []
    for way in ("up", "down"):
        values = {}
        for name, _ in _OPTIONS:
            attr = name.replace("-", "_")
            specific = getattr(args, f"{attr}_{way}", None)
            values[attr] = getattr(args, attr) if specific is None else specific
        result.append(FaultConfig(**values))
    return result[0], result[1]
