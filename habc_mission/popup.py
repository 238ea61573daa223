"""Pop-up cases flown through the flight pipeline (issue 14): a zone appears across the planned path.

    popup_events(scenario, path, *, fraction, ahead_m, radius_m) -> (ZoneEvent,)
    fly_popup(scenario, case_id, *, fraction, seed, autopilot, speedup, ...) -> PopupFlight
    popup_rows(flights) -> [dict]                     one row per flight (tools/bench_replan.py --fly)

A pop-up case is a case of a map planned with plan() and a seed, and one circular zone of
``radius_m`` centred on the planned path at ``fraction`` of its length that becomes known when the
vehicle has flown to ``ahead_m`` metres of path before the zone's centre (its event's
``at_fraction``). It is flown on the bundled emulator exactly as ``habc-mission fly --events``
flies it: pipeline.prepare, upload, in_flight, fly, verify.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import pipeline
from .errors import HabcError, InputError
from .events import ZoneEvent, events_from_dict
from .geometry import path_length_m
from .inflight import point_at
from .link.client import open_client
from .planning.plan import PlannerSettings
from .replan import ReplanSettings
from .scenario import Scenario

CONNECT_TIMEOUT_S = 30.0
EXIT_CODES = {"NoPathError": 3, "ClearanceViolation": 4}  # every other HabcError here: 5 (link/vehicle)


@dataclass
class PopupFlight:
    """How one pop-up case flew: the report (None when the flight did not end), its exit code."""

    map: str
    case: str
    seed: int
    fraction: float
    autopilot: str
    exit_code: int
    error: str = ""
    report: object | None = None
    events: list[dict] = field(default_factory=list)
    wall_s: float = 0.0


def popup_events(scenario: Scenario, path, *, fraction: float, ahead_m: float, radius_m: float,
                 name: str = "popup") -> tuple[ZoneEvent, ...]:
    """The event of one pop-up case (module docstring), checked as an events file is."""
    p = np.asarray(path, float)
    length = path_length_m(p)
    centre = point_at(p, fraction * length)
    at = max(0.0, fraction * length - ahead_m) / length
    table = {"at_fraction": float(at), "action": "add",
             "zone": {"name": name, "circle": {"center": [float(centre[0]), float(centre[1])], "radius": radius_m}}}
    return events_from_dict({"events": [table]}, scenario, source=f"pop-up {fraction:g}")


def fly_popup(scenario: Scenario, case_id: str, *, fraction: float, seed: int, autopilot: str = "ardupilot",
              speedup: float = 10.0, ahead_m: float = 3.0, radius_m: float = 0.35,
              replan: ReplanSettings | None = None, say=lambda _: None) -> PopupFlight:
    """Plan ``case_id`` with ``seed``, fly it on the bundled emulator with the pop-up zone at
    ``fraction`` of the path, verify; never raises a HabcError (it is the row's exit code)."""
    began = time.perf_counter()
    row = PopupFlight(map=scenario.name, case=case_id, seed=seed, fraction=fraction, autopilot=autopilot, exit_code=0)
    swap = None
    try:
        plan = pipeline.plan_case(scenario, case_id, seed=seed, settings=PlannerSettings())
        events = popup_events(scenario, plan.waypoints, fraction=fraction, ahead_m=ahead_m, radius_m=radius_m)
        prepared = pipeline.prepare(scenario, plan, autopilot=autopilot)
        home = pipeline.home_at(prepared.world, prepared.flown_plan.waypoints[0])
        with pipeline.bundled_emulator(autopilot=autopilot, home=home, speedup=speedup) as emulator, \
                open_client(pipeline.emulator_connection(emulator), timeout_s=CONNECT_TIMEOUT_S) as client:
            pipeline.upload(client, prepared.mission, say=say)
            swap = pipeline.in_flight(client, prepared, events, settings=replan, seed=seed, speedup=speedup, say=say)
            flight = pipeline.fly(client, prepared, timeout_s=pipeline.flight_timeout_s(prepared, speedup=speedup),
                                  swap=swap)
        row.report = pipeline.verify(prepared, flight, swap=swap)
        row.events = row.report.events
        row.exit_code = 0 if row.report.passed else 4
    except HabcError as error:
        row.exit_code = EXIT_CODES.get(type(error).__name__, 2 if isinstance(error, InputError) else 5)
        row.error = str(error)
        if swap is not None and getattr(error, "flight", None) is not None:
            row.events = swap.report(error.flight, pipeline.verify_margin(prepared.flown_plan))
    row.wall_s = time.perf_counter() - began
    return row


def popup_rows(flights) -> list[dict]:
    """One flat row per flight: the verdict, and the first zone's replan, upload and swap times."""
    rows = []
    for f in flights:
        first = next((e for e in f.events if e.get("action") == "add"), {})
        rows.append({"map": f.map, "case": f.case, "seed": f.seed, "fraction": f.fraction, "autopilot": f.autopilot,
                     "exit_code": f.exit_code, "passed": f.exit_code == 0, "error": f.error,
                     "replan_s": first.get("replan_s"), "upload_s": first.get("upload_s"),
                     "swap_s": first.get("swap_s"), "braked": first.get("braked"),
                     "brake_avoidable": first.get("brake_avoidable"),
                     "clearance_after_m": first.get("clearance_after_m"),
                     "min_clearance_m": None if f.report is None else f.report.min_clearance_m,
                     "wall_s": f.wall_s})
    return rows
