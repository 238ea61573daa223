"""Reroute an existing mission around zones: only the legs that cross one change.

    reroute_mission(mission, zones, *, margin_m, settings, seed, move_inside=False) -> Reroute

Legs: the vehicle flies from one position item to the next (NAV_ commands with a location; an
item at latitude = longitude = 0 and NAV_TAKEOFF, which climbs where it is on ArduCopter, do not
move it; DO_ items run at the position before them). A leg is checked at the heights it spans
(above home: relative frames as they are, AMSL less the home's, terrain frames as unknown, so
every zone blocks): against the zones whose altitude band meets them, each inflated by the margin.
A clear leg is kept. A leg that is not is planned (HABC, the settings given, seed ``seed + k``
for the k-th changed leg) and its optimum computed (the exact planner); the path's inner points go
in as NAV_WAYPOINTs right before the leg's end item, so the DO_ items between the two ends still
run where they ran (at the leg's start) and the end item keeps its parameters. Their altitude
goes linearly along the path from the start's to the end's, in the end item's frame. The path is
placed for the flown track as a planned mission's is (mission.flown_track: corner waypoints moved
so the corner-cut model's predicted track keeps the margin; a 1 s hold where no move does), and
the new length printed is that of the placed path.
A mission that ends with NAV_RETURN_TO_LAUNCH has one more leg, from its last position home at
that height or higher (RTL climbs to RTL_ALT first; ArduCopter's default, RTL_ALT_M, is assumed):
when it crosses a zone the path home goes in before the RTL, which then starts at home.

Positions and legs are checked at the margin less WIRE_TOLERANCE_M (1 cm), as plan_to_mission
re-checks a plan on the wire: a planned path runs along the inflated zone, and the degE7 rounding
of its waypoints must not make a rerouted mission fail its own check the next time.

Refused (InputError, exit 2): a position item inside a zone or within the margin of one, unless
``move_inside`` (it is moved to the nearest clear point, and said so); a DO_JUMP whose own leg
(from the last position before it to the first one at or after its target) crosses a zone, or
whose target lies between a changed leg's ends; a changed leg inside a survey's generated items.
DO_JUMP targets are renumbered to their items' new seqs.
"""
from __future__ import annotations

import secrets
from dataclasses import dataclass, replace

import numpy as np
import shapely
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Point
from shapely.ops import nearest_points

from .. import validate
from ..errors import InputError, NoPathError
from ..geometry import min_clearance_m, nearest_obstacle, obstacle_field, path_length_m, points_clear, segments_clear
from ..link.items import MissionItem
from ..frames import local_to_geodetic
from ..mission.corner_cut import HOLD_S, check_corners
from ..mission.flown_track import fit_flown_track
from ..mission.items import WIRE_TOLERANCE_M, Mission, renumber
from ..missionfiles.qgc_plan import command_name
from ..missionfiles.zones import circle_item, numbered, polygon_items
from ..planning.plan import Plan, PlannerSettings, plan, require_feasible
from ..scenario import Case, Scenario
from .local import LocalZones, zones_to_local
from .zones import Zone, hole_free_parts

