"""The client over a link that loses, duplicates and reorders frames both ways (emulator + proxy)."""
from __future__ import annotations

import pytest

from habc_mission.frames import local_to_geodetic
from habc_mission.link import commands, connection, mission_protocol
from habc_mission.mission.items import plan_to_mission
from habc_mission.planning.plan import plan, require_feasible
from habc_mission.scenario import resolve

from .lossy_proxy import LossyProxy

pytestmark = pytest.mark.timeout(120)


def test_upload_download_and_commands_survive_loss_duplication_and_reordering(make_emulator):
    from sitl.faults import FaultConfig
    emu = make_emulator(autopilot="ardupilot", speedup=20.0)
    faults = FaultConfig(loss=0.2, duplicate=0.05, reorder=0.05, latency_ms=5, jitter_ms=5)
    scenario, case = resolve("case6", None)
    mission = plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario)
    with LossyProxy(emu.tcp_port, faults, seed=3) as proxy:
        with connection.connect(f"tcp:127.0.0.1:{proxy.port}", timeout_s=10) as client:
            for _ in range(2):  # the second upload follows the first's download ACK (reordering race)
                text = mission_protocol.upload_verified(client, mission.items, timeout_s=0.2, retries=10)
                assert text == f"uploaded {len(mission.items)} items, verified"
            commands.command_long(client, connection.mavlink2.MAV_CMD_DO_SET_MODE, (1, 5),
                                  timeout_s=0.2, retries=10)
            assert commands.wait_mode(client, "LOITER", 5.0)
    with emu.lock:
        stored = list(emu.vehicle.store.items(0))
    assert len(stored) == len(mission.items)


def test_cutting_the_link_in_flight_fails_fly_and_the_vehicle_returns(make_emulator, capsys):
    from habc_mission import cli
    from sitl.faults import FaultConfig
    scenario, case = resolve("case3", None)
    lat, lon, _ = local_to_geodetic(*case.start, scenario.origin)
    # GCS failsafe after 10 s of vehicle time without our heartbeat (2.5 s wall at speedup 4: a busy
    # test machine cannot starve the emulator that long and fake a link loss).
    emu = make_emulator(autopilot="ardupilot", speedup=4.0,
                        params={"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 10.0},
                        home=(float(lat), float(lon), scenario.origin.alt_m, 0.0))
    with LossyProxy(emu.tcp_port, FaultConfig(), seed=1) as proxy:
        # Mid-mission, once the vehicle reached its first waypoint after take-off: a wall-clock cut
        # (it was 3.75 s after connecting) came before take-off on a busy machine, and the client
        # then waited out its 120 s steady-position timeout, past the test's own.
        proxy.cut_on = lambda msg: msg.get_type() == "MISSION_ITEM_REACHED" and msg.seq >= 2
        code = cli.main(["fly", "--scenario", "case3", "--seed", "1", "--connect", f"tcp:127.0.0.1:{proxy.port}"])
    err = capsys.readouterr().err
    assert proxy.cut
    assert code == 5
    assert "lost the vehicle: no heartbeat for 5 s" in err
    with emu.lock:  # the vehicle noticed the silent ground station and came back by itself
        texts = [str(t) for t in emu.vehicle.statustexts]
        assert any("GCS Failsafe" in t for t in texts), texts[-5:]
        assert emu.vehicle.mode_name in ("RTL", "LAND") or emu.vehicle.landed


def test_mavsdk_backend_upload_survives_a_lossy_link(make_emulator):
    from habc_mission.link.client import open_client
    from sitl.faults import FaultConfig
    emu = make_emulator(autopilot="ardupilot", speedup=20.0)
    scenario, case = resolve("case6", None)
    mission = plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario)
    faults = FaultConfig(loss=0.2, duplicate=0.05, reorder=0.05)
    with LossyProxy(emu.tcp_port, faults, seed=2) as proxy:
        with open_client(f"tcp:127.0.0.1:{proxy.port}", backend="mavsdk", timeout_s=10) as client:
            assert client.upload_verified(mission.items) == f"uploaded {len(mission.items)} items, verified"
