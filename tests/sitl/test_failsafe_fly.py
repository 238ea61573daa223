"""Failsafes seen end to end: the emulator acts as the autopilot would and `fly` fails clearly (exit 5).

- Link loss: the emulator's link is cut in flight (sitl.faults, loss 1 both ways); the vehicle's GCS
  failsafe (ArduPilot FS_GCS_ENABLE=1, FS_GCS_TIMEOUT 5 s) switches to RTL. If the link comes back,
  `fly` sees the mode change it did not command; if it never does, `fly` gives up on the lost heartbeat.
- Low battery: BATT_LOW_MAH reached in flight with BATT_FS_LOW_ACT=2 -> "Battery 1 is low ..." and RTL.
"""
from __future__ import annotations

import threading
import time

import pytest

from habc_mission import cli
from habc_mission.commands.fly import FlyOptions, fly_plan
from habc_mission.commands.upload import LinkOptions
from habc_mission.errors import LinkError, VehicleFailsafe
from habc_mission.frames import local_to_geodetic
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve
from sitl.faults import LinkFaultConfig

pytestmark = pytest.mark.timeout(120)
SPEEDUP = 10.0
SCALE = 3.0
# FS_GCS_TIMEOUT in vehicle seconds. The client paces its heartbeat to the vehicle clock once it has
# measured the speedup, but before that, or on a busy machine, a gap of up to SPEEDUP vehicle seconds
# is possible (with 5 s the failsafe fired with the link intact): keep the timeout well above it.
GCS_TIMEOUT_S = 20.0


def _vehicle_at_start(make_emulator, case_id, **params):
    """The emulator with home at the case's start on a map SCALE times larger."""
    scenario, case = resolve(case_id, None)
    lat, lon, _ = local_to_geodetic(*(SCALE * c for c in case.start), scenario.origin)
    emu = make_emulator(autopilot="ardupilot", speedup=SPEEDUP, params=params,
                        home=(float(lat), float(lon), scenario.origin.alt_m, 0.0))
    return emu, scenario, require_feasible(plan(scenario, case.id, seed=1))


def _fly_in_thread(emu, scenario, p):
    options = FlyOptions(link=LinkOptions(connect=f"tcp:127.0.0.1:{emu.tcp_port}", backend="pymavlink",
                                          signing_key=None, connect_timeout_s=5.0), speedup=SPEEDUP, scale=SCALE)
    outcome = {}

    def run():
        try:
            outcome["code"] = fly_plan(scenario, p, options, say=lambda text: None)
        except Exception as error:  # noqa: BLE001 - the test inspects it
            outcome["error"] = error

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, outcome


def _wait(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def _in_auto_and_moving(emu):
    v = emu.vehicle
    return v.mode_name == "AUTO" and v.armed and not v.landed and v.state.ground_speed_m_s > 0.3


@pytest.mark.parametrize("restore", [True, False], ids=["link-returns", "link-stays-down"])
def test_cutting_the_link_in_flight_triggers_rtl_and_fly_fails(make_emulator, restore):
    emu, scenario, p = _vehicle_at_start(make_emulator, "case1", FS_GCS_ENABLE=1, FS_GCS_TIMEOUT=GCS_TIMEOUT_S)
    thread, outcome = _fly_in_thread(emu, scenario, p)
    assert _wait(lambda: _in_auto_and_moving(emu) or outcome, 60) and not outcome, outcome
    with emu.lock:
        emu.faults.cut()
        cut_at = emu.clock.now()
    assert _wait(lambda: emu.vehicle.mode_name == "RTL", 10), "no RTL after the link was cut"
    assert "error" not in outcome or isinstance(outcome["error"], LinkError)
    with emu.lock:
        texts = [t for _, _, t in emu.vehicle.statustexts]
        rtl_after_s = emu.clock.now() - cut_at
    assert "GCS Failsafe" in texts
    # FS_GCS_TIMEOUT of vehicle time after the last heartbeat that got through (shortly before the cut)
    assert GCS_TIMEOUT_S - SPEEDUP - 1 <= rtl_after_s <= GCS_TIMEOUT_S + 1.5
    if restore:
        with emu.lock:
            emu.faults.set(LinkFaultConfig())
    thread.join(timeout=30)
    assert not thread.is_alive()
    error = outcome.get("error")
    if restore:
        assert isinstance(error, VehicleFailsafe), outcome
        assert "left AUTO for RTL without being told to" in str(error)
    else:
        assert isinstance(error, LinkError), outcome
        assert "lost the vehicle: no heartbeat" in str(error)
    assert error.exit_code == 5
    assert getattr(error, "flight", None) is not None  # what was flown is kept for the report


def test_low_battery_in_flight_triggers_rtl_and_fly_exits_5(make_emulator, capsys):
    # 3300 mAh battery, "low" when less than 3285 mAh are left: about 4 s of hover after take-off.
    emu, _, _ = _vehicle_at_start(make_emulator, "case1", BATT_LOW_MAH=3285, BATT_FS_LOW_ACT=2)
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--scale", "3",
                     "--connect", f"tcp:127.0.0.1:{emu.tcp_port}"])
    err = capsys.readouterr().err
    assert code == 5
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "Battery 1 is low" in err or "left AUTO for RTL" in err, err
    with emu.lock:
        assert emu.vehicle.mode_name == "RTL"
        assert any(t.startswith("Battery 1 is low") for _, _, t in emu.vehicle.statustexts)
