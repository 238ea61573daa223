"""The MAVProxy module in-process, on a stand-in for MAVProxy's state: commands, their errors (one
console line, never an exception out of the module), and drawing on the map. The real MAVProxy
process against the emulator is tests/test_mavproxy_interop.py."""
from __future__ import annotations

import threading
import time

import hostile
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from habc_mission import api
from habc_mission import mavproxy_habc


class Console:
    def __init__(self):
        self.lines: list[str] = []

    def writeln(self, text, **_):
        self.lines.append(text)

    def write(self, text, **_):
        self.lines.append(text)


class FakeMap:
    def __init__(self):
        self.objects = {}

    def add_object(self, obj):
        self.objects[obj.key] = obj


class FakeState:
    """The parts of MAVProxy's MPState a module touches."""

    def __init__(self):
        self.console = Console()
        self.command_map: dict = {}
        self.completions: dict = {}
        self.public_modules: dict = {}
        self.multi_instance: dict = {}
        self.instance_count: dict = {}

    def module(self, name):
        return self.public_modules.get(name)

    def master(self):
        return None


@pytest.fixture()
def module():
    state = FakeState()
    habc = mavproxy_habc.init(state)
    assert isinstance(habc, mavproxy_habc.mp_module.MPModule)
    return habc


def run(module, line: str, wait_s: float = 60.0) -> list[str]:
    """Type ``line`` at the console as MAVProxy does (its command_map), wait for the job."""
    before = len(module.console.lines)
    callback, _ = module.mpstate.command_map["habc"]
    callback(line.split()[1:])
    assert module.wait_idle(wait_s)
    return module.console.lines[before:]


def test_init_registers_the_habc_command_and_public_module(module):
    assert "habc" in module.mpstate.command_map
    assert module.mpstate.module("habc") is module


def test_plan_prints_length_and_clearance(module):
    lines = run(module, "habc plan case1 --algorithm exact")
    assert len(lines) == 1
    plan = api.plan_case("paper", "case1", algorithm="exact")
    assert f"length {plan.length_m:.2f} m" in lines[0]
    assert f"min clearance {plan.min_clearance_m:.2f} m" in lines[0]
    assert module.plan.case == "case1" and module.plan.feasible


@pytest.mark.parametrize("line, expected", [
    ("habc", "usage: habc <"),
    ("habc frobnicate", "usage: habc <"),
    ("habc plan", "error: habc plan: the following arguments are required: case"),
    ("habc plan case99", "error: "),
    ("habc plan case1 --seed many", "error: habc plan: argument --seed: invalid int value"),
    ("habc plan case1 --algorithm nope", "error: habc plan: argument --algorithm: invalid choice"),
    ("habc plan case1 --cycles 0", "error: cycles (--cycles) must be an integer"),
    ("habc scenario /no/such/map.toml", "error: scenario '/no/such/map.toml': no such file"),
    ("habc scenario", "error: usage: habc scenario"),
    ("habc upload", "error: no plan yet"),
    ("habc fly", "error: no plan yet"),
    ("habc save", "error: usage: habc save DIR"),
    ("habc show", "error: the map module is not loaded"),
])
def test_every_mistake_is_one_console_line(module, line, expected):
    lines = run(module, line)
    assert len(lines) == 1, lines
    assert lines[0].startswith("habc: ") and expected in lines[0], lines


def test_unknown_case_names_the_valid_ones(module):
    (line,) = run(module, "habc plan case99")
    assert "case99" in line and "case11" in line


def test_upload_without_a_vehicle_is_an_error_line(module):
    run(module, "habc plan case1 --algorithm exact")
    (line,) = run(module, "habc upload")
    assert line == "habc: error: no vehicle heartbeat on MAVProxy's link yet"


def test_a_bug_inside_a_command_is_reported_not_raised(module, monkeypatch):
    def broken(*_, **__):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(api, "plan_case", broken)
    (line,) = run(module, "habc plan case1")
    assert line == "habc: internal error in 'plan': ZeroDivisionError: boom"
    (line,) = run(module, "habc scenario paper")  # the module still works
    assert line.startswith("habc: scenario paper: 4 obstacles")


def test_help_prints_usage_and_nothing_else(module, capsys):
    lines = run(module, "habc plan --help")
    assert lines == []
    assert "usage: habc plan" in capsys.readouterr().out


def test_scenario_switch_lists_cases_and_drops_the_plan(module):
    run(module, "habc plan case1 --algorithm exact")
    (line,) = run(module, "habc scenario warehouse")
    assert line.startswith("habc: scenario warehouse:")
    assert module.plan is None and module.scenario.name == "warehouse"


def test_status_without_vehicle(module):
    lines = run(module, "habc status")
    assert "habc: vehicle: no heartbeat" in lines
    assert "habc: plan: none" in lines


