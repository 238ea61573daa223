"""The flight pipeline every entry point runs (``habc-mission fly``, campaigns, the Python API,
the MAVProxy module): plan -> prepare -> upload -> fly -> verify.

    load(scenario) -> Scenario; plan_case(scenario, case_id, seed=) -> Plan (feasible)
    prepare(scenario, plan, autopilot=..., end=, scale=, fence=) -> Prepared   scale once, make the mission
    locate(client) -> VehicleLocation                       where the vehicle stands (steady position)
    place(prepared, location, anchor=False) -> Prepared     the one start check, or anchoring there
    upload(client, prepared.mission, say=)                  every list verified, the fence enabled
    fly(client, prepared, timeout_s=, guard_m=, swap=) -> FlightResult    link.flight's monitor over events
    in_flight(client, prepared, events, ...) -> InFlight    zone events replanned in flight (``fly(swap=)``)
    verify(prepared, flight, swap=) -> FlightReport     (with the zone events' verdicts)
    upload_mission(...) / fly_uploaded(...)                 prepare + upload, fly + verify, in one call
    bundled_emulator(autopilot=, home=, speedup=) -> Emulator       the bundled emulator

Here and only here: the start tolerance (HOME_TOLERANCE_M), the flight timeout
(:func:`flight_timeout_s`), the verify margin the live guard trips at (:func:`verify_margin`),
the scaling of the map (``Prepared.world`` / ``Prepared.flown_plan``) and the emulator's start-up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from sitl.server import Emulator, SitlConfig

from . import autopilot_accuracy, validate
from .errors import HabcError, InputError, ScenarioError
from .frames import flown_case, geodetic_to_local, local_to_geodetic
from .events import ZoneEvent, load_events, scenario_events
from .geometry import first_conflict, nearest_obstacle
from .inflight import InFlight
from .link import steps
from .link.flight import FlightResult, Guard, Progress, fly_mission
from .link.items import FENCE, RALLY
from .link.protocol import VehicleClient
from .mission.items import ENDINGS, Mission, for_autopilot, mission_path_m, plan_to_mission
from .planning.plan import Plan, PlannerSettings, plan as run_planner, require_feasible
from .replan import ReplanSettings
from .scenario import Origin, Scenario, bundled_scenarios, load_scenario
from .verify import FlightReport, Track, default_verify_margin_m, verify_track, with_events

DEFAULT_SEED = 1
HOME_TOLERANCE_M = 2.0  # vehicle vs the case's start (a GNSS position is rarely better than ~1 m)
WALL_SLACK_S = 30.0  # wall seconds on top of a flight's vehicle-time budget (a busy machine)
FLIGHT_TIME_FACTOR = 3.0  # default budget: three times the planned flight at cruise speed ...
TAKEOFF_LANDING_S = 120.0  # ... plus takeoff and landing (vehicle seconds)
LOCATE_TIMEOUT_S = 90.0  # wall seconds for a steady position (PX4 SIH: ~45 s after boot)
EMULATOR_LISTEN = "tcp:127.0.0.1:0"

Say = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass(frozen=True)
class Prepared:
    """A case ready to fly: the map and plan as given (``scenario``, ``plan``, both unscaled) and as
    flown (``world``, ``flown_plan``: ``scale`` times larger), and the mission made from them."""

    scenario: Scenario
    plan: Plan
    scale: float
    world: Scenario
    flown_plan: Plan
    mission: Mission
    end: str = "land"
    fence: bool = False
    anchored: bool = False
    planned: bool = True  # the mission was made from the plan (not handed to prepare)


@dataclass(frozen=True)
class VehicleLocation:
    """Where the vehicle stands: lat/lon and its ground altitude (AMSL)."""

    lat_deg: float
    lon_deg: float
    ground_alt_m: float


# --------------------------------------------------------------------------- plan

def load(scenario: str | Path | Scenario) -> Scenario:
    """A Scenario from a bundled name (``"paper"``), a .toml path, or a Scenario (returned as is)."""
    if isinstance(scenario, Scenario):
        return scenario
    text = str(scenario)
    bundled = bundled_scenarios()
    if text in bundled:
        return load_scenario(bundled[text])
    path = Path(text).expanduser()
    if path.suffix == ".toml" or validate.is_file(path):
        if not validate.is_file(path):
            raise ScenarioError(f"scenario {text!r}: no such file")
        return load_scenario(path)
    raise ScenarioError(f"scenario {text!r}: not a bundled scenario ({', '.join(bundled)}) "
                        "or a .toml file")


def planner_settings(*, algorithm: str = "habc", bees: int | None = None, cycles: int | None = None,
                     waypoints: int | None = None, margin_m: float | None = None,
                     shortcut: bool = True) -> PlannerSettings:
    """PlannerSettings with the given fields, the defaults for the rest."""
    fields = {"algorithm": algorithm, "waypoints": waypoints, "margin_m": margin_m, "shortcut": shortcut}
    if bees is not None:
        fields["bees"] = bees
    if cycles is not None:
        fields["cycles"] = cycles
    return PlannerSettings(**fields)


def plan_case(scenario: str | Path | Scenario, case_id: str, *, seed: int | None = DEFAULT_SEED,
              settings: PlannerSettings | None = None, **setting_fields) -> Plan:
    """Plan one case and insist it is feasible (NoPathError otherwise).

    ``settings`` or the keyword fields of :func:`planner_settings` (``algorithm="abc"``,
    ``cycles=200``, ...) choose the planner."""
    scenario = load(scenario)
    scenario.case(case_id)  # ScenarioError naming the valid cases
    chosen = settings if settings is not None else planner_settings(**setting_fields)
    return require_feasible(run_planner(scenario, case_id, chosen, seed=seed))


# --------------------------------------------------------------------------- prepare

def prepare(scenario: Scenario, plan: Plan, *, autopilot: str = "ardupilot", end: str = "land",
            scale: float = 1.0, fence: bool = False, mission: Mission | None = None) -> Prepared:
    """Scale the map and the plan once, and make the mission for ``autopilot``. ``mission`` (tests)
    replaces the planned one, e.g. a straight line through an obstacle the planner never makes."""
    if end not in ENDINGS:
        raise InputError(f"end (--end) must be one of {', '.join(ENDINGS)}, got {end!r}")
    world, flown_plan = flown_case(scenario, plan, scale)
    planned = mission is None
    if planned:
        mission = plan_to_mission(plan, scenario, autopilot=autopilot, end=end, scale=scale, fence=fence)
    return Prepared(scenario=scenario, plan=plan, scale=float(scale), world=world, flown_plan=flown_plan,
                    mission=for_autopilot(mission, autopilot), end=end, fence=fence, planned=planned)


def for_vehicle(prepared: Prepared, autopilot: str) -> Prepared:
    """The same case for the autopilot the client found: a planned mission made again for it (its
    corner checks and holds follow that autopilot's corner model, mission.corner_cut.TrackModel),
    one handed to prepare laid out for it."""
    if prepared.planned and prepared.mission.autopilot != autopilot and not prepared.anchored:
        return prepare(prepared.scenario, prepared.plan, autopilot=autopilot, end=prepared.end,
                       scale=prepared.scale, fence=prepared.fence)
    return replace(prepared, mission=for_autopilot(prepared.mission, autopilot))


def locate(client: VehicleClient, *, timeout_s: float = LOCATE_TIMEOUT_S) -> VehicleLocation:
    """Where the vehicle stands, once its position is steady (link.steps.steady_position: PX4 SIH
    sends none for ~35 s after boot, then fixes up to 3.5 m off). Asks for the position stream
    first (real ArduPilot streams nothing unasked)."""
    if client.latest_position() is None:
        client.request_telemetry()
    here = steps.steady_position(client, timeout_s=timeout_s)
    return VehicleLocation(here.lat_deg, here.lon_deg, here.alt_m - here.rel_alt_m)


def offset_from_start_m(prepared: Prepared, location: VehicleLocation) -> float:
    """Horizontal distance of ``location`` from the case's start, on the flown map."""
    x, y = geodetic_to_local(location.lat_deg, location.lon_deg, prepared.world.origin)
    start = prepared.flown_plan.waypoints[0]
    return math.hypot(float(x) - start[0], float(y) - start[1])


def place(prepared: Prepared, location: VehicleLocation, *, anchor: bool = False,
          tolerance_m: float = HOME_TOLERANCE_M, remedy: str = "move the vehicle or pass --anchor-at-home",
          say: Say = _quiet) -> Prepared:
    """The one start check: the vehicle must stand within ``tolerance_m`` of the case's start
    (InputError naming ``remedy`` otherwise); with ``anchor`` the map is moved so that the start is
    where the vehicle stands, and the mission made again there. It also says when the verify
    margin is under what the vehicle's autopilot keeps (autopilot_accuracy.margin_note)."""
    note = autopilot_accuracy.margin_note(prepared.mission.autopilot, verify_margin(prepared.flown_plan), prepared.scale)
    if note:
        say(note)
    if anchor:
        # The map scales about its origin: the flown start (scaled) is what goes to the vehicle.
        scenario = anchor_at(prepared.scenario, prepared.flown_plan.waypoints[0], location.lat_deg,
                             location.lon_deg, location.ground_alt_m)
        say(f"anchored the map at the vehicle's position {location.lat_deg:.7f}, {location.lon_deg:.7f}")
        moved = prepare(scenario, prepared.plan, autopilot=prepared.mission.autopilot, end=prepared.end,
                        scale=prepared.scale, fence=prepared.fence)
        return replace(moved, anchored=True)
    off = offset_from_start_m(prepared, location)
    start = prepared.plan.waypoints[0]
    if off > tolerance_m:
        raise InputError(f"the vehicle is {off:.1f} m from the start of {prepared.plan.case} "
                         f"({start[0]:g}, {start[1]:g}; it stands at {location.lat_deg:.7f}, "
                         f"{location.lon_deg:.7f}; tolerance {tolerance_m:g} m): {remedy}")
    if prepared.end == "rtl" and off > 0:
        _check_rtl_leg(prepared, location)
    return prepared


def _check_rtl_leg(prepared: Prepared, location: VehicleLocation) -> None:
    """--end rtl: the mission flies back to the start, then RTL flies straight to where the vehicle
    took off; that last leg must keep the verify margin too."""
    x, y = geodetic_to_local(location.lat_deg, location.lon_deg, prepared.world.origin)
    leg = [tuple(prepared.flown_plan.waypoints[0]), (float(x), float(y))]
    why = first_conflict(prepared.world, leg, verify_margin(prepared.flown_plan))
    if why is not None:
        raise InputError(f"--end rtl: the vehicle stands off the start of {prepared.plan.case} and the "
                         f"straight RTL leg from the start to it is not clear ({why}): move the vehicle, "
                         "pass --anchor-at-home, or use --end land")


def anchor_at(scenario: Scenario, point: tuple[float, float], lat_deg: float, lon_deg: float,
              alt_m: float) -> Scenario:
    """The scenario moved so that local ``point`` lies at (lat_deg, lon_deg, alt_m AMSL)."""
    here = Origin(lat_deg=validate.latitude(lat_deg, "anchor_at"), lon_deg=validate.longitude(lon_deg, "anchor_at"),
                  alt_m=validate.altitude(alt_m, "anchor_at"))
    lat, lon, _ = local_to_geodetic(-point[0], -point[1], here)
    return replace(scenario, origin=Origin(lat_deg=float(lat), lon_deg=float(lon), alt_m=alt_m))


def home_at(scenario: Scenario, point) -> tuple[float, float, float, float]:
    """A vehicle home (lat, lon, alt AMSL, heading) on the ground at local ``point`` of the map."""
    lat, lon, _ = local_to_geodetic(point[0], point[1], scenario.origin)
    return float(lat), float(lon), float(scenario.origin.alt_m), 0.0


# --------------------------------------------------------------------------- upload

def upload(client: VehicleClient, mission: Mission, *, say: Say = print) -> None:
    """Upload and verify ``mission`` (laid out for the vehicle's autopilot), fence and rally too.
    A mission without MISSION items (a fence or rally file) leaves the vehicle's mission alone."""
    mission = for_autopilot(mission, client.autopilot)
    for note in mission.hold_notes():
        say(note)
    if mission.items:
        say(client.upload_verified(list(mission.items)))
    if mission.fence_items:
        say(client.upload_verified(list(mission.fence_items), mission_type=FENCE))
        if client.enable_fence():
            say("fence enabled")
    if mission.rally_items:
        say(client.upload_verified(list(mission.rally_items), mission_type=RALLY))


# --------------------------------------------------------------------------- fly

def verify_margin(plan: Plan, margin_m: float | None = None) -> float:
    """The clearance a flown track must keep (and the live guard's threshold): ``margin_m``, or
    habc_mission.verify's default (half the plan's margin)."""
    return float(default_verify_margin_m(plan.margin_m) if margin_m is None else margin_m)


def flight_timeout_s(prepared: Prepared, *, speedup: float = 1.0, vehicle_s: float | None = None) -> float:
    """Wall seconds a flight may take: ``vehicle_s`` of vehicle time (default three times the
    planned flight at cruise speed, out and back for --end rtl, plus takeoff and landing) at the
    emulator's ``speedup``, plus WALL_SLACK_S."""
    if vehicle_s is None:
        legs = 2 if prepared.end == "rtl" else 1
        speed = max(prepared.world.flight.speed_m_s, 0.1)
        vehicle_s = FLIGHT_TIME_FACTOR * legs * prepared.flown_plan.length_m / speed + TAKEOFF_LANDING_S
    return vehicle_s / max(speedup, 1.0) + WALL_SLACK_S


def fly(client: VehicleClient, prepared: Prepared, *, timeout_s: float, guard_m: float | None = None,
        verify_margin_m: float | None = None, on_progress: Callable[[Progress], None] | None = None,
        guard: bool = True, swap: InFlight | None = None) -> FlightResult:
    """Fly the uploaded mission and record the track (link.flight.fly_mission). The live guard
    trips at ``guard_m`` (map metres, scaled), or else at the verify margin; ``guard=False`` flies
    without it (a simulator comparison that needs the whole track). With ``swap`` (:func:`in_flight`)
    the zone events are replanned in flight, and the guard knows each zone from the moment the
    vehicle could avoid it."""
    world = prepared.world
    threshold = verify_margin(prepared.flown_plan, verify_margin_m) if guard_m is None else guard_m * prepared.scale
    clearance = swap.clearance if swap is not None else (lambda x, y: nearest_obstacle(world, [(x, y)]))
    live_guard = Guard(clearance, threshold) if guard else None
    client.request_telemetry()
    flight = fly_mission(client, items=list(prepared.mission.items),
                         to_local=lambda lat, lon: to_local(world, lat, lon), altitude_m=world.flight.altitude_m,
                         timeout_s=timeout_s, guard=live_guard, on_progress=on_progress, end=prepared.end,
                         observer=swap)
    if swap is not None:
        try:
            swap.finish()
        except HabcError as error:
            error.flight = flight
            raise
    return flight


def in_flight(client: VehicleClient, prepared: Prepared, events, *, settings: ReplanSettings | None = None,
              seed: int | None = DEFAULT_SEED, speedup: float = 1.0, say: Say = print) -> InFlight:
    """The observer that replans ``events`` (habc_mission.events) in flight, for :func:`fly`."""
    check_swap_end(prepared.end)
    return InFlight(client, prepared, tuple(events), settings=settings or ReplanSettings(), seed=seed or 0,
                    speedup=speedup, say=say)


def check_swap_end(end: str) -> None:
    """In-flight replanning flies on to the goal: not with --end rtl (InputError)."""
    if end == "rtl":
        raise InputError("--events with --end rtl: a mission swapped in flight would fly its new path back; "
                         "use --end land or --end loiter")


def events_of(scenario: Scenario, events_file: str | Path | None = None) -> tuple[ZoneEvent, ...]:
    """The zone events of a flight: those of ``events_file`` (``fly --events``), else the
    scenario file's own [[events]]."""
    if events_file is not None:
        return load_events(events_file, scenario)
    source = Path(scenario.source) if scenario.source else None
    if source is not None and source.suffix == ".toml" and validate.is_file(source):
        return scenario_events(source, scenario)
    return ()


class ItemLines:
    """An ``on_progress`` for :func:`fly`: one line per mission item (not one per position), with
    the live clearance to the nearest obstacle."""

    def __init__(self, prepared: Prepared, say: Say):
        self.world, self.say, self.shown = prepared.world, say, ""

    def __call__(self, p: Progress) -> None:
        item = str(p).split(",")[0]
        if item != self.shown:
            self.shown = item
            name, clearance = nearest_obstacle(self.world, [(p.x_m, p.y_m)])
            self.say(f"{p}, clearance {clearance:.2f} m to {name}")


def to_local(scenario: Scenario, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """A position to the scenario's local (x_m east, y_m north)."""
    x, y = geodetic_to_local(lat_deg, lon_deg, scenario.origin)
    return float(x), float(y)


# --------------------------------------------------------------------------- verify

def track_of(flight: FlightResult) -> Track:
    return Track(t_s=flight.t_s, x_m=flight.x_m, y_m=flight.y_m, alt_m=flight.alt_m)


def verify(prepared: Prepared, flight: FlightResult, *, verify_margin_m: float | None = None,
           swap: InFlight | None = None) -> FlightReport:
    """The flown track against the plan (habc_mission.verify.verify_track), cross-track against the
    mission's path (what the vehicle was told to fly) and, with ``swap``, against every zone from
    the moment the vehicle could have avoided it (the report's events)."""
    margin = verify_margin(prepared.flown_plan, verify_margin_m)
    report = verify_track(prepared.scenario, prepared.plan, track_of(flight), margin_m=margin, scale=prepared.scale,
                          mission_path_m=mission_path_m(prepared.mission, prepared.world))
    return report if swap is None else with_events(report, swap.report(flight, margin))


def report_value(report, name: str) -> float:
    value = getattr(report, name, None)
    return float("nan") if value is None else float(value)


def report_reason(report) -> str:
    """Why a FlightReport failed, in one line."""
    if report.passed:
        return "pass"
    names = ", ".join(repr(v) for v in report.violations)
    zones = ", ".join(repr(e["zone"]) for e in getattr(report, "events", []) if e.get("passed") is False)
    if not names:
        return f"track entered the verify margin ({report.verify_margin_m:.3f} m) of zone {zones} after it appeared"
    return f"track entered the verify margin ({report.verify_margin_m:.3f} m) of {names}" + \
        (f", and of zone {zones} after it appeared" if zones else "")


def report_line(report) -> str:
    """One line for a console: verdict, clearance, cross-track, lengths, duration."""
    verdict = "PASS" if report.passed else f"FAIL ({report_reason(report)})"
    return (f"{verdict}: min clearance {report.min_clearance_m:.2f} m to {report.nearest_obstacle}, "
            f"max cross-track {report.max_cross_track_m:.2f} m, "
            f"flown {report.flown_length_m:.2f} m of {report.planned_length_m:.2f} m planned "
            f"in {report.flown_duration_s:.1f} s")


# --------------------------------------------------------------------------- in one call

def upload_mission(client: VehicleClient, plan: Plan, scenario: Scenario, *, end: str = "land",
                   fence: bool = False, progress: Say = _quiet) -> Mission:
    """prepare for the client's autopilot and upload; the mission, as uploaded."""
    prepared = prepare(scenario, plan, autopilot=client.autopilot, end=end, fence=fence)
    upload(client, prepared.mission, say=progress)
    return prepared.mission


def fly_uploaded(client: VehicleClient, scenario: Scenario, plan: Plan, mission: Mission, *, timeout_s: float,
                 verify_margin_m: float | None = None, end: str = "land",
                 on_progress: Callable[[Progress], None] | None = None, guard: bool = True):
    """fly the uploaded ``mission`` of ``plan`` and verify it: (FlightResult, FlightReport). A landed
    flight whose track fails verification is a report with passed False, not an exception."""
    prepared = prepare(scenario, plan, autopilot=client.autopilot, end=end, mission=mission)
    flight = fly(client, prepared, timeout_s=timeout_s, verify_margin_m=verify_margin_m,
                 on_progress=on_progress or ItemLines(prepared, _quiet), guard=guard)
    return flight, verify(prepared, flight, verify_margin_m=verify_margin_m)


# --------------------------------------------------------------------------- the bundled emulator

def bundled_emulator(*, autopilot: str, home, speedup: float, signing_key: bytes | None = None,
                     prearm_delay_s: float | None = None):
    """The bundled emulator (in-process, listening on a free local TCP port) with its vehicle on the
    ground at ``home`` (lat, lon, alt AMSL, heading). ``with`` starts and stops it.
    ``prearm_delay_s``: vehicle seconds before it can arm (None: the autopilot's, PX4 38 s)."""
    signing = {"signing_key": signing_key} if signing_key else {}
    config = SitlConfig(autopilot=autopilot, home=tuple(home), speedup=speedup, listen=EMULATOR_LISTEN,
                        prearm_delay_s=prearm_delay_s, **signing)
    return Emulator(config)


def emulator_connection(emulator) -> str:
    return f"tcp:127.0.0.1:{emulator.tcp_port}"