RTL_ALT_M = 15.0  # ArduCopter's RTL_ALT default (1500 cm): RTL climbs to at least this before flying home
MOVE_CLEARANCE_M = 0.05  # a moved item lands this much beyond the inflated zone's edge
NAV_LAST = mavlink2.MAV_CMD_NAV_LAST  # commands up to this one are NAV_ (the vehicle goes there)
RELATIVE_FRAMES = {mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
AMSL_FRAMES = {mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT}
TERRAIN_FRAMES = {mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
FRAME_NEW = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@dataclass(frozen=True)
class Node:
    """Where the vehicle is after an item: local metres and height above home (None: unknown)."""

    seq: int
    xy: tuple[float, float]
    alt_m: float | None
    low_m: float | None  # the heights it passes through at this point (takeoff, landing)
    high_m: float | None


@dataclass(frozen=True)
class Leg:
    """One changed leg: from item ``start_seq`` to item ``end_seq`` (None: home, by RTL)."""

    start_seq: int
    end_seq: int | None
    crosses: tuple[str, ...]  # zones the straight leg enters (inflated by the margin)
    old_length_m: float
    new_length_m: float
    optimum_m: float
    plan: Plan
    low_m: float | None
    high_m: float | None
    added: int = 0  # NAV_WAYPOINTs put in (the RTL leg's end at home included)

    def line(self) -> str:
        end = "home (RTL)" if self.end_seq is None else f"item {self.end_seq}"
        band = "unknown height (terrain frame)" if self.low_m is None else (
            f"{self.low_m:g} m" if self.low_m == self.high_m else f"{self.low_m:g}-{self.high_m:g} m")
        excess = 100.0 * (self.new_length_m / self.optimum_m - 1.0) if self.optimum_m > 0 else 0.0
        return (f"leg item {self.start_seq} -> {end} at {band}: crosses {', '.join(repr(c) for c in self.crosses)}; "
                f"{self.old_length_m:.1f} m -> {self.new_length_m:.1f} m (optimum {self.optimum_m:.1f} m, "
                f"{excess:+.2f} %), {self.added} waypoint{'s' * (self.added != 1)} in")


@dataclass(frozen=True)
class Reroute:
    mission: Mission  # the rerouted items (fence: the mission's own and the zones)
    legs: tuple[Leg, ...]  # the changed legs, in mission order
    kept: int  # legs clear as they were
    moved: tuple[str, ...]  # what --move-inside did, one line each
    local: LocalZones
    inserted: dict  # old end seq (None: before the RTL) -> [new items]
    seq_map: dict  # old seq -> new seq
    moves: dict  # old seq -> (lat_deg, lon_deg) moved to
    margin_m: float = 0.0
    speed_m_s: float = 5.0  # the mission's cruise speed, for the corner-cut model and durations

    def summary(self, items_before: int) -> str:
        """What was done, one line per moved item and changed leg, then the totals."""
        lines = list(self.moved) + [f"  {leg.line()}" for leg in self.legs]
        new = sum(len(v) for v in self.inserted.values())
        seed = f", seed {self.legs[0].plan.seed}" if self.legs and self.legs[0].plan.seed is not None else ""
        lines.append(f"rerouted {len(self.legs)} leg{'s' * (len(self.legs) != 1)}{seed}, kept {self.kept} clear "
                     f"leg{'s' * (self.kept != 1)} as they were; {new} waypoints added, "
                     f"{items_before} -> {len(self.mission.items)} items")
        return "\n".join(lines)

    def flown_path(self) -> np.ndarray:
        """The rerouted mission's horizontal path (local metres), home first."""
        nodes = mission_nodes(self.mission, self.local)
        return np.array([n.xy for n in nodes], float)

    def verify_scenario(self) -> Scenario:
        """The zones a flight of the rerouted mission is verified against: every zone that blocks
        somewhere between its lowest and highest position (all of them at an unknown height)."""
        heights = [n.alt_m for n in mission_nodes(self.mission, self.local)[1:]]
        low, high = (None, None) if None in heights else (min(heights), max(heights))
        return self.local.scenario(low, high, margin_m=self.margin_m, altitude_m=high or 0.0, name="reroute",
                                   speed_m_s=self.speed_m_s)

    def as_plan(self) -> Plan:
        """The rerouted mission's path as a Plan (what habc_mission.verify measures a track against)."""
        path = self.flown_path()
        keep = np.r_[True, np.any(np.diff(path, axis=0) != 0, axis=1)]  # takeoff and landing add no leg
        path = path[keep]
        world = self.verify_scenario()
        length = path_length_m(path)
        return Plan(scenario="reroute", case="mission", algorithm="reroute", seed=None,
                    waypoints=tuple((float(x), float(y)) for x, y in path), length_m=length,
                    min_clearance_m=float(min_clearance_m(world, path)), feasible=True,
                    runtime_s=sum(leg.plan.runtime_s for leg in self.legs), convergence=(),
                    margin_m=self.margin_m, shortcut=False, unshortened_length_m=length)


def is_position(item: MissionItem) -> bool:
    """A NAV_ command with a location (the vehicle flies there)."""
    return item.command in validate.POSITION_COMMANDS and item.command <= NAV_LAST


def height_above_home(item: MissionItem, home_alt_m: float) -> float | None:
    frame = item.frame
    if frame in RELATIVE_FRAMES:
        return float(item.z)
    if frame in AMSL_FRAMES:
        return float(item.z) - home_alt_m
    if frame in TERRAIN_FRAMES:
        return None
    raise InputError(f"item {item.seq} ({command_name(item.command)}): frame {frame} is not a global frame; "
                     "reroute takes missions in latitude/longitude")


def mission_nodes(mission: Mission, local: LocalZones) -> list[Node]:
    """The home, then one Node per position item, in order."""
    lat, lon, home_alt = mission.home
    here = local.to_local(lat, lon)
    alt: float | None = 0.0
    nodes = [Node(seq=-1, xy=here, alt_m=0.0, low_m=0.0, high_m=0.0)]
    for item in mission.items:
        if not is_position(item):
            continue
        if mission.autopilot == "ardupilot" and item.seq == 0:
            continue  # the home item: the vehicle's own home is the start
        z = height_above_home(item, home_alt)
        before = alt
        if item.command == mavlink2.MAV_CMD_NAV_LAND:  # flies there at its height, then descends
            low, high = (0.0, before) if before is not None else (None, None)
            alt = before
        elif item.command == mavlink2.MAV_CMD_NAV_TAKEOFF:  # climbs where it is
            low, high = (0.0, z) if z is not None else (None, None)
            alt = z
        else:
            alt = z
            low = high = z
        if item.command != mavlink2.MAV_CMD_NAV_TAKEOFF and (item.x or item.y):
            here = local.to_local(item.x / 1e7, item.y / 1e7)
        nodes.append(Node(seq=item.seq, xy=here, alt_m=alt, low_m=low, high_m=high))
    return nodes


def _band(a: float | None, b: float | None) -> tuple[float | None, float | None]:
    if a is None or b is None:
        return None, None
    return min(a, b), max(a, b)


class _Scenarios:
    """The Scenario of each altitude band, built once per set of blocking zones."""

    def __init__(self, local: LocalZones, margin_m: float, altitude_m: float, speed_m_s: float):
        self.local, self.margin_m, self.altitude_m, self.speed_m_s = local, margin_m, altitude_m, speed_m_s
        self._cache: dict = {}

    def at(self, low_m, high_m) -> Scenario:
        key = tuple(id(z) for z in self.local.blocking(low_m, high_m, self.margin_m))
        if key not in self._cache:
            self._cache[key] = self.local.scenario(low_m, high_m, margin_m=self.margin_m, altitude_m=self.altitude_m,
                                                   speed_m_s=self.speed_m_s, name="reroute")
        return self._cache[key]


def crossed_zones(scenario: Scenario, a, b, margin_m: float) -> tuple[str, ...]:
    """Names of the obstacles the segment a -> b touches, inflated by the margin."""
    field = obstacle_field(scenario, margin_m)
    line = shapely.LineString([a, b]) if tuple(a) != tuple(b) else Point(a)
    return tuple(name for name, shape in zip(field.names, field.inflated) if shape.intersects(line))


def reroute_mission(mission: Mission, zones: list[Zone], *, margin_m: float, settings: PlannerSettings,
                    seed: int | None = None, move_inside: bool = False, source: str = "zones") -> Reroute:
    """Reroute ``mission`` (items in the layout of its autopilot) around ``zones``; see the module docstring."""
    positions = [it for it in mission.items if is_position(it) and (it.x or it.y)]
    points = [(mission.home[0], mission.home[1])] + [(it.x / 1e7, it.y / 1e7) for it in positions]
    names = ["home"] + [f"item {it.seq} ({command_name(it.command)})" for it in positions]
    local = zones_to_local(zones, points_deg=points, point_names=names, alt_m=mission.home[2], source=source)
    speed = mission.cruise_speed_m_s if mission.cruise_speed_m_s > 0 else 5.0
    scenarios = _Scenarios(local, margin_m, 0.0, speed)
    checked_m = max(margin_m - WIRE_TOLERANCE_M, 0.0)  # a planned path sits on the margin; degE7 moves it
    mission, moves, moved = _check_positions(mission, local, scenarios, margin_m, checked_m, move_inside)
    nodes = mission_nodes(mission, local)
    if seed is None and settings.algorithm != "exact":
        seed = secrets.randbits(32)
    settings = replace(settings, margin_m=margin_m)
    legs, inserted, kept = [], {}, 0
    pairs = list(zip(nodes, nodes[1:]))
    ending = _rtl_leg(mission, nodes)
    if ending is not None:
        pairs.append(ending)
    for a, b in pairs:
        if a.xy == b.xy:
            continue
        low, high = _band(a.alt_m, b.alt_m)
        if b.seq is None:  # the RTL leg: RTL climbs to RTL_ALT first
            high = None if high is None else max(high, RTL_ALT_M)
        scenario = scenarios.at(low, high)
        if bool(segments_clear(scenario, [a.xy], [b.xy], checked_m)[0]):
            kept += 1
            continue
        leg = _plan_leg(scenario, a, b, low, high, margin_m, settings,
                        None if seed is None else seed + len(legs))
        inserted[b.seq], flown_m = _new_items(leg, a, b, mission, local, scenario, margin_m, speed)
        legs.append(replace(leg, added=len(inserted[b.seq]), new_length_m=flown_m))
    _check_jumps(mission, nodes, scenarios, checked_m, legs)
    items, seq_map = _splice(mission, inserted)
    fence = list(mission.fence_items) + zone_fence_items(zones)
    rerouted = replace(mission, items=items, fence_items=numbered(fence), source_plan=None,
                       waypoint_seqs=(), return_seqs=())
    return Reroute(mission=rerouted, legs=tuple(legs), kept=kept, moved=tuple(moved), local=local,
                   inserted=inserted, seq_map=seq_map, moves=moves, margin_m=margin_m, speed_m_s=speed)


def _check_positions(mission: Mission, local: LocalZones, scenarios: _Scenarios, margin_m: float,
                     checked_m: float, move_inside: bool):
    """Every position (the home included) clear of the zones blocking at its heights; else refuse,
    or with ``move_inside`` move the item to the nearest clear point."""
    moves, lines, items = {}, [], list(mission.items)
    for node in mission_nodes(mission, local):
        scenario = scenarios.at(node.low_m, node.high_m)
        if bool(points_clear(scenario, [node.xy], checked_m)[0]):
            continue
        what = "home" if node.seq < 0 else f"item {node.seq} ({command_name(items[node.seq].command)})"
        zone, where = _nearest(local, scenario, node.xy)
        if node.seq < 0 or not move_inside or not (items[node.seq].x or items[node.seq].y):
            lat, lon, _ = local_to_geodetic(*node.xy, local.origin)
            raise InputError(f"{what} at {float(lat):.7f},{float(lon):.7f} is inside zone {zone!r}{where} "
                             f"(inflated by the margin {margin_m:g} m)"
                             + ("" if node.seq < 0 else "; pass --move-inside to move it to the nearest clear point"))
        xy = nearest_clear_point(scenario, node.xy, margin_m)
        lat, lon, _ = local_to_geodetic(*xy, local.origin)
        item = replace(items[node.seq], x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)))
        items[node.seq] = item
        moves[node.seq] = (item.x / 1e7, item.y / 1e7)  # as the vehicle gets it
        distance = float(np.hypot(xy[0] - node.xy[0], xy[1] - node.xy[1]))
        lines.append(f"moved {what} {distance:.1f} m out of zone {zone!r} to {float(lat):.7f},{float(lon):.7f}")
    return replace(mission, items=items), moves, lines