def test_show_draws_obstacles_margins_and_path_on_the_map(module):
    fake_map = FakeMap()
    module.mpstate.public_modules["map"] = type("MapModule", (), {"map": fake_map})()
    run(module, "habc plan case1 --algorithm exact")
    (line,) = run(module, "habc show")
    scenario = api.load("paper")
    expected = {f"habc obstacle {o.name}" for o in scenario.obstacles}
    expected |= {f"habc margin {o.name}" for o in scenario.obstacles}
    expected |= {"habc path case1"}
    assert set(fake_map.objects) == expected
    assert line == f"habc: drew {len(expected)} shapes on the map (layer HABC)"
    path = fake_map.objects["habc path case1"]
    assert path.layer == "HABC" and len(path.points) == len(module.plan.waypoints)
    lat, lon = path.points[0]
    origin = scenario.origin
    assert abs(lat - origin.lat_deg) < 1e-3 and abs(lon - origin.lon_deg) < 1e-3


def test_show_adds_the_flown_track_once_there_is_one(module):
    fake_map = FakeMap()
    module.mpstate.public_modules["map"] = type("MapModule", (), {"map": fake_map})()
    module.track = [(0.0, 0.0, 5.0), (1.0, 1.0, 4.0), (2.0, 2.0, 3.0)]  # (t_s, x_m, y_m)
    run(module, "habc show")
    track = fake_map.objects["habc track"]
    assert len(track.points) == 3 and track.colour == (0, 255, 0)


def test_while_flying_the_track_is_redrawn_from_idle_task(module):
    fake_map = FakeMap()
    module.mpstate.public_modules["map"] = type("MapModule", (), {"map": fake_map})()
    run(module, "habc scenario paper")
    module.idle_task()
    assert fake_map.objects == {}  # not flying: nothing drawn
    module.recording = True
    module.track = [(0.0, 0.0, 5.0), (0.1, 0.2, 4.8)]
    module.idle_task()
    assert set(fake_map.objects) == {"habc track"} and len(fake_map.objects["habc track"].points) == 2


def test_a_jobs_final_line_comes_after_the_module_is_idle_again(module, monkeypatch):
    """A user (or a script) typing the next command as soon as it sees "planned ..." is never
    refused as busy: the line is printed after the plan is stored and the job is done."""
    seen = []
    real_say = module.say_line

    def say(text):
        seen.append((text, module._job_name, module.plan is not None))
        real_say(text)

    monkeypatch.setattr(module, "say_line", say)
    run(module, "habc plan case1 --algorithm exact")
    assert seen == [(seen[0][0], "", True)] and seen[0][0].startswith("planned case1")


def test_jobs_typed_while_one_runs_queue_behind_it_in_order(module, monkeypatch):
    """`--cmd "habc plan case1; habc upload"`: the upload must wait for the plan, not fail with
    "no plan yet" (its checks run when its turn comes)."""
    import threading

    release = threading.Event()
    real = api.plan_case
    monkeypatch.setattr(api, "plan_case", lambda *a, **k: (release.wait(10), real(*a, **k))[1])
    callback, _ = module.mpstate.command_map["habc"]
    callback(["plan", "case1", "--algorithm", "exact"])
    callback(["upload"])
    callback(["plan", "case2", "--algorithm", "exact"])
    assert module.console.lines[-2:] == ["habc: upload: queued behind 'plan'", "habc: plan: queued behind 'upload'"]
    release.set()
    assert module.wait_idle(30)
    lines = module.console.lines
    planned = [i for i, line in enumerate(lines) if line.startswith("habc: planned")]
    assert len(planned) == 2 and "case1" in lines[planned[0]] and "case2" in lines[planned[1]]
    # the upload ran between the plans, with case1's plan (no vehicle here, so it says so)
    between = lines[planned[0] + 1:planned[1]]
    assert "habc: error: no vehicle heartbeat on MAVProxy's link yet" in between
    assert module.plan.case == "case2"


def test_save_writes_the_uploaded_mission_as_plan_and_waypoints(module, tmp_path):
    from habc_mission.formats import read_mission_file
    from habc_mission.mission.items import plan_to_mission

    run(module, "habc plan case1 --algorithm exact")
    module.mission = plan_to_mission(module.plan, module.scenario, autopilot="ardupilot")  # as an upload leaves it
    lines = run(module, f"habc save {tmp_path}")
    assert lines == [f"habc: wrote {tmp_path / 'mission.plan'}", f"habc: wrote {tmp_path / 'mission.waypoints'}"]
    for name in ("mission.plan", "mission.waypoints"):
        assert read_mission_file(tmp_path / name).items == module.mission.items


def test_unload_removes_the_command(module):
    module.unload()
    assert "habc" not in module.mpstate.command_map


