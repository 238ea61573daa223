"""Scripted test flights: fly every case of a scenario in turn and report on all of them.

    Campaign(scenario, cases=None, settings=CampaignSettings()).run() -> CampaignReport
    fly_case(scenario, case_id, **settings) -> CaseResult       (one case, its own link)
    CampaignReport.write(out_dir) -> [campaign.md, campaign.json, campaign.csv, campaign.png]

Between cases the vehicle must be back on the ground at the next start:
- on the bundled emulator (``connect=None``) one emulator serves the whole campaign; after each
  case the vehicle is landed, disarmed and moved (in-process) to the next case's start, which is
  also its new home;
- on a real autopilot (SITL) nothing can move it, so ``anchor_at_vehicle=True`` re-anchors each
  case's map so that its start is where the vehicle stands (the previous case's goal). Without it
  the vehicle's home must already be at the case's start (restart the SITL with ``--home`` there,
  see docs/ground-station.md).

One row per case: planned length, flown length, minimum clearance of the flown track, largest
cross-track error, duration (vehicle time from takeoff to landing) and pass/fail. A case fails on a
clearance violation, a link or vehicle error, or no feasible plan; the campaign goes on with the
next case and its exit code is the most serious failure (5 link, 4 clearance, 3 no path, 0 all pass).
"""
from __future__ import annotations

import csv
import io
import json
import math
import time
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import matplotlib

from . import frames, pipeline, validate
from .bench.executors import EXECUTORS, open_executor
from .errors import ClearanceViolation, HabcError, InputError, LinkError, LinkTimeout
from .link import steps
from .link.client import BACKENDS, open_client
from .link.connection import parse_connection
from .mission.items import ENDINGS
from .scenario import Scenario

Point2 = tuple[float, float]
Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass(frozen=True)
class CampaignSettings:
    """How each case is planned and flown."""

    connect: str | None = None  # pymavlink connection string; None = the bundled emulator
    speedup: float = 20.0  # emulator only: simulated seconds per wall-clock second
    autopilot: str = "ardupilot"  # emulator only: the personality it plays (ardupilot | px4)
    backend: str = "pymavlink"  # pymavlink | mavsdk (MAVSDK-Python; bundled emulator only)
    algorithm: str = "habc"
    seed: int | None = pipeline.DEFAULT_SEED
    fence: bool = False
    end: str = "land"
    scale: float = 1.0  # fly the map this many times larger (PX4 SIH needs 5: docs/px4-sih.md)
    anchor_at_vehicle: bool = False
    connect_timeout_s: float = 30.0
    flight_timeout_s: float = 300.0  # vehicle seconds per case
    verify_margin_m: float | None = None  # None = habc_mission.verify's default

    def __post_init__(self):
        validate.number(self.speedup, "", 0.0, validate.MAX_SPEEDUP, low_open=True, what="speedup (--speedup)")
        frames.check_scale(self.scale)
        for name in ("connect_timeout_s", "flight_timeout_s"):
            validate.number(getattr(self, name), "", 0.0, validate.MAX_TIMEOUT_S, low_open=True, what=name)
        if self.verify_margin_m is not None:
            validate.number(self.verify_margin_m, "", 0.0, validate.MAX_MAP_EXTENT_M, what="verify_margin_m")
        if self.connect is not None:
            parse_connection(self.connect)
        if self.seed is not None:
            validate.integer(self.seed, "", 0, 2 ** 63 - 1, what="seed (--seed)")
        pipeline.planner_settings(algorithm=self.algorithm)  # an unknown algorithm: now, not once per case
        if self.end not in ENDINGS:
            raise InputError(f"end must be one of {', '.join(ENDINGS)}, got {self.end!r}")
        if self.backend not in BACKENDS:
            raise InputError(f"backend (--backend) must be one of {', '.join(BACKENDS)}, got {self.backend!r}")


