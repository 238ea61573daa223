"""Seeded fault injection for one direction of a link: loss, duplication, reordering, latency with
jitter, and byte corruption, in the emulator's simulated time.

A transport pushes every outgoing (or incoming) frame into a ``FaultyChannel`` and delivers what
``pop_due`` returns. With the default ``FaultConfig`` the channel is a pass-through, so the same code
path runs with and without faults.
"""
from __future__ import annotations

import heapq
import random
from dataclasses import dataclass, fields
from typing import Callable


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
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"fault {name} must be in [0, 1], got {value}")
        for name in ("latency_ms", "jitter_ms"):
            value = getattr(self, name)
            if not 0.0 <= value <= 60_000.0:
                raise ValueError(f"fault {name} must be in [0, 60000] ms, got {value}")

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self))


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
