import json
import time

import numpy as np
import pytest

from habc_mission import cli
from habc_mission.airspace.geojson_zones import read_geojson
from habc_mission.airspace.local import zone_source_obstacles, zones_to_local
from habc_mission.airspace.route import plan_route
from habc_mission.errors import InputError, NoPathError
from habc_mission.geometry import path_is_clear
from habc_mission.frames import local_to_geodetic
from habc_mission.planning.plan import PlannerSettings
from habc_mission.scenario import load_scenario

WEST, EAST = (-35.362540, 149.164900), (-35.362540, 149.169100)  # either side of the block, north 80 m


def test_a_route_between_geodetic_points_goes_around_the_zones(data):
    zones = read_geojson(data / "zones.geojson")
    local = zones_to_local(zones, points_deg=[WEST, EAST], point_names=["--from", "--to"])
    route = plan_route(local, [WEST, EAST], ["--from", "--to"], altitude_m=30, margin_m=3.0,
                       settings=PlannerSettings(), seed=1)
    exact = plan_route(local, [WEST, EAST], ["--from", "--to"], altitude_m=30, margin_m=3.0,
                       settings=PlannerSettings(algorithm="exact"))
    assert route.plan.feasible and path_is_clear(route.scenario, route.plan.waypoints, 3.0)
    assert exact.plan.length_m <= route.plan.length_m <= 1.02 * exact.plan.length_m
    start = local.to_local(*WEST)
    assert route.plan.waypoints[0] == pytest.approx(start)


def test_via_points_are_passed_in_order(data):
    zones = read_geojson(data / "zones.geojson")
    via = (-35.361800, 149.167000)
    points = [WEST, via, EAST]
    local = zones_to_local(zones, points_deg=points)
    route = plan_route(local, points, ["--from", "--via 1", "--to"], altitude_m=30, margin_m=3.0,
                       settings=PlannerSettings(), seed=2)
    assert len(route.legs) == 2
    assert local.to_local(*via) in route.plan.waypoints
    assert route.plan.length_m == pytest.approx(sum(leg.length_m for leg in route.legs))


def test_a_point_in_a_zone_is_named(data):
    zones = read_geojson(data / "zones.geojson")
    inside = local_to_geodetic(100.0, 95.0, zones_to_local(zones).origin)  # in the block's ring, north side
    lat, lon, _ = local_to_geodetic(*zones_to_local(zones).scenario(30, 30, margin_m=3, altitude_m=30)
                                    .obstacles[0].geometry.exterior.coords[0], zones_to_local(zones).origin)
    point = (float(lat), float(lon))
    local = zones_to_local(zones, points_deg=[point, EAST])
    with pytest.raises(InputError, match=r"--from .* zone 'block' \(.*zones.geojson: features\[0\]\)"):
        plan_route(local, [point, EAST], ["--from", "--to"], altitude_m=30, margin_m=3.0,
                   settings=PlannerSettings(), seed=1)
    assert inside is not None


def test_an_enclosed_point_gives_no_path_at_once(data):
    zones = read_geojson(data / "zones.geojson")
    local = zones_to_local(zones)
    block = next(o for o in local.scenario(30, 30, margin_m=3, altitude_m=30).obstacles if o.name == "block")
    lat, lon, _ = local_to_geodetic(*block.geometry.interiors[0].centroid.coords[0], local.origin)
    courtyard = (float(lat), float(lon))
    local = zones_to_local(zones, points_deg=[courtyard, EAST])
    began = time.perf_counter()
    with pytest.raises(NoPathError, match="cannot be reached"):
        plan_route(local, [courtyard, EAST], ["--from", "--to"], altitude_m=30, margin_m=3.0,
                   settings=PlannerSettings(), seed=1)
    assert time.perf_counter() - began < 5.0


