"""`habc reroute` in a real MAVProxy process (PyPI MAVProxy) on the bundled emulator: MAVProxy's
own `wp load` puts the survey on the vehicle, `habc reroute` downloads it, reroutes the legs
that cross the zones, uploads and reads it back, and MAVProxy's own `wp list` then shows it."""
from __future__ import annotations

import pytest

from habc_mission.formats import read_mission_file, write_waypoints

from mavproxy_session import MavproxySession

pytest.importorskip("MAVProxy")
pytestmark = pytest.mark.timeout(180)

SPEEDUP = 10.0  # as tests/test_mavproxy_interop.py: what MAVProxy can keep up with on a busy machine


def test_habc_reroute_reroutes_the_vehicles_mission(data, tmp_path):
    from sitl.server import Emulator, SitlConfig

    survey = read_mission_file(data / "survey.plan")
    write_waypoints(tmp_path / "survey.waypoints", survey)
    lat, lon, alt = survey.home
    config = SitlConfig(autopilot="ardupilot", home=(lat, lon, alt, 0.0), speedup=SPEEDUP, listen="tcp:127.0.0.1:0")
    with Emulator(config) as emulator, \
            MavproxySession(f"tcp:127.0.0.1:{emulator.tcp_port}", tmp_path / "mavproxy") as session:
        session.expect(r"Detected vehicle 1:1", timeout_s=30)
        session.run("module load habc_mission.mavproxy_habc", r"^Loaded module habc_mission\.mavproxy_habc$")
        session.run(f"wp load {tmp_path / 'survey.waypoints'}", r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED",
                    timeout_s=30)  # the transfer is over: a download now is not refused as busy
        mark = session.send(f"habc reroute {data / 'zones.geojson'} --seed 1")
        count = int(session.expect(r"^habc: uploaded (\d+) items, verified$", since=mark, timeout_s=120).group(1))
        assert count > 24  # the survey's 24 and the new waypoints
        said = session.transcript(mark)
        assert sum("habc:   leg item" in line for line in said) == 3
        assert any("kept 8 clear legs" in line for line in said)
        mark = session.send("wp list")
        session.expect(rf"^Saved {count} waypoints to ", since=mark, timeout_s=30)
