"""The vehicle's failsafes: geofence breach, ground-station loss, low and critical battery.

Each check runs once a tick (``Vehicle.tick``), reads its parameters through the personality's
rules (``FenceRules``, ``GcsFailsafeRules``, ``BatteryRules`` in sitl/personality.py), says what
happened in a STATUSTEXT and runs the action: a mode (LAND when that mode refuses), TERMINATE
(disarm in the air), or nothing. It sees the vehicle through ``FailsafeContext``.
"""
from __future__ import annotations

import math
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.fence import Fence
from sitl.mission_store import FENCE, MissionStore
from sitl.params import ParamTable
from sitl.personality import TERMINATE, BatteryReading, Personality
from sitl.physics import State, Vec3

M = mavlink2


class FailsafeContext(Protocol):
    """What the failsafes read of the vehicle and what they may do to it."""

    personality: Personality
    params: ParamTable
    store: MissionStore
    state: State
    armed: bool
    landed: bool
    home: tuple[float, float, float]

    @property
    def home_ned(self) -> Vec3: ...

    @property
    def alt_rel_m(self) -> float: ...

    def now(self) -> float: ...

    def now_ms(self) -> int: ...

    def geodetic(self) -> tuple[float, float, float]: ...

    def statustext(self, severity: int, text: str) -> None: ...

    def send_all(self, msg: Any) -> None: ...

    def set_mode(self, name: str) -> int: ...

    def disarm(self, reason: str) -> None: ...


class Failsafes:
    """The failsafe state of one vehicle since boot."""

    def __init__(self, v: FailsafeContext) -> None:
        self.v = v
        self.fence_breach: str | None = None      # the reason, while outside
        self.fence_breach_count = 0
        self.fence_breach_time_ms = 0
        self._fence_key = None
        self._fence: Fence | None = None
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs: str | None = None               # "gcs" while the GCS-loss failsafe holds
        self.battery: str | None = None           # "low" / "critical" once reached
        self._battery_low_s = 0.0

    # -- geofence ------------------------------------------------------------------------------------
    def fence_enabled(self) -> bool:
        v = self.v
        rules, p = v.personality.fence, v.params
        if rules.enable_param is not None:
            return p[rules.enable_param] >= 1
        return p[rules.action_param] != 0 and (
            bool(v.store.items(FENCE)) or p[rules.radius_param] > 0 or p[rules.alt_max_param] > 0)

    def _fence_part(self, type_bit: int, param: str | None) -> bool:
        """Whether a part of the fence is configured: by its FENCE_TYPE bit where the personality
        has a type mask, else by its parameter being set (no parameter: always)."""
        rules, p = self.v.personality.fence, self.v.params
        if rules.type_param is not None:
            return bool(int(p[rules.type_param]) & type_bit)
        return param is None or p[param] > 0

    def _fence_now(self) -> Fence:
        v = self.v
        key = (v.store.type_version(FENCE), v.params.version, v.home)
        if key != self._fence_key:
            self._fence_key = key
            rules = v.personality.fence
            alt_max = v.params[rules.alt_max_param] if self._fence_part(1, rules.alt_max_param) else None
            use_items = self._fence_part(4, None)
            self._fence = v.store.fence(alt_max_m=alt_max) if use_items else Fence.build(alt_max_m=alt_max)
        return self._fence

    def _home_circle_breach(self) -> str | None:
        v = self.v
        rules = v.personality.fence
        if not self._fence_part(2, rules.radius_param):
            return None
        radius = v.params[rules.radius_param]
        home = v.home_ned
        dist = math.hypot(v.state.n_m - home[0], v.state.e_m - home[1])
        return f"{dist:.0f} m from home beyond circle {radius:.0f} m" if dist > radius else None

    def check_fence(self) -> None:
        v = self.v
        if not self.fence_enabled() or not v.armed or v.landed:
            self.fence_breach = None
            return
        lat, lon, _ = v.geodetic()
        reason = self._fence_now().breach(lat, lon, v.alt_rel_m) or self._home_circle_breach()
        if reason is None:
            self.fence_breach = None
            return
        if self.fence_breach is not None:
            return  # still outside: the action already ran
        self.fence_breach = reason
        self.fence_breach_count += 1
        self.fence_breach_time_ms = v.now_ms()
        rules = v.personality.fence
        v.statustext(M.MAV_SEVERITY_CRITICAL, rules.breach_text.format(reason=reason)[:50])
        action = int(v.params[rules.action_param])
        self._act(rules.actions.get(action, rules.default_action))
        v.send_all(self.fence_status_message())

    def fence_status_message(self):
        breach = self.fence_breach
        kind = M.FENCE_BREACH_NONE
        if breach is not None:
            kind = M.FENCE_BREACH_MAXALT if breach.startswith("altitude") else M.FENCE_BREACH_BOUNDARY
        return M.MAVLink_fence_status_message(int(breach is not None), self.fence_breach_count, kind,
                                              self.fence_breach_time_ms, M.FENCE_MITIGATE_VEL_LIMIT
                                              if breach else M.FENCE_MITIGATE_NONE)

    # -- ground-station loss ---------------------------------------------------------------------------
    def gcs_heartbeat(self) -> None:
        self.last_gcs_heartbeat_s = self.v.now()

    def check_gcs(self) -> None:
        v = self.v
        if not v.armed or v.landed:
            self.gcs = None
            return
        if self.gcs is not None or self.last_gcs_heartbeat_s is None:
            return
        rules = v.personality.gcs_failsafe
        timeout = v.params[rules.timeout_param]
        action = rules.actions.get(int(v.params[rules.action_param]))
        if action is None or v.now() - self.last_gcs_heartbeat_s <= timeout:
            return
        self.gcs = "gcs"
        v.statustext(M.MAV_SEVERITY_CRITICAL, rules.text)
        self._act(action)

    # -- battery -----------------------------------------------------------------------------------
    def check_battery(self, battery: BatteryReading, dt: float) -> None:
        """Low / critical battery: a STATUSTEXT once per level and, where the level has an action
        parameter, its action in the air."""
        v = self.v
        rules = v.personality.battery
        level = rules.level(battery, v.params)
        self._battery_low_s = self._battery_low_s + dt if level else 0.0
        if level is None or self._battery_low_s < rules.persist_s or self.battery in (level, "critical"):
            return
        self.battery = level
        rule = rules.critical if level == "critical" else rules.low
        v.statustext(rule.severity, rule.text.format(level=level, voltage_v=battery.voltage_v,
                                                     consumed_mah=battery.consumed_mah))
        if rule.action_param is None:
            return
        target = rule.actions.get(int(v.params[rule.action_param]))
        if v.armed and not v.landed:
            self._act(target)

    def _act(self, target: str | None) -> None:
        """Run a failsafe's action: a mode (LAND if that mode refuses), TERMINATE, or None."""
        v = self.v
        if target == TERMINATE:
            v.disarm("flight termination")
        elif target is not None and v.set_mode(target) != M.MAV_RESULT_ACCEPTED:
            v.set_mode(v.personality.mode_names["land"])
