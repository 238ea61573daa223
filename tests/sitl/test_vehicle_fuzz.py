"""Hostile field values in every message the vehicle handles: no handler may raise (an error is
logged at ERROR level by the guard, which this test counts), and the vehicle keeps flying."""
from __future__ import annotations

import logging
import math
import random

import pytest

from sitl.server import Emulator, SitlConfig
from sitl.testing import M

NASTY = (math.nan, math.inf, -math.inf, 0.0, -1.0, 1.0, 1e30, -1e30, 65535.0, 2.0 ** 31, 21196.0)


class FakeLink:
    def __init__(self):
        self.sent = []
        self.streams, self.next_due, self.closed, self.peer_sysid = {}, {}, False, None

    def send(self, msg):
        msg.pack(M.MAVLink(None, 1, 1))  # must be encodable
        self.sent.append(msg)


def nasty(rng):
    return rng.choice(NASTY) if rng.random() < 0.6 else rng.uniform(-1e4, 1e4)


def nasty_int(rng, bits):
    return rng.choice((0, 1, 2 ** bits - 1, rng.randrange(2 ** bits)))


def messages(rng, commands):
    f, i = (lambda: nasty(rng)), (lambda b: nasty_int(rng, b))
    yield M.MAVLink_command_long_message(1, 1, rng.choice(commands), 0, *(f() for _ in range(7)))
    yield M.MAVLink_command_int_message(1, 1, i(8), rng.choice(commands), 0, 0, f(), f(), f(), f(),
                                        i(31), i(31), f())
    yield M.MAVLink_set_mode_message(1, i(8), i(32))
    yield M.MAVLink_param_set_message(1, 1, rng.choice([b"WPNAV_SPEED", b"MPC_XY_CRUISE", b"RTL_ALT",
                                                        b"COM_DL_LOSS_T", b"\xff\xfe", b""]), f(), i(4))
    yield M.MAVLink_param_request_read_message(1, 1, b"WPNAV_RADIUS", rng.randrange(-3, 400))
    yield M.MAVLink_request_data_stream_message(1, 1, i(8), i(16), i(8))
    yield M.MAVLink_timesync_message(rng.randrange(2), rng.randrange(2 ** 62))
    yield M.MAVLink_set_position_target_global_int_message(
        0, 1, 1, i(8), i(16), i(31), i(31), f(), f(), f(), f(), f(), f(), f(), f(), f())
    yield M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, i(16), f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f())


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_hostile_values_never_raise(autopilot, caplog):
    commands = [c for c in M.enums["MAV_CMD"] if c < 60000][:400] + [
        M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_DO_REPOSITION,
        M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_SET_MESSAGE_INTERVAL] * 20
    rng = random.Random(11)
    with Emulator(SitlConfig(autopilot=autopilot, listen=None, speedup=0, prearm_delay_s=0.2)) as emu:
        v = emu.vehicle
        emu.step(0.5)
        with emu.lock:
            v.set_mode("GUIDED" if autopilot == "ardupilot" else "AUTO.LOITER")
            v.arm()
            v.takeoff(10.0)
        emu.step(6.0)
        link = FakeLink()
        v.telemetry.attach(link)
        caplog.set_level(logging.ERROR)
        for _ in range(300):
            for msg in messages(rng, commands):
                with emu.lock:
                    v.handle(msg, link)
            emu.step(0.04)
            with emu.lock:
                v.telemetry.send_due([link])
        errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
        assert errors == [], errors[0].getMessage() + "\n" + (errors[0].exc_text or "")
        s = v.state
        assert all(math.isfinite(x) for x in (s.n_m, s.e_m, s.d_m, s.vn_m_s, s.ve_m_s, s.vd_m_s))
        acks = [m for m in link.sent if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 600  # one per COMMAND_LONG / COMMAND_INT


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_random_valid_missions_fly_without_errors(autopilot, caplog):
    from sitl.mission_store import MISSION_COMMANDS, MissionItem, StoreError
    from sitl.physics import ned_to_geodetic
    rng = random.Random(5)
    commands = sorted(MISSION_COMMANDS)
    caplog.set_level(logging.ERROR)
    for _ in range(8):
        with Emulator(SitlConfig(autopilot=autopilot, listen=None, speedup=0, prearm_delay_s=0.2,
                                 seed=rng.randrange(100))) as emu:
            emu.step(0.5)
            v = emu.vehicle
            items = [MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF,
                                 z=rng.uniform(2, 20))]
            for _ in range(rng.randrange(1, 12)):
                lat, lon, _ = ned_to_geodetic(rng.uniform(-80, 80), rng.uniform(-80, 80), 0.0, v.origin)
                p = [rng.choice((math.nan, 0.0, rng.uniform(-5, 30))) for _ in range(4)]
                items.append(MissionItem(len(items), rng.choice((3, 6, 0, 5, 10, 2)), rng.choice(commands),
                                         0, 1, *p, round(lat * 1e7), round(lon * 1e7),
                                         rng.uniform(-5, 40)))
            if autopilot == "ardupilot":
                items = [MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT)] + \
                    [it.with_seq(it.seq + 1) for it in items]
            try:
                v.store.replace(M.MAV_MISSION_TYPE_MISSION, items, current_seq=0)
            except StoreError:
                continue
            with emu.lock:
                if autopilot == "ardupilot":
                    v.set_mode("GUIDED")
                v.arm()
                v.mission_start()
            emu.step(60.0)
            s = v.state
            assert all(math.isfinite(x) for x in (s.n_m, s.e_m, s.d_m))
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == [], errors[0].getMessage() + "\n" + (errors[0].exc_text or "")