def _nearest(local: LocalZones, scenario: Scenario, xy) -> tuple[str, str]:
    """The nearest zone's name and, in brackets, where its file says it."""
    name, _ = nearest_obstacle(scenario, [xy])
    zone = local.names.get(name)
    return name, f" ({zone.where})" if zone is not None else ""


def nearest_clear_point(scenario: Scenario, xy, margin_m: float) -> tuple[float, float]:
    """The point nearest to ``xy`` outside every obstacle inflated by the margin (a little beyond)."""
    field = obstacle_field(scenario, margin_m + MOVE_CLEARANCE_M)
    point = Point(xy)
    for _ in range(8):
        edge, _ = nearest_points(field.blocked.boundary, point)
        step = np.array(edge.coords[0]) - np.array(xy)
        norm = float(np.hypot(*step)) or 1.0
        candidate = tuple(np.array(edge.coords[0]) + MOVE_CLEARANCE_M * step / norm)
        if bool(points_clear(scenario, [candidate], margin_m)[0]):
            return float(candidate[0]), float(candidate[1])
        point = Point(candidate)
    raise InputError(f"no clear point found near ({xy[0]:.1f}, {xy[1]:.1f})")


def _rtl_leg(mission: Mission, nodes: list[Node]):
    """(last position, home) when the mission ends with NAV_RETURN_TO_LAUNCH, else None."""
    rtl = [it for it in mission.items if it.command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH]
    if not rtl or len(nodes) < 2:
        return None
    last = nodes[-1]
    home = replace(nodes[0], seq=None, alt_m=last.alt_m, low_m=last.alt_m, high_m=last.alt_m)
    return last, home