@dataclass(frozen=True)
class CaseResult:
    """One flown (or failed) case."""

    case: str
    passed: bool
    verdict: str  # "pass", or why it failed (one line)
    exit_code: int  # 0 pass, 3 no path, 4 clearance violated, 5 link or vehicle error
    planned_length_m: float = math.nan
    flown_length_m: float = math.nan
    min_clearance_m: float = math.nan  # of the flown track, to the obstacles (not inflated)
    max_cross_track_m: float = math.nan
    duration_s: float = math.nan
    legs_duration_s: float = math.nan  # vehicle seconds from leaving the start to reaching the goal
    planned: tuple[Point2, ...] = ()  # local metres, start first
    track: tuple[Point2, ...] = ()  # flown, local metres
    report: dict | None = None  # habc_mission.verify FlightReport.to_json()

    ROW = ("case", "planned_length_m", "flown_length_m", "min_clearance_m", "max_cross_track_m",
           "duration_s", "legs_duration_s", "passed", "verdict")

    def row(self) -> dict:
        return {name: getattr(self, name) for name in self.ROW}

    def to_json(self) -> dict:
        data = self.row()
        data["exit_code"] = self.exit_code
        data["planned"] = [list(p) for p in self.planned]
        data["track"] = [list(p) for p in self.track]
        data["report"] = self.report
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in data.items()}


@dataclass
class CampaignReport:
    scenario: Scenario
    target: str  # "bundled emulator (ardupilot)" or the connection string
    settings: CampaignSettings
    results: list[CaseResult] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.results) and all(r.passed for r in self.results)

    @property
    def exit_code(self) -> int:
        codes = {r.exit_code for r in self.results if not r.passed}
        for code in (5, 4, 3, 2, 1):
            if code in codes:
                return code
        return 0 if self.results else 2

    def summary(self) -> str:
        good = sum(r.passed for r in self.results)
        return (f"campaign {self.scenario.name} on {self.target}: {good} of {len(self.results)} "
                f"cases passed" + ("" if self.passed else
                                   " (failed: " + ", ".join(r.case for r in self.results if not r.passed) + ")"))

    # ------------------------------------------------------------------ files
    def to_json(self) -> dict:
        return {"scenario": self.scenario.name, "target": self.target, "passed": self.passed,
                "settings": asdict(self.settings), "cases": [r.to_json() for r in self.results]}

    def to_csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=CaseResult.ROW, lineterminator="\n")
        writer.writeheader()
        for result in self.results:
            writer.writerow({k: _fmt(v) for k, v in result.row().items()})
        return buffer.getvalue()

    def to_markdown(self, picture: str | None = "campaign.png") -> str:
        lines = [f"# Campaign: scenario {self.scenario.name} on {self.target}", "",
                 self.summary() + ".", "",
                 f"Planner {self.settings.algorithm} (seed {self.settings.seed}), "
                 f"margin {self.scenario.margin_m:g} m, speed {self.scenario.flight.speed_m_s:g} m/s"
                 + (f", emulator speed-up {self.settings.speedup:g}" if self.settings.connect is None else "")
                 + (", geofence uploaded" if self.settings.fence else "") + ".", "",
                 "| case | planned (m) | flown (m) | min clearance (m) | max cross-track (m) "
                 "| duration (s) | start to goal (s) | result |",
                 "|---|---:|---:|---:|---:|---:|---:|---|"]
        for r in self.results:
            result = "pass" if r.passed else f"FAIL: {r.verdict}"
            lines.append(f"| {r.case} | {_fmt(r.planned_length_m)} | {_fmt(r.flown_length_m)} | "
                         f"{_fmt(r.min_clearance_m)} | {_fmt(r.max_cross_track_m)} | "
                         f"{_fmt(r.duration_s, 1)} | {_fmt(r.legs_duration_s, 1)} | {result} |")
        if picture:
            lines += ["", f"![flown tracks]({picture})"]
        return "\n".join(lines) + "\n"

    def write(self, out_dir: str | Path) -> list[Path]:
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise InputError(f"--out {out}: cannot create directory: {error.strerror}") from None
        paths = [out / "campaign.md", out / "campaign.json", out / "campaign.csv", out / "campaign.png"]
        try:
            paths[0].write_text(self.to_markdown(paths[3].name))
            paths[1].write_text(json.dumps(self.to_json(), indent=2) + "\n")
            paths[2].write_text(self.to_csv())
            draw_campaign_png(self, paths[3])
        except OSError as error:
            raise InputError(f"--out {out}: cannot write: {error.strerror or error}") from None
        return paths


def _fmt(value, digits: int = 2):
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.{digits}f}"
    return value


