"""MAVSDK-Python 4.x (the native binding) as an independent client of the emulator: connect,
health, Action arm / takeoff / land, Telemetry position, home and in-air state, both personalities."""
from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sitl.server import Emulator, SitlConfig

pytestmark = pytest.mark.timeout(120)
HOME = (-35.363261, 149.165230, 584.0, 353.0)


@pytest.fixture(params=["ardupilot", "px4"])
def emulator(request):
    config = SitlConfig(autopilot=request.param, listen="tcp:127.0.0.1:0", speedup=10.0,
                        prearm_delay_s=2.0, home=HOME)
    with Emulator(config) as emu:
        yield emu


async def first(generator, predicate=lambda value: True):
    async for value in generator:
        if predicate(value):
            return value


def test_connect_arm_takeoff_land(emulator):
    asyncio.run(_arm_takeoff_land(emulator))


async def _arm_takeoff_land(emulator):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(f"tcpout://127.0.0.1:{emulator.tcp_port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK did not take the emulator for an autopilot"
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        # ArduPilot streams almost nothing until asked (as the real one): ask, as a GCS must.
        for set_rate in (telemetry.set_rate_health, telemetry.set_rate_position,
                         telemetry.set_rate_in_air, telemetry.set_rate_raw_gps):
            await set_rate(5.0)

        await asyncio.wait_for(first(telemetry.subscribe_health_all_ok(), bool), timeout=20)
        health = await asyncio.wait_for(first(telemetry.subscribe_health(),
                                              lambda h: h.is_armable), timeout=10)
        assert health.is_global_position_ok and health.is_home_position_ok
        home = await asyncio.wait_for(first(telemetry.subscribe_home()), timeout=10)
        assert (home.latitude_deg, home.longitude_deg) == pytest.approx(HOME[:2], abs=1e-6)
        assert home.absolute_altitude_m == pytest.approx(HOME[2], abs=0.1)
        assert not await asyncio.wait_for(first(telemetry.subscribe_in_air()), timeout=10)

        await action.set_takeoff_altitude(6.0)
        await action.arm()
        assert await asyncio.wait_for(first(telemetry.subscribe_armed(), bool), timeout=10)
        await action.takeoff()
        await asyncio.wait_for(first(telemetry.subscribe_in_air(), bool), timeout=20)
        high = await asyncio.wait_for(first(telemetry.subscribe_position(),
                                            lambda p: p.relative_altitude_m > 5.5), timeout=30)
        assert (high.latitude_deg, high.longitude_deg) == pytest.approx(HOME[:2], abs=1e-5)
        assert high.absolute_altitude_m == pytest.approx(HOME[2] + high.relative_altitude_m, abs=0.1)
        with emulator.lock:
            assert emulator.vehicle.alt_rel_m == pytest.approx(6.0, abs=0.6)

        await action.land()
        await asyncio.wait_for(first(telemetry.subscribe_armed(), lambda armed: not armed), timeout=60)
        assert not await asyncio.wait_for(first(telemetry.subscribe_in_air()), timeout=10)
        with emulator.lock:
            assert emulator.vehicle.landed and emulator.vehicle.state.d_m == 0.0
    finally:
        mavsdk.destroy()


def test_goto_hold_and_return_to_launch(emulator):
    asyncio.run(_goto_hold_rtl(emulator))


async def _goto_hold_rtl(emulator):
    ap = emulator.config.autopilot == "ardupilot"
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(f"tcpout://127.0.0.1:{emulator.tcp_port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        for set_rate in (telemetry.set_rate_health, telemetry.set_rate_position,
                         telemetry.set_rate_in_air):
            await set_rate(5.0)
        await asyncio.wait_for(first(telemetry.subscribe_health(), lambda h: h.is_armable),
                               timeout=20)
        await action.set_takeoff_altitude(5.0)
        await action.set_return_to_launch_altitude(12.0)  # RTL_ALT (cm) / RTL_RETURN_ALT (m)
        with emulator.lock:
            rtl_alt_m = emulator.vehicle.limits.rtl_alt_m
        assert rtl_alt_m == pytest.approx(12.0)
        await action.arm()
        await action.takeoff()
        await asyncio.wait_for(first(telemetry.subscribe_position(),
                                     lambda p: p.relative_altitude_m > 4.5), timeout=30)
        await asyncio.sleep(0.3)  # PX4: AUTO.TAKEOFF hands over to AUTO.LOITER
        lat = HOME[0] + 20.0 / 111_320.0  # 20 m north
        await action.goto_location(lat, HOME[1], HOME[2] + 8.0, float("nan"))
        await asyncio.wait_for(first(telemetry.subscribe_position(),
                                     lambda p: abs(p.latitude_deg - lat) < 3e-6
                                     and abs(p.relative_altitude_m - 8.0) < 0.5), timeout=30)
        assert emulator.vehicle.mode_name == ("GUIDED" if ap else "AUTO.LOITER")
        await action.hold()
        assert emulator.vehicle.mode_name in (("BRAKE", "LOITER") if ap else ("AUTO.LOITER",))
        await action.return_to_launch()
        await asyncio.wait_for(first(telemetry.subscribe_armed(), lambda armed: not armed), timeout=60)
        with emulator.lock:
            n, e, d = emulator.vehicle.state.pos
        assert abs(n) < 0.5 and abs(e) < 0.5 and d == 0.0
    finally:
        mavsdk.destroy()


def test_udp_output_reaches_mavsdk_udpin():
    """PX4-style: the vehicle sends to the ground station's UDP port (``--out udpout:...``)."""
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = SitlConfig(autopilot="px4", listen=None, outputs=(f"udpout:127.0.0.1:{port}",),
                        speedup=10.0, prearm_delay_s=1.0, home=HOME)
    with Emulator(config):
        asyncio.run(_udp_connect(port))


async def _udp_connect(port):
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=10.0)
        assert system is not None
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await asyncio.wait_for(first(telemetry.subscribe_health(), lambda h: h.is_armable), timeout=20)
        await action.arm()  # commands travel back over the same UDP socket
        assert await asyncio.wait_for(first(telemetry.subscribe_armed(), bool), timeout=10)
        await action.disarm()
    finally:
        mavsdk.destroy()