def _plan_leg(scenario: Scenario, a: Node, b: Node, low, high, margin_m: float, settings: PlannerSettings,
              seed: int | None) -> Leg:
    world = replace(scenario, cases=(Case("leg", a.xy, b.xy),))
    crosses = crossed_zones(world, a.xy, b.xy, margin_m)
    end = "home" if b.seq is None else f"item {b.seq}"
    try:
        planned = require_feasible(plan(world, "leg", settings, seed=seed))
        optimum = require_feasible(plan(world, "leg", replace(settings, algorithm="exact")))
    except NoPathError as error:
        raise NoPathError(f"leg item {a.seq} -> {end}: {error}") from None
    return Leg(start_seq=a.seq, end_seq=b.seq, crosses=crosses,
               old_length_m=float(np.hypot(b.xy[0] - a.xy[0], b.xy[1] - a.xy[1])),
               new_length_m=planned.length_m, optimum_m=optimum.length_m, plan=planned, low_m=low, high_m=high)


def _new_items(leg: Leg, a: Node, b: Node, mission: Mission, local: LocalZones, scenario: Scenario,
               margin_m: float, speed_m_s: float) -> tuple[list[MissionItem], float]:
    """The NAV_WAYPOINTs of the leg's path (its inner points; with the home at the end for RTL),
    placed for the flown track as plan_to_mission places a plan's (mission.flown_track: corner
    waypoints moved so the predicted flown track keeps the margin, a 1 s hold where no move does),
    and the placed path's length."""
    keep_m = max(margin_m - WIRE_TOLERANCE_M, 0.0)  # what the predicted track keeps once on the wire
    placement = fit_flown_track(scenario, np.asarray(leg.plan.waypoints, float), speed_m_s=speed_m_s,
                                margin_m=margin_m, target_m=keep_m + WIRE_TOLERANCE_M)
    path = np.asarray(placement.waypoints_m, float)
    inner = path[1:-1] if b.seq is not None else path[1:]
    travelled = np.cumsum(np.r_[0.0, np.hypot(*np.diff(path, axis=0).T)])
    share = travelled[1:len(inner) + 1] / max(travelled[-1], 1e-9)
    corners = check_corners(scenario, path, speed_m_s=speed_m_s, required_clearance_m=keep_m)
    holds = {c.index for c in corners if c.mitigate} | set(placement.holds)
    end_item = None if b.seq is None else mission.items[b.seq]
    frame, z0, z1 = _altitudes(a, b, end_item, mission)
    lat, lon, _ = local_to_geodetic(inner[:, 0], inner[:, 1], local.origin)
    items = []
    for n, (la, lo, s) in enumerate(zip(np.atleast_1d(lat), np.atleast_1d(lon), share)):
        items.append(MissionItem(seq=0, frame=frame, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                                 param1=HOLD_S if (n + 1) in holds else 0.0,
                                 x=int(round(float(la) * 1e7)), y=int(round(float(lo) * 1e7)),
                                 z=float(z0 + (z1 - z0) * s)))
    return items, path_length_m(path)


