"""The flight battery: a drain model with current from the flight phase and voltage sagging with
the charge used. Its failsafe levels are the personality's (``BatteryRules``, sitl/failsafes.py)."""
from __future__ import annotations

from dataclasses import dataclass

from sitl.physics import State

IDLE_CURRENT_A = 0.3      # disarmed: the electronics
GROUND_CURRENT_A = 1.5    # armed on the ground: motors at idle
HOVER_CURRENT_A = 14.0


@dataclass
class Battery:
    """Charge used so far and the last current drawn."""

    cells: int
    capacity_mah: float
    consumed_mah: float = 0.0
    current_a: float = 0.0
    v_full_cell: float = 4.2
    v_empty_cell: float = 3.5

    @property
    def remaining_pct(self) -> float:
        if self.capacity_mah <= 0:
            return 100.0
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / self.capacity_mah))

    @property
    def voltage_v(self) -> float:
        frac = self.remaining_pct / 100.0
        cell = self.v_empty_cell + (self.v_full_cell - self.v_empty_cell) * frac
        return max(self.cells * cell - 0.01 * self.current_a, 0.0)

    def step(self, dt: float, current_a: float) -> None:
        self.current_a = current_a
        self.consumed_mah += current_a * dt / 3.6


def flight_current_a(*, armed: bool, landed: bool, state: State) -> float:
    """The current drawn in this phase: more with speed and with climbing."""
    if not armed:
        return IDLE_CURRENT_A
    if landed:
        return GROUND_CURRENT_A
    return HOVER_CURRENT_A + 0.15 * state.ground_speed_m_s ** 2 + 3.0 * max(-state.vd_m_s, 0)
