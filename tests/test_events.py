"""habc_mission.events: [[events]] in a scenario file and in a file of their own."""
from __future__ import annotations

import pytest

from habc_mission.errors import InputError, ScenarioError
from habc_mission.events import (ZoneEvent, due_events, events_from_dict, load_events, scenario_events, zone_command,
                                 zones_at)
from habc_mission.scenario import load_scenario, resolve

POPUP = {"name": "popup", "circle": {"center": [4.0, 2.0], "radius": 0.35}}


@pytest.fixture(scope="module")
def paper():
    return resolve("paper", "case1")[0]


def add(at=None, *, at_s=None, zone=POPUP, action="add"):
    event = {"action": action, "zone": zone}
    if at is not None:
        event["at_fraction"] = at
    if at_s is not None:
        event["at_s"] = at_s
    return event


def test_an_add_then_a_remove(paper):
    events = events_from_dict({"events": [add(0.3), add(0.8, action="remove", zone={"name": "popup"})]}, paper)
    first, second = events
    assert first == ZoneEvent(index=0, action="add", zone_name="popup", zone=first.zone, at_fraction=0.3)
    assert first.zone.kind == "circle" and first.zone.radius_m == 0.35 and first.zone.center == (4.0, 2.0)
    assert second.action == "remove" and second.zone is None and second.at_fraction == 0.8
    assert zones_at(events, {0}) == (first.zone,)
    assert zones_at(events, {0, 1}) == ()


def test_an_event_at_a_vehicle_time(paper):
    (event,) = events_from_dict({"events": [add(at_s=12.0)]}, paper)
    assert event.at_s == 12.0 and event.at_fraction is None


@pytest.mark.parametrize("event, message", [
    (add(0.3, action="move"), "events[0].action: unknown action \"move\" (valid: add, remove)"),
    ({"action": "add", "zone": POPUP}, "events[0]: needs exactly one of at_fraction, at_s (given: none)"),
    (add(0.3, at_s=2.0), "events[0]: needs exactly one of at_fraction, at_s (given: at_fraction, at_s)"),
    (add(1.5), "events[0].at_fraction: must be a finite number in 0..1, got 1.5"),
    (add(-0.1), "events[0].at_fraction: must be a finite number in 0..1, got -0.1"),
    (add(at_s=-1.0), "events[0].at_s: must be a finite number in 0..86400, got -1.0"),
    (add(0.3, action="remove", zone={"name": "nowhere"}), "events[0].zone.name: remove of unknown zone \"nowhere\""),
    (add(0.3, zone={"name": "popup", "circle": {"center": [4.0, 2.0], "radius": -1}}),
     "events[0].zone ('popup').circle.radius: must be positive, got -1"),
    (add(0.3, zone={"name": "popup", "square": 1}), "events[0].zone.square: unknown key"),
    (add(0.3, zone={"name": "popup"}), "events[0].zone ('popup'): needs exactly one of polygon, circle, ellipse"),
    (add(0.3, zone={"name": "pentagon", "circle": {"center": [0, 0], "radius": 1}}),
     "events[0].zone ('pentagon').name: duplicate obstacle name"),
    (add(0.3, zone={"name": "p", "polygon": [[0, 0], [1, 1], [1, 0], [0, 1]]}), "invalid polygon: Self-intersection"),
    ({"at_fraction": 0.3, "action": "add", "zone": POPUP, "when": 1}, "events[0].when: unknown key"),
    (add(0.3, zone="popup"), "events[0].zone: expected a table"),
])
def test_bad_events_are_one_line_input_errors(paper, event, message):
    with pytest.raises(ScenarioError) as caught:
        events_from_dict({"events": [event]}, paper, source="e.toml")
    text = str(caught.value)
    assert "\n" not in text and text.startswith("e.toml: ") and message in text
    assert caught.value.exit_code == 2


def test_a_remove_needs_only_the_name_and_not_before_the_add(paper):
    with pytest.raises(ScenarioError, match="a remove needs only the zone's name"):
        events_from_dict({"events": [add(0.3), add(0.5, action="remove", zone=POPUP)]}, paper)
    with pytest.raises(ScenarioError, match="removed at 0.2 before it is added at 0.3"):
        events_from_dict({"events": [add(0.3), add(0.2, action="remove", zone={"name": "popup"})]}, paper)