def _altitudes(a: Node, b: Node, end_item: MissionItem | None, mission: Mission):
    """(frame, z at the start, z at the end) of the inserted waypoints: the end item's frame,
    the start's height converted to it; a terrain-relative end keeps its own z throughout."""
    home_alt = mission.home[2]
    if end_item is None or end_item.command in (mavlink2.MAV_CMD_NAV_LAND,) or b.alt_m is None:
        if b.alt_m is None and end_item is not None:
            return end_item.frame, end_item.z, end_item.z
        alt = a.alt_m if a.alt_m is not None else 0.0
        return FRAME_NEW, alt, alt
    start = a.alt_m if a.alt_m is not None else b.alt_m
    if end_item.frame in AMSL_FRAMES:
        return end_item.frame, start + home_alt, end_item.z
    return end_item.frame, start, end_item.z


def _check_jumps(mission: Mission, nodes: list[Node], scenarios: _Scenarios, margin_m: float, legs) -> None:
    """Refuse a DO_JUMP whose own leg crosses a zone or whose target sits inside a changed leg."""
    by_seq = {n.seq: n for n in nodes}
    order = [n.seq for n in nodes if n.seq >= 0]
    for item in mission.items:
        if item.command != mavlink2.MAV_CMD_DO_JUMP:
            continue
        target = int(item.param1)
        before = [s for s in order if s < item.seq]
        after = [s for s in order if s >= target]
        if not before or not after:
            continue
        a, b = by_seq[before[-1]], by_seq[after[0]]
        for leg in legs:
            if leg.end_seq is not None and leg.start_seq < target < leg.end_seq:
                raise InputError(f"item {item.seq} DO_JUMP to item {target}: its target lies inside the changed "
                                 f"leg item {leg.start_seq} -> item {leg.end_seq}, whose new waypoints would be "
                                 "flown after the jump from elsewhere: move the jump's target onto a waypoint")
        if a.xy == b.xy:
            continue
        low, high = _band(a.alt_m, b.alt_m)
        scenario = scenarios.at(low, high)
        if not bool(segments_clear(scenario, [a.xy], [b.xy], margin_m)[0]):
            crossed = crossed_zones(scenario, a.xy, b.xy, margin_m)
            names = ", ".join(repr(c) for c in crossed)
            raise InputError(f"item {item.seq} DO_JUMP to item {target}: the jump flies item {a.seq} -> item {b.seq} "
                             f"straight across zone{'s' * (len(crossed) != 1)} {names}; a jump's leg cannot be "
                             "rerouted (its new waypoints would be flown on the way in too): put a waypoint clear "
                             "of the zones before the DO_JUMP")


