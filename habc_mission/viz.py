"""Pictures of a flight: a rerun recording (.rrd) and a PNG of planned vs flown.

Recording layout (local frame, metres; the timeline ``sim_time`` is the vehicle's time in seconds):
    /world/obstacles/<name>   static   obstacle outlines
    /world/margins/<name>     static   the same inflated by the planning margin
    /world/verify/<name>      static   ... and by the verify margin
    /world/plan               static   planned path (line) and /world/plan/waypoints (points)
    /world/track              sim_time flown position (a point per sample)
    /world/track/line         static   the whole flown track
    /plots/clearance          sim_time distance to the nearest obstacle (scalar series)
    /plots/mission_item       sim_time current mission item (scalar series)
    /mission/log              sim_time progress messages
    /report                   static   the verdict (markdown)

One ``log_<thing>()`` function per stream; each takes the RecordingStream first. rerun and
matplotlib are imported only inside the functions that need them.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from .errors import InputError
from .frames import e7_to_local, flown_case, geodetic_to_local
from .mission.fence import fence_items_to_shapes
from .missionfiles.common import GLOBAL_FRAMES
from .missionfiles.qgc_plan import complex_areas
from .missionfiles.zones import fence_zones
from .planning.plan import Plan
from .scenario import Origin, Scenario
from .verify import FlightReport, Track, clearance_series_m, default_verify_margin_m

APPLICATION_ID = "habc-mission"
TIMELINE = "sim_time"

_OBSTACLE_RGB = (200, 60, 60)
_MARGIN_RGB = (240, 170, 60)
_VERIFY_RGB = (240, 120, 120)
_PLAN_RGB = (60, 110, 230)
_TRACK_RGB = (30, 170, 80)
_ZONE_RGB = (230, 40, 200)  # zones that appear in flight
_REPLAN_RGB = (20, 200, 220)  # the paths replanned around them


def _rerun():
    try:
        import rerun as rr
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InputError("rerun recordings need rerun-sdk: pip install 'rerun-sdk>=0.18'") from None
    return rr


def display_available() -> bool:
    """True when a viewer window could open (X11/Wayland display, macOS or Windows)."""
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_recording(path: str | Path | None = None, *, spawn: bool = False, recording_id: str | None = None):
    """A RecordingStream saving to ``path`` (if given) and, with ``spawn`` and a display, also
    streaming to a spawned viewer. Returns the stream; call ``close_recording`` when done."""
    rr = _rerun()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    sinks = []
    if path is not None:
        path = Path(path)
        if not path.parent.exists():
            raise InputError(f"{path}: the directory {path.parent} does not exist")
        sinks.append(rr.FileSink(str(path)))
    if spawn and display_available():
        rec.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    if sinks:
        rec.set_sinks(*sinks)
    return rec


def close_recording(rec) -> None:
    """Flush everything logged to the sinks (the .rrd is complete afterwards)."""
    rec.flush()
    rec.disconnect()


def _entity(*parts: str) -> str:
    rr = _rerun()
    return "/" + "/".join(rr.escape_entity_path_part(p) for p in parts)


def _outline(geometry) -> np.ndarray:
    return np.asarray(geometry.exterior.coords, float)


def log_obstacles(rec, scenario: Scenario) -> None:
    """Obstacle outlines, static, one entity per obstacle."""
    rr = _rerun()
    for obstacle in scenario.obstacles:
        rec.log(_entity("world", "obstacles", obstacle.name),
                rr.LineStrips2D([_outline(obstacle.geometry)], colors=[_OBSTACLE_RGB], radii=[0.02],
                                labels=[obstacle.name]), static=True)


def log_margins(rec, scenario: Scenario, margin_m: float, *, kind: str = "margins") -> None:
    """Obstacles inflated by ``margin_m``, static (``kind`` "margins" or "verify")."""
    rr = _rerun()
    color = _MARGIN_RGB if kind == "margins" else _VERIFY_RGB
    for obstacle in scenario.obstacles:
        rec.log(_entity("world", kind, obstacle.name),
                rr.LineStrips2D([_outline(obstacle.inflated(margin_m))], colors=[color], radii=[0.01]),
                static=True)


def log_plan(rec, waypoints) -> None:
    """The planned path (line) and its waypoints, static."""
    rr = _rerun()
    p = np.asarray(waypoints, float)
    rec.log("/world/plan", rr.LineStrips2D([p], colors=[_PLAN_RGB], radii=[0.02]), static=True)
    rec.log("/world/plan/waypoints", rr.Points2D(p, colors=[_PLAN_RGB], radii=[0.04]), static=True)


def log_track(rec, track: Track) -> None:
    """The flown position over ``sim_time`` and the whole track as a static line."""
    rr = _rerun()
    if len(track) == 0:
        return
    rec.send_columns("/world/track", indexes=[rr.TimeColumn(TIMELINE, duration=track.t_s)],
                     columns=rr.Points2D.columns(positions=track.xy))
    rec.log("/world/track/line", rr.LineStrips2D([track.xy], colors=[_TRACK_RGB], radii=[0.015]), static=True)


def log_position(rec, t_s: float, x_m: float, y_m: float) -> None:
    """One live position sample (for streaming during a flight)."""
    rr = _rerun()
    rec.set_time(TIMELINE, duration=float(t_s))
    rec.log("/world/track", rr.Points2D([[x_m, y_m]], colors=[_TRACK_RGB], radii=[0.05]))


def _send_scalars(rec, entity: str, t_s, values) -> tuple[np.ndarray, np.ndarray]:
    """Send a scalar series over ``sim_time`` (arrays, or one sample; nothing when empty) and
    return it as 1-d float arrays."""
    rr = _rerun()
    t = np.atleast_1d(np.asarray(t_s, float))
    v = np.atleast_1d(np.asarray(values, float))
    if len(t):
        rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                         columns=rr.Scalars.columns(scalars=v))
    return t, v


def log_clearance(rec, t_s, clearance_m) -> None:
    """Clearance to the nearest obstacle over ``sim_time`` (arrays, or one sample)."""
    _send_scalars(rec, "/plots/clearance", t_s, clearance_m)


def log_progress(rec, t_s, seq, *, total: int | None = None) -> None:
    """The current mission item over ``sim_time`` (arrays, or one sample), and a log line per change."""
    rr = _rerun()
    t, s = _send_scalars(rec, "/plots/mission_item", t_s, seq)
    previous = None
    for time_s, item in zip(t, s):
        if item != previous:
            rec.set_time(TIMELINE, duration=float(time_s))
            of = f" of {total}" if total is not None else ""
            rec.log("/mission/log", rr.TextLog(f"item {int(item)}{of}", level="INFO"))
            previous = item


def log_report(rec, report: FlightReport) -> None:
    """The verdict as a static markdown document."""
    rr = _rerun()
    rec.log("/report", rr.TextDocument("```\n" + report.summary() + "\n```", media_type="text/markdown"),
            static=True)


def log_replans(rec, replans: dict) -> None:
    """Zones that appeared in flight, each from the moment it became known until it was lifted, and
    each replanned path from the moment it reached the vehicle (``replans``: inflight.InFlight.pictures,
    on the flown map, track seconds)."""
    rr = _rerun()
    for zone, known_s, lifted_s in replans.get("zones", ()):
        entity = _entity("world", "zones", zone.name)
        rec.set_time(TIMELINE, duration=float(known_s))
        rec.log(entity, rr.LineStrips2D([_outline(zone.geometry)], colors=[_ZONE_RGB], radii=[0.03],
                                        labels=[zone.name]))
        rec.log("/mission/log", rr.TextLog(f"zone {zone.name} appeared", level="WARN"))
        if np.isfinite(lifted_s):
            rec.set_time(TIMELINE, duration=float(lifted_s))
            rec.log(entity, rr.Clear(recursive=False))
            rec.log("/mission/log", rr.TextLog(f"zone {zone.name} lifted", level="INFO"))
    for k, (t_s, path, home) in enumerate(replans.get("paths", ())):
        rec.set_time(TIMELINE, duration=float(t_s))
        rec.log("/world/replanned", rr.LineStrips2D([np.asarray(path, float)], colors=[_REPLAN_RGB], radii=[0.02],
                                                    labels=[f"replan {k + 1}{' (home)' if home else ''}"]))
        rec.log("/mission/log", rr.TextLog(f"new mission {k + 1} on the vehicle{' (home)' if home else ''}",
                                           level="INFO"))


def write_recording(path: str | Path | None, scenario: Scenario, plan: Plan, *, track: Track | None = None,
                    progress: tuple | None = None, report: FlightReport | None = None,
                    scale: float = 1.0, spawn: bool = False, replans: dict | None = None) -> Path | None:
    """Write the whole recording of one flight (or of a plan alone, without ``track``) to ``path``
    (None: only to the spawned viewer). ``progress`` is (t_s array, current seq array[, total]);
    ``replans`` the zones and new paths of a flight with zone events (:func:`log_replans`)."""
    world, flown_plan = flown_case(scenario, plan, scale)
    rec = open_recording(path, spawn=spawn)
    try:
        log_obstacles(rec, world)
        if flown_plan.margin_m > 0:
            log_margins(rec, world, flown_plan.margin_m, kind="margins")
            verify = report.verify_margin_m if report else default_verify_margin_m(flown_plan.margin_m)
            log_margins(rec, world, verify, kind="verify")
        log_plan(rec, flown_plan.waypoints)
        if track is not None and len(track):
            log_track(rec, track)
            log_clearance(rec, track.t_s, clearance_series_m(world, track))
        if progress is not None:
            total = progress[2] if len(progress) > 2 else None
            log_progress(rec, progress[0], progress[1], total=total)
        if replans:
            log_replans(rec, replans)
        if report is not None:
            log_report(rec, report)
    finally:
        close_recording(rec)
    return None if path is None else Path(path)


def recording_entities(path: str | Path) -> set[str]:
    """The entity paths stored in an .rrd file (reads it back with rerun.chunk.RrdReader)."""
    _rerun()
    from rerun.chunk import RrdReader

    try:
        reader = RrdReader(str(path))
        chunks = reader.stream().to_chunks()
    except Exception as error:  # rerun raises its own types for unreadable files
        raise InputError(f"{path}: not a readable rerun recording: {error}") from None
    return {chunk.entity_path for chunk in chunks}


# --------------------------------------------------------------------------- PNG

def write_png(path: str | Path, scenario: Scenario, plan: Plan, track: Track | None = None, *,
              report: FlightReport | None = None, scale: float = 1.0, dpi: int = 120) -> Path:
    """A PNG of the map: obstacles, their margins, the planned path and the flown track."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    world, flown_plan = flown_case(scenario, plan, scale)
    figure = Figure(figsize=(7, 7))
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    bounds = np.asarray(world.bounds.exterior.coords)
    ax.plot(bounds[:, 0], bounds[:, 1], color="0.6", lw=0.8)
    verify = report.verify_margin_m if report else default_verify_margin_m(flown_plan.margin_m)
    for n, obstacle in enumerate(world.obstacles):
        outline = _outline(obstacle.geometry)
        ax.fill(outline[:, 0], outline[:, 1], color=np.array(_OBSTACLE_RGB) / 255, alpha=0.6,
                label="obstacle" if n == 0 else None)
        if flown_plan.margin_m > 0:
            m = _outline(obstacle.inflated(flown_plan.margin_m))
            ax.plot(m[:, 0], m[:, 1], color=np.array(_MARGIN_RGB) / 255, lw=0.8, ls="--",
                    label=f"margin {flown_plan.margin_m:g} m" if n == 0 else None)
        if verify > 0:
            v = _outline(obstacle.inflated(verify))
            ax.plot(v[:, 0], v[:, 1], color=np.array(_VERIFY_RGB) / 255, lw=0.6, ls=":",
                    label=f"verify margin {verify:g} m" if n == 0 else None)
        c = obstacle.centroid
        ax.annotate(obstacle.name, c, ha="center", va="center", fontsize=7)
    p = np.asarray(flown_plan.waypoints, float)
    ax.plot(p[:, 0], p[:, 1], "-o", color=np.array(_PLAN_RGB) / 255, ms=2.5, lw=1.2, label="planned")
    if track is not None and len(track):
        ax.plot(track.x_m, track.y_m, color=np.array(_TRACK_RGB) / 255, lw=1.0, label="flown")
    title = f"{plan.scenario} {plan.case} ({plan.algorithm})"
    if scale != 1.0:
        title += f", scale {scale:g}"
    if report is not None:
        title += f": {'PASS' if report.passed else 'FAIL'}, min clearance {report.min_clearance_m:.3f} m"
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(fontsize=7, loc="best")
    return _save_figure(figure, path, dpi)


