"""The VehicleClient contract: one suite, run over both backends (pymavlink, MAVSDK) on both
emulator personalities (ArduPilot, PX4), each over a real TCP socket to its own emulator."""
from __future__ import annotations

import time
from dataclasses import replace

import pytest

from habc_mission.mission import items as M
from habc_mission import pipeline
from habc_mission.errors import HabcError
from habc_mission.link import steps
from habc_mission.link.client import open_client
from habc_mission.link.items import FENCE, MISSION
from habc_mission.link.protocol import VehicleClient
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve

pytestmark = pytest.mark.timeout(180)

SPEEDUP = 50.0
BACKENDS = ["pymavlink", "mavsdk"]
AUTOPILOTS = ["ardupilot", "px4"]


@pytest.fixture(scope="module")
def case1():
    scenario, case = resolve("case1", None)
    return scenario, case, require_feasible(plan(scenario, case.id, seed=1))


@pytest.fixture(scope="module", params=[(b, a) for b in BACKENDS for a in AUTOPILOTS],
                ids=lambda p: f"{p[0]}-{p[1]}")
def vehicle(request, case1):
    """(client, emulator, home) for one backend on one personality, its home at case1's start."""
    backend, autopilot = request.param
    scenario, case, _ = case1
    home = pipeline.home_at(scenario, case.start)
    with pipeline.bundled_emulator(autopilot=autopilot, home=home, speedup=SPEEDUP) as emulator:
        with open_client(pipeline.emulator_connection(emulator), backend=backend, timeout_s=10) as client:
            yield client, emulator, home


def _mission(client, case1):
    scenario, _, p = case1
    return M.plan_to_mission(p, scenario, autopilot=client.autopilot, fence=True)


def test_it_is_a_vehicle_client_of_the_emulators_autopilot(vehicle):
    client, emulator, _ = vehicle
    assert isinstance(client, VehicleClient)
    assert client.autopilot == emulator.config.autopilot
    assert client.home_is_item_zero == (client.autopilot == "ardupilot")
    assert not client.armed
    assert client.seconds_since_heartbeat() < 5.0


def test_home_is_where_the_emulator_put_it(vehicle):
    client, _, home = vehicle
    lat, lon, alt = steps.wait_home(client, timeout_s=30)
    assert (lat, lon) == pytest.approx(home[:2], abs=1e-6)
    assert alt == pytest.approx(home[2], abs=0.5)


def test_mission_and_fence_upload_read_back_and_verify(vehicle, case1):
    client, emulator, _ = vehicle
    mission = _mission(client, case1)
    assert client.upload_verified(list(mission.items)) == f"uploaded {len(mission.items)} items, verified"
    assert client.upload_verified(list(mission.fence_items), mission_type=FENCE) == \
        f"uploaded {len(mission.fence_items)} fence items, verified"
    assert len(client.download(mission_type=MISSION)) == len(mission.items)
    assert len(emulator.vehicle.store.items(FENCE)) == len(mission.fence_items)


def test_clear_empties_the_list(vehicle, case1):
    client, _, _ = vehicle
    mission = _mission(client, case1)
    client.upload(list(mission.fence_items), mission_type=FENCE)
    client.clear(mission_type=FENCE)
    assert client.download(mission_type=FENCE) == []
    client.upload(list(mission.items))
    client.clear()
    assert len(client.download()) <= 1  # ArduPilot keeps only home


def test_set_current_shows_in_the_event_stream(vehicle, case1):
    client, _, _ = vehicle
    client.upload(list(_mission(client, case1).items))
    client.request_telemetry()
    with client.open_events() as events:
        client.set_current(3)
        seen = _until(events, lambda e: e.kind == "current" and e.seq == 3, timeout_s=10)
    assert seen.seq == 3


def test_a_swap_is_made_current_by_its_upload_on_px4_and_by_set_current_on_ardupilot(vehicle, case1):
    # link.steps.swap_mission: PX4 takes the item an upload flags current (mavlink_mission.cpp:1235,
    # :1256) and its read-back flags it, so no MISSION_SET_CURRENT waits for the 1 Hz MISSION_CURRENT
    # (tests/data/traces/px4-set-current.tlog); a list it already has is not stored again (:1255):
    # then, and on ArduPilot, MISSION_SET_CURRENT. Both backends pass the flag both ways.
    client, emulator, _ = vehicle
    items = list(_mission(client, case1).items)
    client.upload(items)
    moved = [replace(item, z=item.z + 0.5) if item.seq == len(items) - 2 else item for item in items]
    px4 = client.autopilot == "px4"
    assert steps.swap_mission(client, moved, 3) == ("read-back" if px4 else "set-current")
    assert emulator.vehicle.store.current_seq == 3
    assert steps.swap_mission(client, moved, 1) == "set-current"  # the same list again
    assert emulator.vehicle.store.current_seq == 1


def test_positions_states_and_landed_events_arrive_once_asked_for(vehicle):
    client, _, home = vehicle
    client.request_telemetry()
    with client.open_events() as events:
        position = _until(events, lambda e: e.kind == "position", timeout_s=30)
        _until(events, lambda e: e.kind == "state" and not e.armed, timeout_s=10)
        landed = _until(events, lambda e: e.kind == "landed", timeout_s=10)
    assert (position.lat_deg, position.lon_deg) == pytest.approx(home[:2], abs=1e-5)
    assert position.alt_m - position.rel_alt_m == pytest.approx(home[2], abs=1.0)
    assert landed.on_ground
    assert client.latest_position() is not None


def test_the_pipeline_flies_and_verifies_a_case(vehicle, case1):
    """Arm, take off, mode, mission start, progress and landing: the whole pipeline over the client."""
    client, emulator, _ = vehicle
    scenario, _, p = case1
    emulator.reset_vehicle(pipeline.home_at(scenario, scenario.case("case1").start))
    prepared = pipeline.prepare(scenario, p, autopilot=client.autopilot)
    prepared = pipeline.place(prepared, pipeline.locate(client))
    lines: list[str] = []
    pipeline.upload(client, prepared.mission, say=lines.append)
    flight = pipeline.fly(client, prepared, timeout_s=pipeline.flight_timeout_s(prepared, speedup=SPEEDUP),
                          on_progress=pipeline.ItemLines(prepared, lines.append))
    report = pipeline.verify(prepared, flight)
    assert flight.ended == "landed"
    assert report.passed, pipeline.report_reason(report)
    assert any(line.startswith("item ") for line in lines)
    assert not client.armed


def test_a_refused_mode_role_is_an_error_not_a_crash(vehicle):
    client, _, _ = vehicle
    with pytest.raises((ValueError, HabcError)):
        client.set_mode("no-such-role")


def _until(events, condition, *, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            event = events.get(timeout=0.2)
        except Exception:  # noqa: BLE001 - queue.Empty: keep waiting
            continue
        if condition(event):
            return event
    raise AssertionError(f"no matching event within {timeout_s:g} s")