def _splice(mission: Mission, inserted: dict) -> tuple[list[MissionItem], dict]:
    """The items with each leg's new waypoints before its end item (before the RTL for the RTL
    leg), renumbered; DO_JUMP targets follow their items. Returns (items, old seq -> new seq)."""
    out, seq_map, pending = [], {}, dict(inserted)
    for item in mission.items:
        if item.seq in pending:
            out += pending.pop(item.seq)
        if item.command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH and None in pending:
            out += pending.pop(None)
        seq_map[item.seq] = len(out)
        out.append(item)
    items = renumber(out)
    items = [replace(it, param1=float(seq_map[int(it.param1)])) if it.command == mavlink2.MAV_CMD_DO_JUMP
             and int(it.param1) in seq_map else it for it in items]
    # renumber() sets current on seq 0 only, as every mission writer here does
    return items, seq_map


def zone_fence_items(zones: list[Zone]) -> list[MissionItem]:
    """The zones as FENCE items: exclusion (inclusion) polygons and circles; a polygon with holes
    is cut into pieces without holes, since a fence polygon has none."""
    items = []
    for zone in zones:
        if zone.is_circle:
            items.append(circle_item(zone.center_deg, zone.radius_m, inclusion=zone.inclusion))
            continue
        for piece in hole_free_parts(zone.shape_deg):
            vertices = [(lat, lon) for lon, lat in piece.exterior.coords[:-1]]
            items += polygon_items(vertices, inclusion=zone.inclusion)
    return items
