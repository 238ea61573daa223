"""Scenario files: parsing, the bundled maps, and every validation error (one line, file and field)."""
from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import hostile
import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from habc_mission import validate
from habc_mission.errors import ScenarioError
from habc_mission.geometry import path_is_clear
from habc_mission.scenario import (CURVE_VERTICES, bundled_scenarios, circle_to_polygon,
                                   ellipse_to_polygon, load_scenario, resolve, scenario_from_dict)

RECONSTRUCTION = Path("/work/shared/paper/fig3-reconstruction.json")

BASE = {
    "name": "tiny",
    "description": "one square, one circle, one ellipse",
    "origin": {"lat": -35.363261, "lon": 149.16523, "alt": 584.0},
    "bounds": {"min": [0.0, 0.0], "max": [10.0, 10.0]},
    "flight": {"altitude": 2.0, "speed": 1.0, "margin": 0.3, "acceptance_radius": 0.2},
    "obstacles": [
        {"name": "square", "polygon": [[4.0, 4.0], [6.0, 4.0], [6.0, 6.0], [4.0, 6.0]]},
        {"name": "pillar", "circle": {"center": [2.0, 8.0], "radius": 0.5}, "k": 50},
        {"name": "tank", "ellipse": {"center": [8.0, 2.0], "semi_axes": [1.0, 0.5], "angle_deg": 30.0}},
    ],
    "cases": [
        {"id": "a", "start": [1.0, 1.0], "goal": [9.0, 9.0]},
        {"id": "b", "start": [1.0, 5.0], "goal": [9.0, 5.0]},
    ],
}


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(doc: dict) -> str:
    """A small TOML writer for the scenario structure (scalars, tables, arrays of tables)."""
    lines, later = [], []
    for key, value in doc.items():
        if isinstance(value, dict):
            later.append(f"[{key}]")
            later += [f"{k} = {_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
            for item in value:
                later.append(f"[[{key}]]")
                later += [f"{k} = {_value(v)}" for k, v in item.items()]
        else:
            lines.append(f"{key} = {_value(value)}")
    return "\n".join(lines + later) + "\n"


def write(tmp_path, doc, name="map.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(doc) if isinstance(doc, dict) else doc)
    return path


def changed(edit) -> dict:
    doc = copy.deepcopy(BASE)
    edit(doc)
    return doc


def test_base_document_parses(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    assert s.name == "tiny" and s.source.endswith("map.toml")
    assert (s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m) == (-35.363261, 149.16523, 584.0)
    assert s.bounds_min == (0.0, 0.0) and s.bounds_max == (10.0, 10.0)
    assert s.margin_m == 0.3 and s.flight.acceptance_radius_m == 0.2
    square, pillar, tank = s.obstacles
    assert square.kind == "polygon" and square.k == 100.0 and square.geometry.area == pytest.approx(4.0)
    assert square.centroid == pytest.approx((5.0, 5.0))
    assert pillar.kind == "circle" and pillar.radius_m == 0.5 and pillar.k == 50.0
    assert pillar.center == (2.0, 8.0)
    assert tank.kind == "ellipse" and tank.semi_axes_m == (1.0, 0.5) and tank.angle_deg == 30.0
    assert [c.id for c in s.cases] == ["a", "b"] and s.case("b").goal == (9.0, 5.0)


def test_defaults_and_clockwise_polygon_reoriented(tmp_path):
    def edit(doc):
        del doc["flight"], doc["description"]
        doc["obstacles"] = [{"name": "cw", "polygon": [[4.0, 4.0], [4.0, 6.0], [6.0, 6.0], [6.0, 4.0], [4.0, 4.0]]}]
    s = load_scenario(write(tmp_path, changed(edit)))
    assert s.description == "" and s.margin_m == 0.3 and s.flight.altitude_m == 2.0
    assert len(s.obstacles[0].vertices) == 4  # the closing repeat is dropped
    assert shapely.Polygon(s.obstacles[0].vertices).exterior.is_ccw


def test_circle_polygon_circumscribes_the_circle():
    poly = circle_to_polygon((1.0, -2.0), 0.8)
    assert len(poly.exterior.coords) - 1 == CURVE_VERTICES
    centre = shapely.Point(1.0, -2.0)
    # every edge is tangent to the circle: its distance from the centre is the radius
    assert poly.exterior.distance(centre) == pytest.approx(0.8, abs=1e-12)
    radii = np.hypot(*(np.asarray(poly.exterior.coords) - (1.0, -2.0)).T)
    assert radii == pytest.approx(0.8 / math.cos(math.pi / CURVE_VERTICES))


def test_ellipse_polygon_contains_the_ellipse():
    centre, (a, b), angle = (5.0, -1.0), (1.0, 0.5), -30.0
    poly = ellipse_to_polygon(centre, (a, b), angle)
    t = np.linspace(0, 2 * np.pi, 5000)
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    x = centre[0] + a * np.cos(t) * c - b * np.sin(t) * s
    y = centre[1] + a * np.cos(t) * s + b * np.sin(t) * c
    assert shapely.covers(poly.buffer(1e-12), shapely.points(np.column_stack([x, y]))).all()
    assert poly.area < math.pi * a * b * 1.002  # and it is tight


def test_inflated_obstacle_keeps_full_margin():
    for obstacle in load_scenario(bundled_scenarios()["paper"]).obstacles:
        ring = obstacle.inflated(0.2).exterior
        edges = shapely.linestrings(np.stack([np.asarray(ring.coords)[:-1], np.asarray(ring.coords)[1:]], 1))
        d = shapely.distance(obstacle.geometry, edges)
        assert d.min() >= 0.2 and d.max() < 0.2 * 1.002, obstacle.name


# ------------------------------------------------------------------ every validation error

ERRORS = [
    ("unknown top-level key", lambda d: d.update(colour="red"), "colour: unknown key"),
    ("missing top-level key", lambda d: d.pop("origin"), "origin: missing"),
    ("missing origin field", lambda d: d["origin"].pop("alt"), "origin.alt: missing"),
    ("unknown flight key", lambda d: d["flight"].update(sped=2.0), "flight.sped: unknown key"),
    ("unknown obstacle key", lambda d: d["obstacles"][0].update(colour="red"), "obstacles[0].colour: unknown key"),
    ("missing obstacle name", lambda d: d["obstacles"][0].pop("name"), "obstacles[0].name: missing"),
    ("missing case goal", lambda d: d["cases"][1].pop("goal"), "cases[1].goal: missing"),
    ("unknown case key", lambda d: d["cases"][0].update(speed=3), "cases[0].speed: unknown key"),
    ("unknown circle key", lambda d: d["obstacles"][1]["circle"].update(r=1), "circle.r: unknown key"),
    ("self-intersecting polygon",
     lambda d: d["obstacles"][0].update(polygon=[[4, 4], [6, 6], [6, 4], [4, 6]]),
     "obstacles[0] ('square').polygon: invalid polygon: Self-intersection"),
    ("too few vertices", lambda d: d["obstacles"][0].update(polygon=[[4, 4], [6, 6]]),
     "polygon: a polygon needs at least 3 vertices, got 2"),
    ("collinear polygon", lambda d: d["obstacles"][0].update(polygon=[[4, 4], [5, 5], [6, 6]]),
     "polygon: invalid polygon"),
    ("zero radius", lambda d: d["obstacles"][1]["circle"].update(radius=0), "circle.radius: must be positive, got 0"),
    ("negative radius", lambda d: d["obstacles"][1]["circle"].update(radius=-1.5), "circle.radius: must be positive"),
    ("zero semi-axis", lambda d: d["obstacles"][2]["ellipse"].update(semi_axes=[1.0, 0.0]),
     "ellipse.semi_axes[1]: must be positive"),
    ("one semi-axis", lambda d: d["obstacles"][2]["ellipse"].update(semi_axes=[1.0]), "ellipse.semi_axes: expected [a, b]"),
    ("zero k", lambda d: d["obstacles"][0].update(k=0), "obstacles[0] ('square').k: must be positive"),
    ("no shape", lambda d: d["obstacles"][0].pop("polygon"),
     "obstacles[0] ('square'): needs exactly one of polygon, circle, ellipse (given: none)"),
    ("two shapes", lambda d: d["obstacles"][1].update(polygon=[[0, 0], [1, 0], [1, 1]]),
     "needs exactly one of polygon, circle, ellipse (given: polygon, circle)"),
    ("start outside bounds", lambda d: d["cases"][0].update(start=[-1.0, 1.0]),
     "cases[0] ('a').start: [-1.0, 1.0] is outside the bounds"),
    ("goal outside bounds", lambda d: d["cases"][1].update(goal=[9.0, 10.5]), "cases[1] ('b').goal: [9.0, 10.5] is outside"),
    ("goal within margin", lambda d: d["cases"][1].update(goal=[6.2, 5.0]),
     "cases[1] ('b').goal: [6.2, 5.0] is 0.200 m from obstacle 'square', closer than flight.margin 0.3 m"),
    ("start inside obstacle", lambda d: d["cases"][0].update(start=[5.0, 5.0]), "start: [5.0, 5.0] is inside obstacle 'square'"),
    ("start within margin of circle", lambda d: d["cases"][0].update(start=[2.0, 7.3]), "from obstacle 'pillar'"),
    ("duplicate case ids", lambda d: d["cases"][1].update(id="a"), "cases[1].id: duplicate case id 'a'"),
    ("duplicate obstacle names", lambda d: d["obstacles"][1].update(name="square"), "obstacles[1] ('square').name: duplicate"),
    ("no cases", lambda d: d.update(cases=[]), "cases: at least one case is needed"),
    ("bounds reversed", lambda d: d["bounds"].update(min=[10.0, 0.0]), "bounds: min [10.0, 0.0] must be below max"),
    ("negative margin", lambda d: d["flight"].update(margin=-0.1), "flight.margin: must not be negative"),
    ("zero speed", lambda d: d["flight"].update(speed=0.0), "flight.speed: must be positive"),
    ("latitude range", lambda d: d["origin"].update(lat=95.0), "origin.lat: must be within -90..90"),
    ("string radius", lambda d: d["obstacles"][1]["circle"].update(radius="big"),
     "circle.radius: expected a number, got a string"),
    ("boolean number", lambda d: d["flight"].update(margin=True), "flight.margin: expected a number, got a boolean"),
    ("short point", lambda d: d["obstacles"][1]["circle"].update(center=[1.0]), "circle.center: expected a point [x, y]"),
    ("string point", lambda d: d["cases"][0].update(start="home"), "cases[0] ('a').start: expected a point"),
    ("point of strings", lambda d: d["cases"][0].update(start=["1", 2]), "cases[0] ('a').start[0]: expected a number"),
    ("numeric name", lambda d: d.update(name=3), "name: expected a non-empty string, got an integer"),
    ("numeric case id", lambda d: d["cases"][0].update(id=7), "cases[0].id: expected a non-empty string"),
    ("origin not a table", lambda d: d.update(origin=[1, 2, 3]), "origin: expected a table, got an array"),
    ("obstacles not an array", lambda d: d.update(obstacles="none"), "obstacles: expected an array"),
]


@pytest.mark.parametrize("edit, expected", [(e, m) for _, e, m in ERRORS], ids=[n for n, _, _ in ERRORS])
def test_validation_error(tmp_path, edit, expected):
    path = write(tmp_path, changed(edit))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message
    assert expected in message, message
    assert "\n" not in message


def test_invalid_toml_and_missing_file(tmp_path):
    path = write(tmp_path, 'name = "x"\n[origin\nlat = 1\n')
    with pytest.raises(ScenarioError, match=r"map\.toml: invalid TOML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match=r"nope\.toml: cannot read: No such file"):
        load_scenario(tmp_path / "nope.toml")


def test_unknown_case_lists_valid_ones(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    with pytest.raises(ScenarioError, match=r"map\.toml: unknown case 'c' \(valid: a, b\)"):
        s.case("c")


# ------------------------------------------------------------------ bundled scenarios and resolve()

def test_bundled_scenarios_load_and_are_named_after_their_file():
    bundled = bundled_scenarios()
    assert {"paper", "warehouse"} <= set(bundled)
    for name, path in bundled.items():
        assert load_scenario(path).name == name


def test_paper_scenario_matches_the_reconstruction():
    s = load_scenario(bundled_scenarios()["paper"])
    ref = json.loads(RECONSTRUCTION.read_text())
    assert s.margin_m == 0.2
    assert (s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m) == (-35.363261, 149.165230, 584.0)
    assert [list(s.bounds_min), list(s.bounds_max)] == [ref["bounds"]["min"], ref["bounds"]["max"]]
    assert [c.id for c in s.cases] == [f"case{i}" for i in range(1, 12)]
    for case, expected in zip(s.cases, ref["cases"]):
        assert (list(case.start), list(case.goal)) == (expected["start"], expected["goal"])
    assert [o.name for o in s.obstacles] == [o["name"] for o in ref["obstacles"]]
    for obstacle, expected in zip(s.obstacles, ref["obstacles"]):
        assert obstacle.k == expected["Kv"]
        if "polygon" in expected:
            assert shapely.Polygon(obstacle.vertices).equals(shapely.Polygon(expected["polygon"]))
        elif "circle" in expected:
            assert (list(obstacle.center), obstacle.radius_m) == (expected["circle"]["center"], expected["circle"]["radius"])
        else:
            e = expected["ellipse"]
            assert (list(obstacle.center), list(obstacle.semi_axes_m), obstacle.angle_deg) == \
                (e["center"], e["semi_axes"], e["angle_deg"])


def test_warehouse_is_harder():
    s = load_scenario(bundled_scenarios()["warehouse"])
    assert len(s.obstacles) >= 10 and len(s.cases) >= 5
    concave = [o.name for o in s.obstacles if o.geometry.convex_hull.area > o.geometry.area + 1e-9]
    assert len(concave) >= 3
    kinds = {o.kind for o in s.obstacles}
    assert kinds == {"polygon", "circle", "ellipse"}


def test_resolve_forms(tmp_path):
    scenario, case = resolve("case7", None)
    assert scenario.name == "paper" and case.id == "case7" and case.start == (0.0, -3.5)
    scenario, case = resolve("warehouse", "inside-the-l")
    assert scenario.name == "warehouse" and case.goal == (25.0, 20.0)
    path = write(tmp_path, BASE)
    scenario, case = resolve(str(path), "b")
    assert scenario.name == "tiny" and case.id == "b"
    single = write(tmp_path, changed(lambda d: d.update(cases=d["cases"][:1])), "single.toml")
    assert resolve(str(single), None)[1].id == "a"


@pytest.mark.parametrize("arg, case_id, expected", [
    ("case12", None, "not a bundled scenario (paper, "),
    ("warehouse", None, "pick a case with --case (valid: dock-to-bay, "),
    ("warehouse", "dock", "unknown case 'dock' (valid: dock-to-bay, aisle-to-aisle"),
    ("case1", "case2", "already a paper case"),
    ("missing.toml", "a", "missing.toml: cannot read"),
])
def test_resolve_errors(arg, case_id, expected):
    with pytest.raises(ScenarioError) as caught:
        resolve(arg, case_id)
    assert expected in str(caught.value)


# ------------------------------------------------------------------ hostile values (issue 12)

def _leaves(node, path=()):
    """Every (path, value) of a document whose value is a number, string or list entry."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, path + (key,))
    elif isinstance(node, list):
        yield path, node
        for i, value in enumerate(node):
            yield from _leaves(value, path + (i,))
    else:
        yield path, node


LEAVES = [path for path, _ in _leaves(BASE) if path]


def _set(document, path, value):
    for key in path[:-1]:
        document = document[key]
    document[path[-1]] = value


@hostile.SURFACE
@given(edits=st.lists(st.tuples(st.sampled_from(LEAVES), hostile.values), min_size=1, max_size=3))
def test_hostile_scenario_values_are_refused_or_give_a_sound_map(edits):
    document = copy.deepcopy(BASE)
    for path, value in edits:
        try:
            _set(document, path, value)
        except (KeyError, IndexError, TypeError):
            pass  # an earlier edit replaced the container
    try:
        scenario = scenario_from_dict(document, source="map.toml")
    except ScenarioError as error:
        assert "\n" not in str(error) and str(error).startswith("map.toml: ")
        return
    _assert_sound(scenario)


def _assert_sound(scenario):
    """Every number finite and in the local frame; the exact clearance check still sees a touch."""
    (x0, y0), (x1, y1) = scenario.bounds_min, scenario.bounds_max
    assert max(x1 - x0, y1 - y0) <= validate.MAX_MAP_EXTENT_M
    for obstacle in scenario.obstacles:
        inflated = obstacle.inflated(scenario.margin_m)
        assert all(math.isfinite(c) and abs(c) <= 3 * validate.MAX_MAP_EXTENT_M for c in inflated.bounds)
        # a segment from an obstacle's vertex is never clear (overflowed buffers passed 1e-6 m as clear)
        vertex = obstacle.geometry.exterior.coords[0]
        assert not path_is_clear(scenario, [vertex, (vertex[0] + 1.0, vertex[1])], scenario.margin_m)
    for case in scenario.cases:
        assert case.start != case.goal


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d["obstacles"][0].update(polygon=[[1e308, 1e308], [1.7e308, 1e308], [1.7e308, 1.7e308]]),
     "must be within -20000..20000"),
    (lambda d: d["bounds"].update(min=[-15000.0, 0.0], max=[15000.0, 10.0]), "larger than the local-frame limit of 20 km"),
    (lambda d: d["flight"].update(margin=1e300), "flight.margin: must be within"),
    (lambda d: d["flight"].update(altitude=1e6), "flight.altitude: must be within"),
    (lambda d: d["obstacles"][1]["circle"].update(radius=1e-300), "circle.radius: must be within 0.001"),
    (lambda d: d["origin"].update(alt=math.inf), "origin.alt: expected a finite number"),
    (lambda d: d["cases"][0].update(goal=[1.0, 1.0]), "start and goal are the same point"),
    (lambda d: d.update(obstacles=[{"name": f"o{i}", "circle": {"center": [1.0, 1.0], "radius": 0.1}}
                                   for i in range(5001)]), "obstacles: 5001 entries, at most 5000 are supported"),
])
def test_overflow_and_degenerate_scenarios_are_bad_input(edit, expected):
    document = copy.deepcopy(BASE)
    edit(document)
    with pytest.raises(ScenarioError, match=re.escape(expected)):
        scenario_from_dict(document, source="map.toml")


def test_toml_nan_and_inf_literals_are_refused(tmp_path):
    path = write(tmp_path, to_toml(BASE).replace("altitude = 2.0", "altitude = nan"))
    with pytest.raises(ScenarioError, match=r"flight.altitude: expected a finite number, got nan"):
        load_scenario(path)


@pytest.mark.parametrize("change, expected", [
    ({"bounds_max": (1e308, 10.0)}, "larger than the local-frame limit of 20 km"),
    ({"bounds_min": (math.nan, 0.0)}, "must be below max"),
    ({"bounds_min": ("0", 0.0)}, "expected numbers"),
])
def test_a_scenario_changed_in_code_keeps_the_limits(change, expected):
    from dataclasses import replace
    scenario = scenario_from_dict(copy.deepcopy(BASE), source="map.toml")
    with pytest.raises(ScenarioError, match=re.escape(expected)):
        replace(scenario, **change)