# ------------------------------------------------------------------ hostile commands (issue 12)

COMMANDS = ["plan case1 --algorithm exact --margin", "plan case1 --algorithm exact --waypoints",
            "plan case1 --algorithm exact --seed", "plan case1 --algorithm exact --bees", "plan",
            "fly --timeout", "scenario", "upload --end", "upload --scale"]


@settings(max_examples=100, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(command=st.sampled_from(COMMANDS), value=hostile.option_text)
def test_hostile_console_commands_are_one_line_and_never_internal_errors(command, value):
    habc = mavproxy_habc.init(FakeState())
    line = f"habc {command} {value}"
    lines = run(habc, line)
    assert all(text.startswith("habc: ") for text in lines), lines
    assert not any("internal error" in text for text in lines), lines
    errors = [text for text in lines if text.startswith("habc: error: ")]
    assert len(errors) <= 1
    if errors:
        assert habc.plan is None  # a refused plan stores nothing


@pytest.mark.parametrize("line, words", [
    ("habc plan case1 --margin nan", "argument --margin: must be a finite number in 0..20000, got 'nan'"),
    ("habc plan case1 --margin=--", "argument --margin: expected one value"),
    ("habc fly --timeout inf", "argument --timeout: must be a finite number > 0 and <= 86400, got 'inf'"),
    ("habc upload --scale 0", "argument --scale: must be a finite number > 0 and <= 1000, got '0'"),
    ("habc plan case1 --waypoints 65", "waypoints (--waypoints) must be an integer from 1 to 64"),
])
def test_console_options_go_through_the_same_checker(module, line, words):
    lines = run(module, line)
    assert len(lines) == 1 and lines[0].startswith("habc: error: ") and words in lines[0], lines


def test_reroute_without_a_vehicle_is_an_error_line(module):
    assert run(module, "habc reroute zones.geojson") == ["habc: error: no vehicle heartbeat on MAVProxy's link yet"]


def test_reroute_hands_the_vehicle_and_options_to_the_package(module, monkeypatch):
    from habc_mission.airspace import vehicle as reroute

    seen = {}

    def fake(client, zones, **options):
        seen.update(options, zones=zones)
        options["say"]("  leg item 3 -> item 4 at 30 m: crosses 'block'; ...\nrerouted 1 leg")
        options["say"]("uploaded 9 items, verified")

    monkeypatch.setattr(reroute, "reroute_on_vehicle", fake)
    monkeypatch.setattr(module, "_need_link", lambda: object())
    lines = run(module, "habc reroute a.geojson b.kml --margin 5 --fence --seed 3")
    assert seen == {"zones": ["a.geojson", "b.kml"], "margin_m": 5.0, "fence": True, "move_inside": False,
                    "seed": 3, "say": seen["say"]}
    assert lines == ["habc:   leg item 3 -> item 4 at 30 m: crosses 'block'; ...", "habc: rerouted 1 leg",
                     "habc: uploaded 9 items, verified"]


def test_reroute_needs_a_zone_file(module):
    (line,) = run(module, "habc reroute")
    assert line.startswith("habc: error: habc reroute: the following arguments are required: zones")


def test_zone_outside_a_flight_is_one_error_line(module):
    (line,) = run(module, "habc zone add popup circle 4 2 0.35")
    assert line.startswith("habc: error: habc zone: only while a flight runs")


class FetchingList:
    """A MAVProxy list module (mission_item_protocol) in the middle of a fetch."""

    def __init__(self):
        self.wp_op = "fetch"


def test_a_mission_transfer_waits_for_mavproxys_own_fetch(module, monkeypatch):
    # Real PX4 aborts a transfer that another REQUEST_LIST from the same system restarts
    # (mavlink_mission.cpp:733-753, :820-846): habc's jobs wait for MAVProxy's wp fetch to end.
    wp = FetchingList()
    module.mpstate.public_modules["wp"] = wp
    monkeypatch.setattr(mavproxy_habc, "LISTS_POLL_S", 0.01)
    waited = []

    def done_later():
        time.sleep(0.2)
        wp.wp_op = None

    threading.Thread(target=done_later).start()
    began = time.monotonic()
    module._await_mavproxy_lists(timeout_s=5.0)
    waited.append(time.monotonic() - began)
    assert wp.wp_op is None and 0.15 <= waited[0] < 5.0, waited
    module._refresh = ("wp",)  # an upload's refresh not yet sent counts as busy too
    assert module._lists_busy()
    module._refresh = ()
    assert not module._lists_busy()


def test_a_fetch_that_never_ends_delays_a_transfer_only_by_the_timeout(module):
    module.mpstate.public_modules["wp"] = FetchingList()
    began = time.monotonic()
    module._await_mavproxy_lists(timeout_s=0.2)
    assert time.monotonic() - began < 2.0