def test_plan_cli_with_zones_writes_the_mission(data, tmp_path, capsys):
    code = cli.main(["plan", "--zones", str(data / "zones.geojson"), "--from", "%f,%f" % WEST,
                     "--to", "%f,%f" % EAST, "--seed", "1", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "zones: 3 from" in out and "2 block at 30 m" in out and "largest conversion error" in out
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert plan["feasible"] and plan["case"] == "route" and plan["margin_m"] == 3.0
    assert (tmp_path / "mission.plan").exists() and (tmp_path / "mission.waypoints").exists()


@pytest.mark.parametrize("argv, message", [
    (["--from", "1,2"], "needs --from LAT,LON and --to LAT,LON"),
    (["--from", "149.1649,-35.36254", "--to", "-35.362540,149.169100"], "latitude must be in -90..90"),
    (["--from", "-35.362540,149.164900", "--to", "-35.362540,179.0"], "km from the rest of the map"),
    (["--from", "-35.362540,149.164900", "--to", "-35.362540,149.169100", "--scenario", "case1"], "drop --scenario"),
])
def test_plan_cli_zone_mistakes_are_one_line_exit_2(data, capsys, argv, message):
    try:
        code = cli.main(["plan", "--zones", str(data / "zones.geojson"), *argv])
    except SystemExit as exit_:  # argparse's own refusal of an option value
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1


def test_a_scenario_file_takes_zone_sources(data, tmp_path):
    local = zones_to_local(read_geojson(data / "zones.geojson"))
    o = local.origin
    (tmp_path / "map.toml").write_text(f"""
name = "zoned"
origin = {{ lat = {o.lat_deg}, lon = {o.lon_deg}, alt = {o.alt_m} }}
bounds = {{ min = [-250, -200], max = [250, 200] }}
flight = {{ altitude = 30, margin = 3 }}
[[obstacles]]
name = "crane"
circle = {{ center = [-200, -150], radius = 5 }}
[[zones]]
file = "{data / 'zones.geojson'}"
[[cases]]
id = "across"
start = [-200, -20]
goal = [200, -20]
""")
    scenario = load_scenario(tmp_path / "map.toml", zone_obstacles=zone_source_obstacles)
    assert [o.name for o in scenario.obstacles] == ["crane", "block", "mast"]  # the low roof is below 30 m
    block = scenario.obstacles[1]
    assert np.allclose(block.geometry.bounds, next(z for z in local.zones if z.zone.name == "block")
                       .obstacle.geometry.bounds)


def test_a_scenario_file_with_a_bad_zone_source_is_one_line(tmp_path):
    (tmp_path / "map.toml").write_text("""
name = "zoned"
origin = { lat = 60, lon = 24, alt = 0 }
bounds = { min = [-250, -200], max = [250, 200] }
[[zones]]
file = "missing.geojson"
[[cases]]
id = "a"
start = [-200, -20]
goal = [200, -20]
""")
    with pytest.raises(InputError, match=r"map.toml: zones: .*missing.geojson: cannot read") as error:
        load_scenario(tmp_path / "map.toml", zone_obstacles=zone_source_obstacles)
    assert "\n" not in str(error.value)


def bad_files(tmp_path):
    ring = [[24.0, 60.0], [24.001, 60.0], [24.001, 60.001], [24.0, 60.0]]
    far = [[24.5, 60.0], [24.501, 60.0], [24.501, 60.001], [24.5, 60.0]]  # 28 km east
    swapped = [[60.0, 24.0], [60.0, 24.001], [60.001, 24.001], [60.0, 24.0]]
    bowtie = [[24.0, 60.0], [24.001, 60.001], [24.001, 60.0], [24.0, 60.001], [24.0, 60.0]]

    def collection(*rings):
        return json.dumps({"type": "FeatureCollection", "features": [
            {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [r]}} for r in rings]})
    files = {"invalid": ('{"type": "Polygon", "coordinates": [[[24, 60], [24.1, 60]]]}', "invalid GeoJSON"),
             "empty": ('{"type": "FeatureCollection", "features": []}', "empty FeatureCollection"),
             "bowtie": (collection(bowtie), "Self-intersection"),
             "swapped": (collection(ring, ring, swapped), "swapped"),
             "wide": (collection(ring, far), "more than the 20 km a local frame may span")}
    for name, (text, _) in files.items():
        (tmp_path / f"{name}.geojson").write_text(text)
    return {name: message for name, (_, message) in files.items()}


@pytest.mark.parametrize("name", ["invalid", "empty", "bowtie", "swapped", "wide"])
def test_bad_zone_files_are_one_line_exit_2(tmp_path, capsys, name):
    message = bad_files(tmp_path)[name]
    code = cli.main(["plan", "--zones", str(tmp_path / f"{name}.geojson"), "--from", "60.0002,23.999",
                     "--to", "60.0002,24.002"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err


def test_fly_cli_with_zones_flies_and_verifies(data, capsys):
    code = cli.main(["fly", "--zones", str(data / "zones.geojson"), "--from", "%f,%f" % WEST, "--to", "%f,%f" % EAST,
                     "--seed", "1", "--speedup", "50"])
    out = capsys.readouterr().out
    assert code == 0 and "PASS: zones route" in out and "zones: 3 from" in out


def test_zones_in_a_scenario_file_need_the_airspace_reader(data, tmp_path, capsys):
    from habc_mission.airspace.local import load_scenario as load_with_zones

    o = zones_to_local(read_geojson(data / "zones.geojson")).origin
    (tmp_path / "map.toml").write_text(f"""
name = "zoned"
origin = {{ lat = {o.lat_deg}, lon = {o.lon_deg}, alt = 0 }}
bounds = {{ min = [-250, -200], max = [250, 200] }}
flight = {{ altitude = 30, margin = 3 }}
[[zones]]
file = "{data / 'zones.geojson'}"
[[cases]]
id = "across"
start = [-200, -20]
goal = [200, -20]
""")
    with pytest.raises(InputError, match="zone files are read by habc_mission.airspace"):
        load_scenario(tmp_path / "map.toml")
    assert [o.name for o in load_with_zones(tmp_path / "map.toml").obstacles] == ["block", "mast"]
    code = cli.main(["plan", "--scenario", str(tmp_path / "map.toml"), "--algorithm", "exact"])
    out = capsys.readouterr().out
    assert code == 0 and ("to 'block'" in out or "to 'mast'" in out)  # the zones are the only obstacles