def test_a_name_can_be_reused_once_the_zone_is_lifted(paper):
    events = events_from_dict({"events": [add(0.1), add(0.2, action="remove", zone={"name": "popup"}),
                                          add(0.3)]}, paper)
    assert [e.action for e in events] == ["add", "remove", "add"]
    with pytest.raises(ScenarioError, match="duplicate obstacle name"):
        events_from_dict({"events": [add(0.1), add(0.3)]}, paper)


def test_the_event_dataclass_refuses_what_the_reader_refuses():
    with pytest.raises(InputError):
        ZoneEvent(index=0, action="add", zone_name="x", at_fraction=0.1, at_s=1.0)
    with pytest.raises(InputError):
        ZoneEvent(index=0, action="add", zone_name="x", at_fraction=0.1)  # an add without its zone


def test_an_events_file_of_its_own(tmp_path, paper):
    path = tmp_path / "events.toml"
    path.write_text('[[events]]\nat_fraction = 0.3\naction = "add"\n[events.zone]\nname = "popup"\n'
                    'circle = { center = [4.0, 2.0], radius = 0.35 }\n')
    (event,) = load_events(path, paper)
    assert event.zone_name == "popup" and event.at_fraction == 0.3
    path.write_text('name = "x"\n[[events]]\nat_s = 1.0\naction = "add"\n'
                    'zone = { name = "a", circle = { center = [4.0, 2.0], radius = 0.3 } }\n')
    with pytest.raises(ScenarioError, match="name: unknown key in an events file"):
        load_events(path, paper)
    path.write_text("[[events]\n")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_events(path, paper)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_events(tmp_path / "missing.toml", paper)


def test_events_inside_a_scenario_file(tmp_path):
    text = (resolve("paper", "case1")[0].source)
    body = open(text).read() + ('\n[[events]]\nat_fraction = 0.6\naction = "add"\n[events.zone]\nname = "popup"\n'
                                'circle = { center = [4.0, 2.0], radius = 0.35 }\n')
    path = tmp_path / "paper-events.toml"
    path.write_text(body)
    scenario = load_scenario(path)  # the scenario reader lets [[events]] through
    (event,) = scenario_events(path, scenario)
    assert event.at_fraction == 0.6 and event.zone.name == "popup"


def test_due_events_by_fraction_or_time_in_file_order(paper):
    events = events_from_dict({"events": [add(0.3), add(at_s=5.0, zone={**POPUP, "name": "late"}),
                                          add(0.5, action="remove", zone={"name": "popup"})]}, paper)
    assert due_events(events, (), fraction=0.1, elapsed_s=0.0) == ()
    assert [e.index for e in due_events(events, (), fraction=0.6, elapsed_s=1.0)] == [0, 2]
    assert [e.index for e in due_events(events, {0, 2}, fraction=0.6, elapsed_s=5.0)] == [1]
    assert due_events(events, {0, 1, 2}, fraction=1.0, elapsed_s=99.0) == ()


def test_zone_commands_as_the_mavproxy_module_takes_them(paper):
    event = zone_command("add crane circle 4 2 0.35".split(), paper, (), at_s=7.5, index=3)
    assert event.action == "add" and event.at_s == 7.5 and event.index == 3
    assert event.zone.kind == "circle" and event.zone.center == (4.0, 2.0) and event.zone.radius_m == 0.35
    square = zone_command("add sq polygon 0,0 1,0 1,1 0,1".split(), paper, (), at_s=0.0, index=0)
    assert square.zone.kind == "polygon" and len(square.zone.vertices) == 4
    ellipse = zone_command("add e ellipse 1 1 0.5 0.2 30".split(), paper, (), at_s=0.0, index=0)
    assert ellipse.zone.angle_deg == 30.0
    lifted = zone_command(["clear", "crane"], paper, ("crane",), at_s=9.0, index=4)
    assert lifted.action == "remove" and lifted.zone_name == "crane" and lifted.zone is None


@pytest.mark.parametrize("words, message", [
    ("clear crane", "unknown zone 'crane'"),
    ("add crane circle 4 2", "usage: habc zone add"),
    ("add crane circle 4 2 x", "expected numbers"),
    ("add crane circle 4 2 -1", "zone ('crane').circle.radius: must be positive"),
    ("add circle circle 4 2 1", "duplicate obstacle name"),
    ("move crane", "usage: habc zone"),
])
def test_bad_zone_commands_are_one_line_input_errors(paper, words, message):
    with pytest.raises(InputError) as caught:
        zone_command(words.split(), paper, (), at_s=0.0, index=0)
    assert message in str(caught.value) and "\n" not in str(caught.value)
