"""MAVSDK-Python 4.x (native binding) as an independent client of the emulator's mission protocol.

MissionRaw upload and download (mission, geofence, rally) for both personalities, then arm, take off,
start the mission and watch mission_progress reach the end.
"""
from __future__ import annotations

import asyncio
import math
import time

import pytest

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission_raw import MissionItem

from sitl.server import Emulator, SitlConfig

pytestmark = pytest.mark.timeout(120)

MISSION, FENCE, RALLY = 0, 1, 2
FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_INT, FRAME_MISSION = 6, 5, 2
NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND = 16, 22, 21
FENCE_POLYGON_INCLUSION, RALLY_POINT = 5001, 5100
HOME_LAT, HOME_LON = -35.363261, 149.165230
SPEEDUP = 20.0


def offset_e7(east_m: float, north_m: float) -> tuple[int, int]:
    lat = HOME_LAT + north_m / 111_319.5
    lon = HOME_LON + east_m / (111_319.5 * math.cos(math.radians(HOME_LAT)))
    return round(lat * 1e7), round(lon * 1e7)


def item(seq, command, east_m, north_m, alt_m, *, frame=FRAME_GLOBAL_RELATIVE_ALT_INT, current=0,
         mission_type=MISSION, param1=0.0) -> MissionItem:
    x, y = offset_e7(east_m, north_m)
    return MissionItem(seq, frame, command, current, 1, param1, 0.0, 0.0, float("nan") if mission_type == MISSION
                       else 0.0, x, y, alt_m, mission_type)


def flight_plan(autopilot: str) -> list[MissionItem]:
    """MissionRaw needs exactly one item with current=1; on ArduPilot seq 0 is the home slot."""
    legs = [(0.0, 0.0, NAV_TAKEOFF), (15.0, 0.0, NAV_WAYPOINT), (15.0, 15.0, NAV_WAYPOINT),
            (0.0, 15.0, NAV_LAND)]
    items = []
    if autopilot == "ardupilot":
        items.append(item(0, NAV_WAYPOINT, 0.0, 0.0, 0.0, frame=FRAME_GLOBAL_INT, current=1))
    for east_m, north_m, command in legs:
        items.append(item(len(items), command, east_m, north_m, 10.0, current=int(not items)))
    return items


async def connect(emulator):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.add_any_connection(f"tcpout://127.0.0.1:{emulator.tcp_port}")
    system = await mavsdk.first_autopilot(timeout_s=10.0)
    assert system is not None, "MAVSDK found no autopilot"
    return mavsdk, system


def fields(items):
    return [(i.seq, i.command, i.x, i.y, round(i.z, 3)) for i in items]


@pytest.fixture(params=["ardupilot", "px4"])
def emulator(request):
    config = SitlConfig(autopilot=request.param, listen="tcp:127.0.0.1:0", speedup=SPEEDUP)
    with Emulator(config) as emu:
        yield emu


def test_mission_raw_upload_download_and_fly(emulator):
    autopilot = emulator.config.autopilot
    asyncio.run(_upload_download_and_fly(emulator, autopilot))