def _save_figure(figure, path: str | Path, dpi: int) -> Path:
    figure.tight_layout()
    path = Path(path)
    try:
        figure.savefig(path, dpi=dpi)
    except OSError as error:
        raise InputError(f"{path}: cannot write the PNG: {error.strerror or error}") from None
    return path


_FENCE_RGB = {True: (40, 150, 70), False: (200, 60, 60)}  # inclusion, exclusion
_RALLY_RGB = (150, 60, 200)


def _mission_origin(mission) -> Origin:
    """Where the picture's local frame is anchored: the home, else the first fence or rally point."""
    if mission.items or any(mission.home[:2]):
        return Origin(*mission.home)
    first = (list(mission.fence_items) + list(mission.rally_items))[0]
    return Origin(first.x / 1e7, first.y / 1e7, 0.0)


def save_mission_figure(mission, path: str | Path, *, title: str = "", dpi: int = 120) -> Path:
    """A PNG of a mission file: its flown positions in order over its fence zones and rally points
    (local metres east and north of the home)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    origin = _mission_origin(mission)
    figure = Figure(figsize=(7, 7))
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    labelled = set()
    for shape in fence_items_to_shapes(mission.fence_items, origin):
        outline = _outline(shape.geometry)
        name = "inclusion fence" if shape.inclusion else "exclusion fence"
        rgb = np.array(_FENCE_RGB[shape.inclusion]) / 255
        ax.fill(outline[:, 0], outline[:, 1], color=rgb, alpha=0.08 if shape.inclusion else 0.4,
                label=None if name in labelled else name)
        ax.plot(outline[:, 0], outline[:, 1], color=rgb, lw=1.0)
        labelled.add(name)
    for n, (kind, vertices, closed) in enumerate(complex_areas(mission)):
        lat, lon = np.array(vertices + vertices[:1] if closed else vertices).T
        x, y = geodetic_to_local(lat, lon, origin)
        ax.plot(x, y, ls="--", color="0.45", lw=0.9, label="complex item area" if n == 0 else None)
        ax.annotate(kind, (float(x[0]), float(y[0])), fontsize=7, color="0.35")
    for zone in fence_zones(mission.fence_items):
        if zone.kind == "return":
            x, y = geodetic_to_local(*zone.center_deg, origin)
            ax.plot(x, y, "x", color="k", ms=7, label="breach return point")
    if mission.rally_items:
        x, y = e7_to_local([r.x for r in mission.rally_items], [r.y for r in mission.rally_items], origin)
        ax.plot(x, y, "^", color=np.array(_RALLY_RGB) / 255, ms=7, label="rally point")
    flown = [it for it in mission.items if it.frame in GLOBAL_FRAMES and (it.x or it.y)]
    if flown:
        x, y = e7_to_local([it.x for it in flown], [it.y for it in flown], origin)
        x, y = np.atleast_1d(x), np.atleast_1d(y)
        ax.plot(x, y, "-o", color=np.array(_PLAN_RGB) / 255, ms=2.5, lw=1.0, label="mission")
        for it, px, py in zip(flown, x, y):
            ax.annotate(str(it.seq), (px, py), fontsize=6, xytext=(2, 2), textcoords="offset points")
    ax.set_title(title or "mission", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("east of home (m)")
    ax.set_ylabel("north of home (m)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")
    return _save_figure(figure, path, dpi)
