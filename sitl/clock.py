"""Simulated time for the emulator.

Simulated time advances in fixed ticks (``tick_s``). In real-time mode the server runs the ticks
that are due according to the wall clock multiplied by ``speedup``; in lockstep mode only
``advance()`` moves time, so a test drives the vehicle deterministically. Everything the vehicle
reports (time_boot_ms, dynamics, timeouts) uses this clock, never the wall clock.
"""
from __future__ import annotations

import time


class SimClock:
    """Seconds since boot in simulated time, advanced one tick at a time."""

    def __init__(self, *, tick_s: float = 0.02, speedup: float = 1.0) -> None:
        if not tick_s > 0:
            raise ValueError(f"tick_s must be > 0, got {tick_s}")
        if not speedup >= 0:
            raise ValueError(f"speedup must be >= 0 (0 = lockstep), got {speedup}")
        self.tick_s = tick_s
        self.speedup = speedup
        self._ticks = 0
        self._wall_anchor = time.monotonic()
        self._sim_anchor = 0.0

    @property
    def lockstep(self) -> bool:
        return self.speedup == 0

    def now(self) -> float:
        """Simulated seconds since boot."""
        return self._ticks * self.tick_s

    def now_ms(self) -> int:
        return int(round(self.now() * 1000.0))

    def advance(self) -> float:
        """Move on by one tick; returns the new time."""
        self._ticks += 1
        return self.now()

    # -- real-time pacing -------------------------------------------------------------------------
    def ticks_due(self, max_ticks: int = 200) -> int:
        """How many ticks the wall clock says are due now (real-time mode; 0 in lockstep).

        If the simulation falls more than ``max_ticks`` behind, the anchor is moved so that the
        emulator slows down instead of trying to catch up forever.
        """
        if self.lockstep:
            return 0
        target = self._sim_anchor + (time.monotonic() - self._wall_anchor) * self.speedup
        due = int((target - self.now()) / self.tick_s + 1e-9)
        if due > max_ticks:
            self.reanchor()
            return max_ticks
        return max(due, 0)

    def wall_until_next_tick(self) -> float:
        """Wall seconds until the next tick is due (real-time mode)."""
        if self.lockstep:
            return 0.05
        next_sim = self.now() + self.tick_s
        next_wall = self._wall_anchor + (next_sim - self._sim_anchor) / self.speedup
        return max(0.0, next_wall - time.monotonic())

    def reanchor(self) -> None:
        self._wall_anchor = time.monotonic()
        self._sim_anchor = self.now()
