"""Zone events: no-fly zones that appear or are lifted while the vehicle flies (issue 14).

A scenario may list them, and ``fly --events FILE.toml`` reads the same tables from a file of
their own (a file with nothing but ``[[events]]``)::

    [[events]]
    at_fraction = 0.3        # when the vehicle has flown this fraction of the planned path; or
    # at_s = 12.0            # vehicle seconds after the mission started
    action = "add"           # or "remove" (then only the zone's name is needed)
    [events.zone]            # the keys of an [[obstacles]] entry
    name = "popup"
    circle = { center = [4.0, 2.0], radius = 0.35 }

    load_events(path, scenario) -> (ZoneEvent, ...)      (a file of its own, only [[events]])
    scenario_events(path, scenario) -> (ZoneEvent, ...)  (the [[events]] of a scenario file)
    events_from_dict(document, scenario, source=...)     (a parsed document, either kind)
    zones_at(events, fired) -> (Obstacle, ...)           (the zones known after some events fired)
    due_events(events, fired, fraction=..., elapsed_s=...) -> (ZoneEvent, ...)  (what fires now)
    zone_command(words, scenario, active, at_s=..., index=...) -> ZoneEvent  (MAVProxy's habc zone)

Every problem is one ScenarioError line (exit 2) naming the file and the field, e.g.
``events.toml: events[1].at_fraction: must be a finite number in 0..1, got 1.5``. A zone is checked
exactly as an [[obstacles]] entry is (scenario.obstacle_from_dict). A remove must name a zone added
by an event listed before it, and no add may reuse a name of the map's obstacles or of a zone still
in force. Nothing here reads the clock or the vehicle: when an event fires is the flight's business.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from . import validate
from .errors import InputError, ScenarioError
from .scenario import Obstacle, Scenario, obstacle_from_dict, read_toml

ACTIONS = ("add", "remove")
MAX_EVENTS = 1_000
_EVENT_KEYS = ("action", "at_fraction", "at_s", "zone")


@dataclass(frozen=True)
class ZoneEvent:
    """One zone appearing (``action="add"``, ``zone`` set) or lifted (``"remove"``, ``zone`` None).
    Exactly one of ``at_fraction`` (share of the planned path flown, 0..1) and ``at_s`` (vehicle
    seconds since the mission started) is set."""

    index: int  # position in the file's [[events]] list
    action: str
    zone_name: str
    zone: Obstacle | None = None
    at_fraction: float | None = None
    at_s: float | None = None

    def __post_init__(self):
        if self.action not in ACTIONS:
            raise InputError(f"event {self.index}: action must be one of {', '.join(ACTIONS)}, got {self.action!r}")
        if (self.at_fraction is None) == (self.at_s is None):
            raise InputError(f"event {self.index}: exactly one of at_fraction and at_s is needed")
        if (self.zone is None) != (self.action == "remove"):
            raise InputError(f"event {self.index}: an add carries its zone, a remove only the zone's name")


def load_events(path: str | Path, scenario: Scenario) -> tuple[ZoneEvent, ...]:
    """The events of a file of their own (``fly --events``): only ``[[events]]`` at the top."""
    source = str(path)
    document = read_toml(path)
    if not isinstance(document, dict) or set(document) - {"events"}:
        extra = ", ".join(sorted(set(document) - {"events"}))
        raise ScenarioError(f"{source}: {extra}: unknown key in an events file (allowed: events)")
    if "events" not in document:
        raise ScenarioError(f"{source}: events: missing (an events file lists [[events]] tables)")
    return events_from_dict(document, scenario, source=source)


def scenario_events(path: str | Path, scenario: Scenario) -> tuple[ZoneEvent, ...]:
    """The ``[[events]]`` of a scenario file (the scenario reader has checked its other keys)."""
    source = str(path)
    return events_from_dict(read_toml(path), scenario, source=source)


def events_from_dict(document: dict, scenario: Scenario, *, source: str = "<events>") -> tuple[ZoneEvent, ...]:
    """Validate the ``events`` list of a parsed document against the map it will be flown on."""
    tables = document.get("events", [])
    try:
        validate.sized(tables, f"{source}: events", MAX_EVENTS, what="events")
    except InputError as error:
        raise ScenarioError(str(error)) from None
    obstacles = tuple(o.name for o in scenario.obstacles)
    active: dict[str, ZoneEvent] = {}  # zones added by earlier events and not removed since
    events = []
    for i, table in enumerate(tables):
        event = _read_event(table, i, source, obstacles, active)
        if event.action == "add":
            active[event.zone_name] = event
            if len(obstacles) + len(active) > validate.MAX_OBSTACLES:
                raise ScenarioError(f"{source}: events[{i}]: {len(obstacles)} obstacles and {len(active)} "
                                    f"zones at once, at most {validate.MAX_OBSTACLES} are supported")
        else:
            del active[event.zone_name]
        events.append(event)
    return tuple(events)


def _read_event(table, i: int, source: str, obstacles: tuple[str, ...], active: dict) -> ZoneEvent:
    where = f"events[{i}]"
    fail = lambda field, problem: ScenarioError(f"{source}: {where}{field}: {problem}")  # noqa: E731
    if not isinstance(table, dict):
        raise fail("", f"expected a table, got {validate.show(table)}")
    for key in table:
        if key not in _EVENT_KEYS:
            raise fail(f".{key}", f"unknown key (allowed: {', '.join(_EVENT_KEYS)})")
    action = table.get("action")
    if action not in ACTIONS:
        raise fail(".action", f"unknown action {validate.show(action)} (valid: {', '.join(ACTIONS)})")
    at_fraction, at_s = _when(table, f"{source}: {where}", fail)
    zone_table = table.get("zone")
    if not isinstance(zone_table, dict):
        raise fail(".zone", f"expected a table with the zone's name, got {validate.show(zone_table)}")
    if action == "remove":
        return _read_remove(zone_table, i, fail, active, at_fraction, at_s)
    zone = obstacle_from_dict(zone_table, source=source, where=f"{where}.zone",
                              taken_names=obstacles + tuple(active))
    return ZoneEvent(index=i, action="add", zone_name=zone.name, zone=zone, at_fraction=at_fraction, at_s=at_s)


def _when(table: dict, where: str, fail) -> tuple[float | None, float | None]:
    given = [key for key in ("at_fraction", "at_s") if key in table]
    if len(given) != 1:
        raise fail("", f"needs exactly one of at_fraction, at_s (given: {', '.join(given) or 'none'})")
    try:
        if given[0] == "at_fraction":
            return validate.number(table["at_fraction"], f"{where}.at_fraction", 0.0, 1.0), None
        return None, validate.number(table["at_s"], f"{where}.at_s", 0.0, validate.MAX_TIMEOUT_S)
    except InputError as error:
        raise ScenarioError(str(error)) from None


def _read_remove(zone_table: dict, i: int, fail, active: dict, at_fraction, at_s) -> ZoneEvent:
    if set(zone_table) != {"name"}:
        extra = ", ".join(sorted(set(zone_table) - {"name"})) or "name missing"
        raise fail(".zone", f"a remove needs only the zone's name ({extra})")
    name = zone_table["name"]
    if not isinstance(name, str) or name not in active:
        known = ", ".join(active) or "none"
        raise fail(".zone.name", f"remove of unknown zone {validate.show(name)} "
                                 f"(zones added by earlier events and not yet removed: {known})")
    added = active[name]
    if at_fraction is not None and added.at_fraction is not None and at_fraction < added.at_fraction:
        raise fail(".at_fraction", f"zone {name!r} would be removed at {at_fraction:g} before it is added "
                                   f"at {added.at_fraction:g} (events[{added.index}])")
    if at_s is not None and added.at_s is not None and at_s < added.at_s:
        raise fail(".at_s", f"zone {name!r} would be removed at {at_s:g} s before it is added "
                            f"at {added.at_s:g} s (events[{added.index}])")
    return ZoneEvent(index=i, action="remove", zone_name=name, at_fraction=at_fraction, at_s=at_s)


def zones_at(events, fired) -> tuple[Obstacle, ...]:
    """The zones in force after the events whose indices are in ``fired`` (in file order)."""
    fired = set(fired)
    zones: dict[str, Obstacle] = {}
    for event in events:
        if event.index not in fired:
            continue
        if event.action == "add":
            zones[event.zone_name] = event.zone
        else:
            zones.pop(event.zone_name, None)
    return tuple(zones.values())


def due_events(events, fired, *, fraction: float, elapsed_s: float) -> tuple[ZoneEvent, ...]:
    """The events not in ``fired`` whose moment has come: ``fraction`` of the planned path flown,
    or ``elapsed_s`` vehicle seconds since the mission started. In file order, so an add fires
    before the remove of the same zone that falls due with it."""
    fired = set(fired)
    return tuple(e for e in events if e.index not in fired
                 and ((e.at_fraction is not None and fraction >= e.at_fraction)
                      or (e.at_s is not None and elapsed_s >= e.at_s)))


ZONE_USAGE = ("usage: habc zone add NAME circle X Y R | add NAME ellipse X Y A B [ANGLE_DEG] | "
              "add NAME polygon X1,Y1 X2,Y2 X3,Y3 ... | clear NAME")


def zone_command(words, scenario: Scenario, active, *, at_s: float, index: int) -> ZoneEvent:
    """The event of a ``habc zone ...`` command typed while flying (the MAVProxy module's words
    after "zone"), at vehicle time ``at_s``; ``active`` names the zones in force. The zone is
    checked as an [[obstacles]] entry is; every problem is one InputError line."""
    words = list(words)
    if len(words) == 2 and words[0] == "clear":
        if words[1] not in set(active):
            raise InputError(f"habc zone clear: unknown zone {words[1]!r} (in force: {', '.join(active) or 'none'})")
        return ZoneEvent(index=index, action="remove", zone_name=words[1], at_s=at_s)
    if len(words) < 3 or words[0] != "add":
        raise InputError(ZONE_USAGE)
    name, shape, numbers = words[1], words[2], words[3:]
    table = {"name": name, **_zone_shape(shape, numbers)}
    taken = tuple(o.name for o in scenario.obstacles) + tuple(active)
    zone = obstacle_from_dict(table, source="habc zone add", where="zone", taken_names=taken)
    return ZoneEvent(index=index, action="add", zone_name=zone.name, zone=zone, at_s=at_s)


def _zone_shape(shape: str, words: list[str]) -> dict:
    try:
        if shape == "circle" and len(words) == 3:
            x, y, r = map(float, words)
            return {"circle": {"center": [x, y], "radius": r}}
        if shape == "ellipse" and len(words) in (4, 5):
            x, y, a, b, *angle = map(float, words)
            return {"ellipse": {"center": [x, y], "semi_axes": [a, b], "angle_deg": angle[0] if angle else 0.0}}
        if shape == "polygon" and len(words) >= 3:
            return {"polygon": [[float(v) for v in w.split(",")] for w in words]}
    except ValueError:
        raise InputError(f"habc zone add: {' '.join(words)!r}: expected numbers; {ZONE_USAGE}") from None
    raise InputError(ZONE_USAGE)