async def _upload_download_and_fly(emulator, autopilot):
    mavsdk, system = await connect(emulator)
    try:
        telemetry = TelemetryAsync(system)
        home = await asyncio.wait_for(_first(telemetry.subscribe_home()), timeout=20.0)
        assert (home.latitude_deg, home.longitude_deg) == pytest.approx((HOME_LAT, HOME_LON), abs=1e-3)
        mission_raw = MissionRawAsync(system)

        fence = [item(k, FENCE_POLYGON_INCLUSION, 200.0 * dx, 200.0 * dy, 0.0, frame=FRAME_GLOBAL_INT,
                      mission_type=FENCE, param1=4.0)
                 for k, (dx, dy) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)])]
        await mission_raw.upload_geofence(fence)
        assert fields(await mission_raw.download_geofence()) == fields(fence)
        rally = [item(k, RALLY_POINT, 5.0 * k, 0.0, 30.0, mission_type=RALLY) for k in range(3)]
        await mission_raw.upload_rally_points(rally)
        assert fields(await mission_raw.download_rallypoints()) == fields(rally)

        # set current and clear, as MAVSDK does them (ArduPilot: clear = upload of one empty item)
        plan = flight_plan(autopilot)
        await mission_raw.upload_mission(plan)
        await mission_raw.set_current_mission_item(2)
        assert emulator.vehicle.store.current_seq == 2
        await mission_raw.clear_mission()
        cleared = await mission_raw.download_mission()
        assert len(cleared) == (1 if autopilot == "ardupilot" else 0)  # ArduPilot keeps home at seq 0

        # MAVSDK's mission_progress total is the size of the last list it transferred, of any
        # type: so the mission goes last.
        await mission_raw.upload_mission(plan)
        back = await mission_raw.download_mission()
        assert len(back) == len(plan)
        start = 1 if autopilot == "ardupilot" else 0  # ArduPilot's seq 0 is home, not what we sent
        assert fields(back[start:]) == fields(plan[start:])
        if autopilot == "ardupilot":
            assert (back[0].x / 1e7, back[0].y / 1e7) == pytest.approx((HOME_LAT, HOME_LON), abs=1e-4)
            assert {i.frame for i in back[1:]} == {3}  # ArduPilot reports frames without _INT
        else:
            assert {i.frame for i in back} == {FRAME_GLOBAL_RELATIVE_ALT_INT}
        # ArduPilot flags no item (get_item compares the command id with the nav index,
        # MissionItemProtocol_Waypoints.cpp:97-102; tests/data/traces/ardupilot-current-after-upload.tlog)
        assert sum(i.current for i in back) == (0 if autopilot == "ardupilot" else 1)

        await _fly(system, mission_raw, telemetry, autopilot, len(plan))
    finally:
        mavsdk.destroy()


async def _fly(system, mission_raw, telemetry, autopilot, count):
    action = ActionAsync(system)
    await _retry(action.arm, timeout_s=60.0)  # pre-arm checks pass once the simulated estimate settles
    if autopilot == "ardupilot":
        await action.set_takeoff_altitude(10.0)
        await action.takeoff()  # ArduPilot: arm and take off in GUIDED, then AUTO
    await mission_raw.start_mission()
    # ArduPilot sends no MISSION_ITEM_REACHED for the final land item; PX4 does (progress = count).
    last = count - 1 if autopilot == "ardupilot" else count
    seen = []

    async def watch():
        async for progress in mission_raw.subscribe_mission_progress():
            seen.append((progress.current, progress.total))
            if progress.current >= last:
                return

    await asyncio.wait_for(watch(), timeout=60.0)
    currents = [c for c, _ in seen]
    assert currents == sorted(currents), f"progress went backwards: {seen}"
    assert {t for _, t in seen} == {count}
    assert len(set(currents)) >= 3, f"expected to see the mission advance item by item: {seen}"

    async def landed_and_disarmed():
        async for armed in telemetry.subscribe_armed():
            if not armed:
                return

    await asyncio.wait_for(landed_and_disarmed(), timeout=60.0)  # the mission ends with a land

    async def on_ground():
        async for in_air in telemetry.subscribe_in_air():
            if not in_air:
                return

    # MAVSDK's in_air follows EXTENDED_SYS_STATE (1 Hz), its armed flag the HEARTBEAT: the disarmed
    # heartbeat may arrive up to a second before the landed state, on the real autopilots too. Asking
    # in_air() once, right after the disarm, was the race that failed 1 run in 23.
    await asyncio.wait_for(on_ground(), timeout=10.0)


async def _retry(call, *, timeout_s):
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await call()
        except Exception:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def _first(generator):
    async for value in generator:
        return value
