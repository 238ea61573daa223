"""The signing client against the signing emulator: `habc-mission fly --signing-key-file F` flies a
case and passes; the same client without the key gets nowhere (a clear timeout, exit 5)."""
from __future__ import annotations

import pytest

from habc_mission import cli
from habc_mission.frames import local_to_geodetic
from habc_mission.mission.items import plan_to_mission
from habc_mission.scenario import resolve
from sitl.signing import key_from_file

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def signed_vehicle_at_case1(make_emulator, tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text("correct horse battery staple\n")
    scenario, case = resolve("case1", None)
    lat, lon, _ = local_to_geodetic(*case.start, scenario.origin)
    emu = make_emulator(autopilot="ardupilot", speedup=20.0, signing_key=key_from_file(key_file),
                        home=(float(lat), float(lon), scenario.origin.alt_m, 0.0))
    return emu, key_file


def test_signed_client_flies_a_case(signed_vehicle_at_case1, capsys):
    emu, key_file = signed_vehicle_at_case1
    code = cli.main(["fly", "--scenario", "case1", "--seed", "1", "--connect", f"tcp:127.0.0.1:{emu.tcp_port}",
                     "--signing-key-file", str(key_file)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "verified" in out and "PASS" in out
    stats = emu.signing.stats
    assert stats.good > 20 and stats.rejected == 0  # everything it sent was signed


def test_client_without_the_key_cannot_upload(signed_vehicle_at_case1, capsys, tmp_path):
    emu, _ = signed_vehicle_at_case1
    from habc_mission.formats import write_mission_files
    from habc_mission.planning.plan import plan, require_feasible
    scenario, case = resolve("case1", None)
    mission = plan_to_mission(require_feasible(plan(scenario, case.id, seed=1)), scenario)
    plan_file, _ = write_mission_files(tmp_path, mission)
    code = cli.main(["upload", str(plan_file), "--connect", f"tcp:127.0.0.1:{emu.tcp_port}"])
    err = capsys.readouterr().err
    assert code == 5
    assert err.count("\n") == 1 and "mission upload" in err and "Traceback" not in err
    assert emu.vehicle.store.version == 0 and emu.signing.stats.rejected > 0
