"""The client against the emulator's own fault injection (sitl.faults on both directions of its link):
repeated verified uploads at 25% loss with duplication and reordering, a clean failure at 60% loss
that leaves the previous mission on the vehicle, and a full `fly` at 10% loss and 80 ms latency."""
from __future__ import annotations

import json
import time

import pytest

from habc_mission import cli
from habc_mission.errors import LinkError
from habc_mission.frames import local_to_geodetic
from habc_mission.link import connection, mission_protocol
from habc_mission.link.items import MissionItem
from habc_mission.scenario import resolve
from sitl.faults import FaultConfig, LinkFaultConfig

pytestmark = pytest.mark.timeout(120)
mav = connection.mavlink2


def _mission(n_items, home, *, variant=0):
    lat7, lon7 = int(home[0] * 1e7), int(home[1] * 1e7)
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_CMD_NAV_WAYPOINT, current=1, x=lat7, y=lon7, z=home[2]),
             MissionItem(1, rel, mav.MAV_CMD_NAV_TAKEOFF, z=10.0)]
    items += [MissionItem(seq, rel, mav.MAV_CMD_NAV_WAYPOINT, param2=1.0, x=lat7 + 13 * seq + 3 * variant,
                          y=lon7 + 7 * seq - 5 * variant, z=10.0) for seq in range(2, n_items)]
    return items


def _wait(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def _stored_positions(emu):
    with emu.lock:
        return [(it.command, int(it.x), int(it.y)) for it in emu.vehicle.store.items(0)][1:]


def _positions(items):
    return [(it.command, it.x, it.y) for it in items][1:]


def test_uploads_at_25_percent_loss_with_duplicates_and_reordering_all_verify(make_emulator):
    faults = FaultConfig(loss=0.25, duplicate=0.05, reorder=0.05)
    emu = make_emulator(autopilot="ardupilot", speedup=20.0, faults=faults)
    missions = [_mission(20, emu.config.home, variant=v) for v in (0, 1)]
    with connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=20) as client:
        for k in range(5):
            items = missions[k % 2]
            text = mission_protocol.upload_verified(client, items, timeout_s=0.05, retries=15)
            assert text == "uploaded 20 items, verified"
            assert _stored_positions(emu) == _positions(items)
    stats = emu.faults.stats()[0]
    for way in ("up", "down"):  # the faults really happened, both ways
        assert stats[way]["lost"] > 0.15 * stats[way]["pushed"]
        assert stats[way]["duplicated"] > 0 and stats[way]["reordered"] > 0


def test_at_60_percent_loss_the_upload_fails_cleanly_and_the_old_mission_stays(make_emulator):
    emu = make_emulator(autopilot="ardupilot", speedup=20.0)
    old, new = _mission(30, emu.config.home), _mission(30, emu.config.home, variant=1)
    with connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=20) as client:
        assert mission_protocol.upload_verified(client, old, timeout_s=0.2) == "uploaded 30 items, verified"
        version = emu.vehicle.store.version
        lossy = FaultConfig(loss=0.6, duplicate=0.05, reorder=0.05)
        with emu.lock:
            emu.faults.set(LinkFaultConfig(lossy, lossy, seed=2))
        with pytest.raises(LinkError, match=r"mission upload to tcp:127\.0\.0\.1:\d+ (stalled|.*no MISSION_ACK"
                                            r"|did not finish within its 1 s timeout)"):
            mission_protocol.upload(client, new, timeout_s=0.05, retries=5, transfer_timeout_s=1.0)
        assert _stored_positions(emu) == _positions(old)  # nothing partial, nothing new
        assert emu.vehicle.store.version == version
        with emu.lock:
            emu.faults.set(LinkFaultConfig())
        # The client cancelled (MISSION_ACK OPERATION_CANCELLED); if every copy was lost the vehicle
        # drops the transfer after its own timeout. Either way it goes idle with the old list.
        assert _wait(lambda: emu.vehicle.mission._upload is None, 15.0)
        assert _stored_positions(emu) == _positions(old)
        back = mission_protocol.download(client, timeout_s=0.5)
        assert not mission_protocol.compare_items(old, back, home_at_zero=True, autopilot="ardupilot")


def test_fly_a_paper_case_at_10_percent_loss_and_80_ms_latency_passes(make_emulator, capsys, tmp_path):
    scenario, case = resolve("case5", None)
    lat, lon, _ = local_to_geodetic(*case.start, scenario.origin)
    faults = FaultConfig(loss=0.10, latency_ms=80.0)
    emu = make_emulator(autopilot="ardupilot", speedup=20.0, faults=faults,
                        home=(float(lat), float(lon), scenario.origin.alt_m, 0.0))
    report = tmp_path / "report.json"
    code = cli.main(["fly", "--scenario", "case5", "--seed", "1", "--connect", f"tcp:127.0.0.1:{emu.tcp_port}",
                     "--report", str(report)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "verified" in out and "PASS" in out
    assert json.loads(report.read_text())["passed"] is True
    stats = emu.faults.stats()[0]
    assert stats["up"]["lost"] > 0 and stats["down"]["lost"] > 0


def test_upload_with_every_fault_of_the_habc_sitl_example_verifies(make_emulator):
    """`habc-sitl --loss 0.2 --duplicate 0.05 --reorder 0.05 --latency-ms 80 --jitter-ms 40 --corrupt 0.01`,
    corruption raised to 5% so that some frames really fail their CRC."""
    faults = FaultConfig(loss=0.2, duplicate=0.05, reorder=0.05, latency_ms=80, jitter_ms=40, corrupt=0.05)
    emu = make_emulator(autopilot="px4", speedup=20.0, faults=faults)
    items = _mission(20, emu.config.home)[1:]  # PX4: no home item
    with connection.connect(f"tcp:127.0.0.1:{emu.tcp_port}", timeout_s=20) as client:
        assert mission_protocol.upload_verified(client, items, timeout_s=0.1, retries=15) == \
            "uploaded 19 items, verified"
    stats = emu.faults.stats()[0]
    assert stats["up"]["corrupted"] > 0 and stats["down"]["corrupted"] > 0
