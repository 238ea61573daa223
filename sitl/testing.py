"""Test support: a pymavlink ground station driving a lockstep emulator (``LockstepGcs``),
and mission builders. Used by tests/sitl and available to any test that needs a vehicle."""
from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from sitl.mission_store import MissionItem  # noqa: E402
from sitl.physics import ned_to_geodetic  # noqa: E402

M = mavlink2
TIMEOUT_S = 5.0


class LockstepGcs:
    """A pymavlink ground station bound to a lockstep emulator: ``step`` advances simulated time
    and keeps every message that arrived meanwhile in ``self.log``."""

    def __init__(self, emu) -> None:
        self.emu = emu
        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{emu.tcp_port}", source_system=255,
                                               source_component=190, autoreconnect=False)
        self.log: list = []
        emu.step(0.1)
        self.heartbeat = self.wait("HEARTBEAT")

    def close(self) -> None:
        self.conn.close()

    def drain(self) -> list:
        got = []
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA":
                got.append(msg)
        self.log.extend(got)
        return got

    def step(self, seconds: float, chunk_s: float = 0.5) -> list:
        got = []
        remaining = seconds
        while remaining > 1e-9:
            dt = min(chunk_s, remaining)
            self.emu.step(dt)
            remaining -= dt
            got.extend(self.drain())
        return got

    def wait(self, msg_type: str, condition=None, timeout_s: float = TIMEOUT_S):
        """The next message of that type (arriving without stepping time: replies, not streams).
        Everything else that arrives meanwhile is kept in ``self.log``."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            assert remaining > 0, f"no {msg_type} within {timeout_s} s"
            msg = self.conn.recv_match(blocking=True, timeout=remaining)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.log.append(msg)
            if msg.get_type() == msg_type and (
                    condition is None or mavutil.evaluate_condition(condition, self.conn.messages)):
                return msg

    def fly_until(self, predicate, timeout_s: float, chunk_s: float = 0.5) -> list:
        """Step until ``predicate(vehicle)`` holds; all messages meanwhile."""
        got = []
        t_end = self.emu.clock.now() + timeout_s
        while self.emu.clock.now() < t_end:
            got.extend(self.step(chunk_s, chunk_s))
            with self.emu.lock:
                if predicate(self.emu.vehicle):
                    return got
        raise AssertionError(f"condition not reached within {timeout_s} simulated s")

    def command(self, command: int, *params: float, use_int: bool = False, frame: int = 0,
                target: tuple[int, int] = (1, 1)):
        p = list(params) + [0.0] * (7 - len(params))
        if use_int:
            self.conn.mav.command_int_send(target[0], target[1], frame, command, 0, 0, *p[:4],
                                           int(p[4]), int(p[5]), p[6])
        else:
            self.conn.mav.command_long_send(target[0], target[1], command, 0, *p)
        return self.wait("COMMAND_ACK", f"COMMAND_ACK.command == {command}")

    def set_mode(self, custom_mode: int, sub_mode: int = 0):
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            custom_mode, sub_mode)

    def upload(self, items: list[MissionItem], mission_type: int = 0) -> int:
        """Upload ``items``; returns the MISSION_ACK type."""
        self.conn.mav.mission_count_send(1, 1, len(items), mission_type)
        while True:
            msg = self.conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                                       blocking=True, timeout=TIMEOUT_S)
            assert msg is not None, "upload stalled"
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            it = items[msg.seq]
            self.conn.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, it.current,
                                                it.autocontinue, it.param1, it.param2, it.param3,
                                                it.param4, it.x, it.y, it.z, mission_type)


def of_type(msgs: list, msg_type: str) -> list:
    return [m for m in msgs if m.get_type() == msg_type]


def mission_items(emu, legs_ne: list[tuple[float, float]], *, alt_m: float = 10.0,
                  speed_m_s: float | None = None, land: bool = True) -> list[MissionItem]:
    """Takeoff, [speed], waypoints at local (north, east) metres, land; numbered for the
    personality (ArduPilot: home at seq 0)."""
    origin = emu.vehicle.origin
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def at(n, e, cmd, z):
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, origin)
        return dict(frame=rel, command=cmd, x=round(lat * 1e7), y=round(lon * 1e7), z=z)

    specs = []
    if emu.config.autopilot == "ardupilot":
        specs.append(at(0, 0, M.MAV_CMD_NAV_WAYPOINT, 0.0) | {"frame": M.MAV_FRAME_GLOBAL})
    specs.append(at(0, 0, M.MAV_CMD_NAV_TAKEOFF, alt_m))
    if speed_m_s is not None:
        specs.append(dict(frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED, param1=1,
                          param2=speed_m_s))
    specs += [at(n, e, M.MAV_CMD_NAV_WAYPOINT, alt_m) for n, e in legs_ne]
    if land:
        n, e = legs_ne[-1]
        specs.append(at(n, e, M.MAV_CMD_NAV_LAND, 0.0))
    return [MissionItem(seq=i, current=int(i == 0), **s) for i, s in enumerate(specs)]
