"""The vehicle's own mission rerouted in place, on the bundled emulator."""
from __future__ import annotations

from habc_mission.airspace.vehicle import reroute_on_vehicle
from habc_mission.pipeline import upload as upload_mission
from habc_mission.formats import read_mission_file
from habc_mission.link.client import open_client

SPEEDUP = 20.0

def test_the_mission_on_a_vehicle_is_rerouted_in_place(make_emulator, data):
    mission = read_mission_file(data / "survey.plan")
    lat, lon, alt = mission.home
    emu = make_emulator(autopilot="ardupilot", speedup=SPEEDUP, home=(lat, lon, alt, 0.0))
    lines = []
    with open_client(f"tcp:127.0.0.1:{emu.tcp_port}") as client:
        upload_mission(client, mission, say=lines.append)
        result = reroute_on_vehicle(client, [data / "zones.geojson"], seed=1, say=lines.append)
        on_vehicle = client.download()
        again = reroute_on_vehicle(client, [data / "zones.geojson"], seed=1, say=lines.append)
    assert [(leg.start_seq, leg.end_seq) for leg in result.legs] == [(11, 13), (15, 17), (21, None)]
    assert f"uploaded {len(result.mission.items)} items, verified" in lines
    assert [(it.command, it.x, it.y) for it in on_vehicle[1:]] == [(it.command, it.x, it.y)
                                                                  for it in result.mission.items[1:]]
    assert not again.legs and lines[-1].startswith("no leg crosses a zone")  # rerouted once, clear since