def draw_campaign_png(report: CampaignReport, path: Path) -> None:
    """Obstacles with their margins, and every case's planned path (dashed) and flown track."""
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenario = report.scenario
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    try:
        for obstacle in scenario.obstacles:
            xs, ys = obstacle.geometry.exterior.xy
            ax.fill(xs, ys, color="0.35", zorder=2)
            mx, my = obstacle.inflated(scenario.margin_m).exterior.xy
            ax.plot(mx, my, color="0.55", linestyle=":", linewidth=1, zorder=2)
        colours = plt.get_cmap("tab20")
        for i, r in enumerate(report.results):
            colour = colours((2 * i) % 20 + (2 * i // 20) % 2)  # dark shades first, then light
            if r.planned:
                px, py = zip(*r.planned)
                ax.plot(px, py, linestyle="--", linewidth=0.8, color=colour, zorder=3)
                ax.plot(px[0], py[0], "o", color=colour, markersize=4, zorder=4)
                ax.plot(px[-1], py[-1], "*", color=colour, markersize=7, zorder=4)
            if r.track:
                tx, ty = zip(*r.track)
                ax.plot(tx, ty, linewidth=1.6, color=colour, zorder=5,
                        label=f"{r.case} {'pass' if r.passed else 'FAIL'}")
        (x0, y0), (x1, y1) = scenario.bounds_min, scenario.bounds_max
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(report.summary(), fontsize=9)
        ax.grid(True, linewidth=0.3)
        if any(r.track for r in report.results):
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0)
        fig.savefig(path, bbox_inches="tight")
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------------- one case

def _failed(case_id: str, error: BaseException, plan=None) -> CaseResult:
    """A failed row; a flight cut short (the live guard, a failsafe) keeps the track it flew."""
    flight = getattr(error, "flight", None)
    return CaseResult(case=case_id, passed=False, verdict=str(error).splitlines()[0][:300],
                      exit_code=getattr(error, "exit_code", 1),
                      planned_length_m=plan.length_m if plan is not None else math.nan,
                      duration_s=float(flight.duration_s) if flight is not None else math.nan,
                      planned=tuple(tuple(map(float, p)) for p in plan.waypoints) if plan is not None else (),
                      track=tuple(zip(map(float, flight.x_m), map(float, flight.y_m))) if flight is not None else ())


def _result(case_id: str, plan, flight, report) -> CaseResult:
    passed = bool(report.passed)
    return CaseResult(
        case=case_id, passed=passed,
        verdict="pass" if passed else pipeline.report_reason(report),
        exit_code=0 if passed else ClearanceViolation.exit_code,
        planned_length_m=float(plan.length_m),
        flown_length_m=pipeline.report_value(report, "flown_length_m"),
        min_clearance_m=pipeline.report_value(report, "min_clearance_m"),
        max_cross_track_m=pipeline.report_value(report, "max_cross_track_m"),
        duration_s=float(flight.duration_s),
        legs_duration_s=pipeline.report_value(report, "legs_duration_s"),
        planned=tuple(tuple(map(float, p)) for p in plan.waypoints),
        track=tuple(zip(map(float, flight.x_m), map(float, flight.y_m))),
        report=report.to_json())


# ---------------------------------------------------------------------------- where cases fly

class _Target:
    """A vehicle the campaign flies on: ``client``, ``label``, ``prepare`` before each case."""

    client = None
    label = ""
    speedup = 1.0  # vehicle seconds per wall second

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self.client is not None:
            self.client.close()

    def place(self, prepared: pipeline.Prepared, case) -> pipeline.Prepared:
        """Put the vehicle on the ground at the case's start; the case as it flies there."""
        raise NotImplementedError

    def recover(self) -> None:
        """After a failed case: bring the vehicle down if it can be (best effort)."""


class _VehicleTarget(_Target):
    """A real autopilot (or SITL) at a connection string."""

    def __init__(self, settings: CampaignSettings):
        self.settings = settings
        self.client = _open_patiently(settings.connect, settings.connect_timeout_s, backend=settings.backend)
        backend = "" if settings.backend == "pymavlink" else f" ({settings.backend})"
        self.label = f"{'ArduPilot' if self.client.autopilot == 'ardupilot' else 'PX4'} at {settings.connect}{backend}"

    def place(self, prepared: pipeline.Prepared, case) -> pipeline.Prepared:
        _wait_disarmed(self.client, timeout_s=LANDING_WAIT_S)
        steps.wait_home(self.client, timeout_s=self.settings.connect_timeout_s)
        return pipeline.place(prepared, pipeline.locate(self.client), anchor=self.settings.anchor_at_vehicle,
                              remedy="use --anchor-at-vehicle or restart the SITL with its home at the start")

    def recover(self) -> None:
        """A failed case may leave the vehicle flying (the guard's RTL, a failsafe): land it."""
        if self.client.armed:
            try:
                self.client.land()
            except HabcError:
                pass


LANDING_WAIT_S = 120.0  # a real vehicle landing after a failed case (RTL or LAND from a few metres)


class _EmulatorTarget(_Target):
    """The bundled emulator, in-process: one emulator and one link for the whole campaign; before
    each case the vehicle is put on the ground, disarmed, at the case's start (its new home)."""

    def __init__(self, settings: CampaignSettings, scenario: Scenario, first_case):
        self.speedup = settings.speedup
        self.emulator = pipeline.bundled_emulator(autopilot=settings.autopilot,
                                                  home=pipeline.home_at(scenario, first_case.start),
                                                  speedup=settings.speedup).start()
        try:
            self.client = open_client(pipeline.emulator_connection(self.emulator), backend=settings.backend,
                                      timeout_s=settings.connect_timeout_s)
        except BaseException:
            self.emulator.stop()
            raise
        backend = "" if settings.backend == "pymavlink" else f", {settings.backend}"
        self.label = f"the bundled emulator ({settings.autopilot}, speed-up {settings.speedup:g}{backend})"
        self._fresh = True

    def place(self, prepared: pipeline.Prepared, case) -> pipeline.Prepared:
        if not self._fresh:
            self.emulator.reset_vehicle(pipeline.home_at(prepared.world, prepared.flown_plan.waypoints[0]))
        self._fresh = False
        return prepared

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.emulator.stop()


def _open_patiently(conn_str: str, timeout_s: float, *, backend: str = "pymavlink"):
    """open_client, retrying a refused connection (a SITL container still starting) until the
    heartbeat timeout; then its error (LinkError "cannot open ...", LinkTimeout "no heartbeat")."""
    deadline = time.monotonic() + timeout_s
    wait_s = timeout_s
    while True:
        try:
            return open_client(conn_str, backend=backend, timeout_s=wait_s)
        except LinkTimeout:
            raise
        except LinkError:
            if time.monotonic() + 1.0 >= deadline:
                raise
            time.sleep(1.0)
            wait_s = round(max(1.0, deadline - time.monotonic()), 1)


def _wait_disarmed(client, *, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while client.armed and time.monotonic() < deadline:
        time.sleep(0.1)
    if client.armed:
        raise LinkError(f"vehicle still armed {timeout_s:g} s after the previous case")


# ---------------------------------------------------------------------------- the campaign

class Campaign:
    """Fly ``cases`` (default: all) of ``scenario``; see the module docstring. ``run(workers=N)``
    flies them N at a time, each on its own emulator (``executor="dask"``: on a Dask cluster)."""

    def __init__(self, scenario: str | Path | Scenario, cases: Sequence[str] | None = None,
                 settings: CampaignSettings | None = None, **setting_fields):
        self.scenario = pipeline.load(scenario)
        self.settings = replace(settings or CampaignSettings(), **setting_fields)
        self.cases = list(cases) if cases else [c.id for c in self.scenario.cases]
        for case_id in self.cases:
            self.scenario.case(case_id)  # ScenarioError naming the valid ones
        # the map as flown (--scale), for the report; a map too large for --scale fails here, once
        self.flown_scenario = frames.scale_scenario(self.scenario, self.settings.scale)

    def _target(self, first_case: str | None = None) -> _Target:
        if self.settings.connect is None:
            flown = self.flown_scenario  # the vehicle starts at the case's start as flown (--scale)
            return _EmulatorTarget(self.settings, flown, flown.case(first_case or self.cases[0]))
        return _VehicleTarget(self.settings)

    def run(self, progress: Progress = _quiet, *, workers: int = 1, executor: str = "local",
            scheduler: str | None = None) -> CampaignReport:
        """Every case, in order (``workers`` > 1 or ``executor="dask"``: in parallel, see
        :func:`fly_case_alone`; the report lists the cases in order all the same)."""
        if workers == 1 and executor == "local":
            with self._target() as target:
                report = CampaignReport(scenario=self.flown_scenario, target=target.label, settings=self.settings)
                for case_id in self.cases:
                    progress(f"{case_id}: planning with {self.settings.algorithm}")
                    result = self.fly(target, case_id, progress)
                    report.results.append(result)
                    progress(f"{case_id}: {_result_line(result)}")
            return report
        return self._run_parallel(progress, workers=workers, executor=executor, scheduler=scheduler)

    def _run_parallel(self, progress: Progress, *, workers: int, executor: str, scheduler: str | None):
        if executor not in EXECUTORS:
            raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
        if self.settings.connect is not None:
            raise InputError("--workers / --executor dask fly on the bundled emulator only: one real "
                             "vehicle flies one case at a time")
        s = self.settings
        label = (f"the bundled emulator ({s.autopilot}, speed-up {s.speedup:g}"
                 f"{'' if s.backend == 'pymavlink' else ', ' + s.backend}), one per case")
        results: dict[str, CaseResult] = {}
        with open_executor(executor, workers=workers, scheduler=scheduler) as (pool, slots):
            progress(f"flying {len(self.cases)} cases, {slots} at a time ({executor})")
            futures = {pool.submit(fly_case_alone, self.scenario, case_id, s): case_id for case_id in self.cases}
            for future in as_completed(futures):
                result = future.result()
                results[result.case] = result
                progress(f"{result.case}: {_result_line(result)}")
        report = CampaignReport(scenario=self.flown_scenario, target=label, settings=s)
        report.results = [results[case_id] for case_id in self.cases]
        return report

    def fly(self, target: _Target, case_id: str, progress: Progress = _quiet, *, plan=None) -> CaseResult:
        """Plan (unless ``plan`` is given), upload, fly and verify one case on ``target``;
        every HabcError becomes a failed row."""
        case = self.scenario.case(case_id)
        s = self.settings
        say = lambda line: progress(f"{case_id}: {line}")  # noqa: E731
        try:
            if plan is None:
                plan = pipeline.plan_case(self.scenario, case_id, algorithm=s.algorithm, seed=s.seed)
            prepared = pipeline.prepare(self.scenario, plan, autopilot=target.client.autopilot, end=s.end,
                                        scale=s.scale, fence=s.fence)
            prepared = target.place(prepared, case)
            pipeline.upload(target.client, prepared.mission, say=say)
            flight = pipeline.fly(target.client, prepared, verify_margin_m=s.verify_margin_m,
                                  timeout_s=pipeline.flight_timeout_s(prepared, speedup=target.speedup,
                                                                      vehicle_s=s.flight_timeout_s),
                                  on_progress=pipeline.ItemLines(prepared, say))
            report = pipeline.verify(prepared, flight, verify_margin_m=s.verify_margin_m)
        except HabcError as error:
            target.recover()
            return _failed(case_id, error, frames.scale_plan(plan, s.scale) if plan is not None else None)
        return _result(case_id, prepared.flown_plan, flight, report)  # the plan as flown (--scale)


def _result_line(r: CaseResult) -> str:
    if not r.passed:
        return f"FAIL: {r.verdict}"
    return (f"pass: flown {r.flown_length_m:.2f} m of {r.planned_length_m:.2f} m planned, "
            f"min clearance {r.min_clearance_m:.2f} m, max cross-track {r.max_cross_track_m:.2f} m, "
            f"{r.duration_s:.1f} s")


def fly_case_alone(scenario: Scenario, case_id: str, settings: CampaignSettings, *, plan=None) -> CaseResult:
    """One case of a campaign on its own target (a fresh bundled emulator unless ``connect``): what
    each worker of a parallel campaign runs (module level, so that a process pool can pickle it)."""
    campaign = Campaign(scenario, cases=[case_id], settings=settings)
    with campaign._target() as target:
        return campaign.fly(target, case_id, plan=plan)


def fly_case(scenario: str | Path | Scenario, case_id: str, *, plan=None, **setting_fields) -> CaseResult:
    """One case of a campaign on its own target (the bundled emulator unless ``connect=``)."""
    return fly_case_alone(pipeline.load(scenario), case_id, CampaignSettings(**setting_fields), plan=plan)
