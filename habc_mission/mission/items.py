"""Plan -> mission items: home at seq 0, takeoff, one waypoint per planned point with its corner holds,
the ending, and (optionally) the geofence.

    plan_to_mission(plan, scenario, *, autopilot, end, scale, fence) -> Mission
    mission_path_m(mission, world) -> (n, 2) metres   (the path the vehicle was told to fly)
    for_autopilot(mission, autopilot) -> Mission                (the other autopilot's layout)
    home_item(lat_deg, lon_deg, alt_m), renumber(items)

plan_to_mission runs these steps, each a function below: check the options; put the case on the
flown map (frames.flown_case); round the path to the wire's degE7 (``wire_leg``, merging points
that round to one); move the corner waypoints so the predicted flown track keeps the margin
(``placed_for_flown_track``, the post-pass of mission.flown_track); re-check that path with exact
geometry (``require_clear_on_wire``); hold where the predicted track still would not keep the
margin (``corner_holds``, the model in mission.corner_cut) and refuse the plan if even the holds
cannot keep it (``require_predicted_clear``); lay out the items (``head_items``,
``waypoint_items``, ``ending_items``); add the fence (mission.fence).

Mission layout (frame MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for every MISSION item with a position
but home, MAV_FRAME_MISSION for DO_CHANGE_SPEED and RTL):
    ArduPilot: 0 home placeholder at the start (MAV_FRAME_GLOBAL_INT, altitude AMSL, as Mission
               Planner writes it; the autopilot replaces it with its own home), 1 DO_CHANGE_SPEED,
               2 NAV_TAKEOFF, one NAV_WAYPOINT per planned point after the start (the goal
               included), then the ending: NAV_LAND at the goal | the way back, see below, then
               NAV_RETURN_TO_LAUNCH | NAV_LOITER_UNLIM at the goal.
    PX4:       the same without the home item (the first item is seq 0).
Exactly one item has current=1: seq 0 (the home item on ArduPilot, as Mission Planner, MAVProxy
and QGroundControl write it; the first item on PX4). MAVSDK's MissionRaw needs exactly one.

The ``rtl`` ending flies the planned path back before it returns to launch
--------------------------------------------------------------------------
NAV_RETURN_TO_LAUNCH alone is unsafe on a cluttered map: ArduPilot's and PX4's RTL fly a straight
line home from wherever they are, and from the goal of the paper's cases that line crosses
obstacles (case1, case5, case9 failed verification). So with ``end="rtl"`` the goal waypoint gets a
hold (the vehicle stops before it turns back), then one NAV_WAYPOINT per planned point in reverse
order down to the start (``Mission.return_seqs``), with their own corner checks and holds
(``Mission.return_corners``: the same ``check_corners`` on the reversed path), and only then
NAV_RETURN_TO_LAUNCH, which starts at the start, i.e. at home: what is left of RTL is the climb to
its return altitude, the descent and the landing, straight up and down. ``predicted_clearance_m``
covers the whole modelled track, out and back. (If the vehicle's real home is not exactly at the
start, the last straight leg start -> home is checked by ``commands/fly.py``.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..errors import InputError, NoPathError
from ..frames import check_scale, deg_to_e7, e7_to_local, flown_case, local_to_geodetic
from ..geometry import first_conflict, path_is_clear
from ..link.items import MissionItem
from ..planning.plan import Plan
from ..scenario import Flight, Scenario
from .corner_cut import FLIGHT_MARGIN_FRACTION, HOLD_S, CornerCheck, TrackModel, check_corners, predicted_clearance_m
from .fence import fence_items
from .flown_track import Placement, fit_flown_track

AUTOPILOTS = ("ardupilot", "px4")
ENDINGS = ("land", "rtl", "loiter")

FRAME_POSITION = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6, every MISSION item with a position
# DO_CHANGE_SPEED and RTL carry no position: MAV_FRAME_MISSION, as QGroundControl sends them. PX4
# refuses them in a global frame with MAV_MISSION_UNSUPPORTED (mavlink_mission.cpp,
# parse_mavlink_mission_item: its global-frame switch has no DO_ commands); ArduPilot ignores the
# frame of a command without a location and reports it as 0 (AP_Mission::mission_cmd_to_mavlink_int).
FRAME_COMMAND = mavlink2.MAV_FRAME_MISSION  # 2
FRAME_RALLY = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

SPEED_TYPE_GROUND = 1  # DO_CHANGE_SPEED param1
# PX4's waypoint acceptance radius (NAV_WAYPOINT param2) is at least this. PX4 1.15.4 SIH at 0.2 m
# crawled near every waypoint (its offtrack rule, FlightTaskAuto.cpp:626-700, fires at the radius,
# and SIH's noise moves the vehicle 0.11-0.17 m off its line) and took 1.5-1.7 x the planned time
# over case 1's legs; at 0.5 m 1.03-1.06 x (docs/px4-sih.md). PX4's corner model (TrackModel)
# flies the same radius. ArduCopter ignores param2 (AP_Mission.cpp:1012-1031).
PX4_MIN_ACCEPTANCE_RADIUS_M = 0.5
WIRE_TOLERANCE_M = 0.01  # the re-check forgives the degE7 rounding (<= 0.72 cm) of the waypoints


@dataclass
class Mission:
    """What goes to the vehicle: MISSION, FENCE and RALLY items (MissionItem, seq from 0 each)."""

    items: list[MissionItem]
    fence_items: list[MissionItem] = field(default_factory=list)
    rally_items: list[MissionItem] = field(default_factory=list)
    autopilot: str = "ardupilot"
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)  # lat_deg, lon_deg, alt_m AMSL (the start)
    cruise_speed_m_s: float = 1.0
    corners: tuple[CornerCheck, ...] = ()
    waypoint_seqs: tuple[int, ...] = ()  # seq of each outbound NAV_WAYPOINT, in order (the goal last)
    waypoint_indices: tuple[int, ...] = ()  # the plan waypoint each NAV_WAYPOINT flies to
    scale: float = 1.0
    predicted_clearance_m: float = math.inf  # of the modelled flown track (out and back), holds included
    return_seqs: tuple[int, ...] = ()  # end="rtl": seq of each NAV_WAYPOINT of the way back (the start last)
    return_corners: tuple[CornerCheck, ...] = ()  # end="rtl": corner checks of the way back (plan indices)
    # How far each outbound NAV_WAYPOINT lies off the plan's path, placed there so the predicted
    # flown track keeps the margin (mission.flown_track); () for a mission read from a file.
    moved_m: tuple[float, ...] = ()
    # The .plan document the mission was read from (missionfiles.qgc_plan writes it back while the
    # items are unchanged, complex items included); None for a planned mission.
    source_plan: dict | None = field(default=None, compare=False, repr=False)

    @property
    def holds(self) -> tuple[int, ...]:
        """Plan waypoint indices that got a hold against the corner cut."""
        return tuple(c.index for c in self.corners if c.mitigate)

    def hold_notes(self) -> list[str]:
        """One line per hold against the corner cut, out and back: where and why (no clear placement
        of that waypoint keeps the predicted flown track out of the margin)."""
        def note(c: CornerCheck, way: str) -> str:
            return (f"{way}hold {HOLD_S:g} s at plan waypoint {c.index}: turn {c.turn_deg:.0f} deg, predicted "
                    f"flown clearance {c.clearance_m:.3f} m to {c.obstacle!r} < {c.required_m:.3f} m, and no "
                    "clear placement of the waypoint keeps the margin")
        return [note(c, "") for c in self.corners if c.mitigate] + \
            [note(c, "way back: ") for c in self.return_corners if c.mitigate]



@dataclass(frozen=True)
class Leg:
    """Points flown in order, as the vehicle gets them: local metres (before the degE7 rounding),
    their degE7 positions, and the plan waypoint each one is."""

    points_m: np.ndarray  # (n, 2)
    lat_e7: np.ndarray  # (n,)
    lon_e7: np.ndarray  # (n,)
    plan_indices: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.plan_indices)

    def reversed(self) -> Leg:
        return Leg(self.points_m[::-1], self.lat_e7[::-1], self.lon_e7[::-1], self.plan_indices[::-1])


@dataclass(frozen=True)
class CornerHolds:
    """Where a leg's corners need a hold, and the predicted flown clearance with those holds."""

    corners: tuple[CornerCheck, ...]  # indexed by plan waypoint
    holds: frozenset[int]  # indices into the leg
    predicted_clearance_m: float


def plan_to_mission(plan: Plan, scenario: Scenario, *, autopilot: str = "ardupilot",
                    end: str = "land", scale: float = 1.0, fence: bool = False, for_time: bool = True,
                    takeoff: bool = True, integrator_m_s2=(0.0, 0.0), keep_first: bool = False) -> Mission:
    """The mission items that fly ``plan`` on ``scenario``'s map, ``scale`` times larger.

    Refuses (NoPathError) a plan that is not feasible, or whose scaled path, as the vehicle gets it
    (degE7), is not clear of every obstacle inflated by the scaled planning margin less
    ``WIRE_TOLERANCE_M`` (the degE7 rounding), or whose predicted flown track (mission.corner_cut)
    would not keep that margin. Corner waypoints whose predicted cut would come too close to an
    obstacle are moved outward (mission.flown_track); where no clear move exists they get a hold
    (``Mission.hold_notes`` says where and why). Consecutive waypoints that round
    to the same degE7 position are flown as one. ``end="rtl"`` flies the path back to the start
    before NAV_RETURN_TO_LAUNCH (module docstring). With ``fence``: the bounds as an inclusion
    polygon and the obstacles inflated by the flight margin (half the planning margin; see
    ``fence.fence_items``) as exclusion polygons and circles. ``for_time=False`` leaves out the
    post-pass's time polish (mission.flown_track.polish_for_time; for a mission built in flight,
    where its 0.1-1 s would add to the swap's latency). ``takeoff=False``: a mission swapped in
    flight, the vehicle at its altitude (PX4's corner model then flies no takeoff before the first leg);
    ``integrator_m_s2``: PX4's velocity integrator then (TrackModel.start_integrator_m_s2).
    ``keep_first``: the first waypoint after the start stays where the plan has it (never merged nor
    moved: mission.flown_track ``fixed``; a merge after it keeps the line of the leg out of it): a
    swap's mission, whose way on from the vehicle was checked onto that waypoint and that line.
    """
    check_options(autopilot, end)
    k, world, flown = _flown_feasible_case(plan, scenario, scale)
    model = track_model(autopilot, world.flight, takeoff=takeoff, integrator_m_s2=integrator_m_s2)
    fixed = frozenset({1}) if keep_first else frozenset()
    out, placement, legs, holds = _placed_and_held(world, flown, end, for_time, model, fixed=fixed)
    if model.px4 and (holds[0].holds or min(h.predicted_clearance_m for h in holds) < _flown_margin_m(flown.margin_m, model)):
        # PX4's short legs take the held radius (TrackModel.item_radii), which the placement's greedy
        # moves see on the way as well: placed as for the mission's radius throughout, the result can
        # hold less (paper case6 seed 16: no hold, 0.20 m, against two holds and 0.133 m); the
        # corner checks and the refusal below always use the model as flown
        other = _placed_and_held(world, flown, end, for_time, model, search=replace(model, short_legs=False),
                                 fixed=fixed)
        if (len(other[3][0].holds), -min(h.predicted_clearance_m for h in other[3])) < \
                (len(holds[0].holds), -min(h.predicted_clearance_m for h in holds)):
            out, placement, legs, holds = other
    require_clear_on_wire(world, flown, out, k)
    require_predicted_clear(world, flown, holds, k, model)
    if end == "rtl":  # stop at the goal before turning back (the model's stop there)
        holds[0] = replace(holds[0], holds=holds[0].holds | {len(out) - 1})

    head = head_items(autopilot, out, world)
    radius = acceptance_radius_m(autopilot, world.flight)
    waypoints = [waypoint_items(leg, h.holds, world.flight, radius, model.item_radii(leg.points_m, h.holds))
                 for leg, h in zip(legs, holds)]
    items = renumber(head + [it for run in waypoints for it in run] + ending_items(end, out, world.flight))
    seqs, first = [], len(head)
    for run in waypoints:
        seqs.append(tuple(range(first, first + len(run))))
        first += len(run)
    fence_list = fence_items(world, margin_m=FLIGHT_MARGIN_FRACTION * flown.margin_m) if fence else []
    return Mission(items=items, fence_items=fence_list, rally_items=[], autopilot=autopilot,
                   home=home_of(out, world), cruise_speed_m_s=float(world.flight.speed_m_s),
                   corners=holds[0].corners, waypoint_seqs=seqs[0], waypoint_indices=out.plan_indices[1:],
                   scale=k, predicted_clearance_m=min(h.predicted_clearance_m for h in holds),
                   return_seqs=seqs[1] if end == "rtl" else (),
                   return_corners=holds[1].corners if end == "rtl" else (),
                   moved_m=placement.moved_m[1:])


def mission_path_m(mission: Mission, world: Scenario) -> np.ndarray | None:
    """The start (the mission's home) and its outbound NAV_WAYPOINTs, in ``world``'s local metres
    (the flown map): the path the vehicle was told to fly, which the flown-track placement moves
    off the plan's. None for a mission that does not say which items are its waypoints (read from
    a file). The start as the wire's degE7 has it, as its NAV_TAKEOFF does: a swap's escape flies that
    item as its first waypoint, and the monitor took it 4.6 mm off where the vehicle was told
    (test_inflight's pop-up on PX4 under load, braked inside the zone's margin)."""
    if not mission.waypoint_seqs:
        return None
    by_seq = {item.seq: item for item in mission.items}
    start = np.array(e7_to_local(deg_to_e7(mission.home[0]), deg_to_e7(mission.home[1]), world.origin), float).ravel()
    lat_e7 = np.array([by_seq[seq].x for seq in mission.waypoint_seqs])
    lon_e7 = np.array([by_seq[seq].y for seq in mission.waypoint_seqs])
    x, y = e7_to_local(lat_e7, lon_e7, world.origin)
    return np.vstack([start[None, :], np.column_stack([x, y])])


def check_options(autopilot: str, end: str) -> None:
    if autopilot not in AUTOPILOTS:
        raise InputError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    if end not in ENDINGS:
        raise InputError(f"end (--end) must be one of {', '.join(ENDINGS)}, got {end!r}")


def _flown_feasible_case(plan: Plan, scenario: Scenario, scale: float) -> tuple[float, Scenario, Plan]:
    """(k, the scenario and the plan on the flown map); NoPathError for a plan not fit to fly."""
    if not plan.feasible:
        raise NoPathError(f"plan for {plan.scenario} {plan.case} is not feasible: no mission made")
    k = check_scale(scale)
    world, flown = flown_case(scenario, plan, k)
    if len(flown.waypoints) < 2:
        raise NoPathError(f"plan for {plan.scenario} {plan.case} has {len(flown.waypoints)} waypoint(s), needs 2")
    return k, world, flown


def wire_leg(flown: Plan, world: Scenario) -> Leg:
    """The flown plan's path as the vehicle gets it (degE7). Waypoints that land on the same degE7
    position as the one before (the exact planner's dense arcs) would be zero-length legs: the
    first of each run is kept (the goal always)."""
    path = np.asarray(flown.waypoints, float)
    lat_e7, lon_e7 = _to_e7(path, world)
    keep = [0]
    for i in range(1, len(path)):
        if (lat_e7[i], lon_e7[i]) != (lat_e7[keep[-1]], lon_e7[keep[-1]]):
            keep.append(i)
        elif i == len(path) - 1 and len(keep) > 1:
            keep[-1] = i
    if len(keep) < 2:
        raise NoPathError(f"plan for {flown.scenario} {flown.case}: start and goal are the same point")
    return Leg(path[keep], lat_e7[keep], lon_e7[keep], tuple(keep))


def _to_e7(points: np.ndarray, world: Scenario) -> tuple[np.ndarray, np.ndarray]:
    lat, lon, _ = local_to_geodetic(points[:, 0], points[:, 1], world.origin)
    return deg_to_e7(lat), deg_to_e7(lon)


def _placed_and_held(world: Scenario, flown: Plan, end: str, for_time: bool, model: TrackModel, search=None,
                     fixed=frozenset()):
    """(the placed leg, its Placement, the legs flown, their CornerHolds): the waypoints placed for
    the ``search`` model (default ``model``), the holds checked with ``model``; ``fixed``: plan
    waypoints the placement keeps where they are."""
    wire = wire_leg(flown, world)
    out, placement = placed_for_flown_track(world, wire, margin_m=flown.margin_m, for_time=for_time,
                                            model=search or model,
                                            fixed=frozenset(k for k, i in enumerate(wire.plan_indices) if i in fixed))
    legs = [out, out.reversed()] if end == "rtl" else [out]
    return out, placement, legs, [corner_holds(world, leg, margin_m=flown.margin_m, model=model) for leg in legs]


def placed_for_flown_track(world: Scenario, leg: Leg, *, margin_m: float, for_time: bool = True,
                           model: TrackModel = TrackModel(), fixed=frozenset()) -> tuple[Leg, Placement]:
    """The leg after the post-pass of mission.flown_track (short legs merged, corner waypoints
    moved so the predicted flown track at the cruise speed keeps the margin), and what it did. A
    merged waypoint keeps the plan index of the first waypoint it replaces. Should two waypoints
    round to one degE7 position, the leg is flown as planned (the holds then do the work)."""
    # the predicted track aims WIRE_TOLERANCE_M above the whole margin, for the degE7 rounding, also
    # for PX4, whose track need keep less of it (TrackModel.required_clearance_m): where the map has
    # room its swing stays that far off (the placement's target), where not the corner checks
    # accept what PX4's track must keep
    placement = fit_flown_track(world, leg.points_m, speed_m_s=world.flight.speed_m_s, margin_m=margin_m,
                                for_time=for_time, model=model,
                                target_m=_flown_margin_m(margin_m) + WIRE_TOLERANCE_M, fixed=fixed)
    lat_e7, lon_e7 = _to_e7(placement.waypoints_m, world)
    if np.any((np.diff(lat_e7) == 0) & (np.diff(lon_e7) == 0)):
        unplaced = Placement(leg.points_m, tuple((i,) for i in range(len(leg))), (0.0,) * len(leg), (), math.nan)
        return leg, unplaced
    indices = tuple(leg.plan_indices[span[0]] for span in placement.spans)
    return Leg(placement.waypoints_m, lat_e7, lon_e7, indices), placement


def require_clear_on_wire(world: Scenario, flown: Plan, leg: Leg, k: float) -> None:
    """NoPathError unless the degE7 path is clear of every obstacle inflated by the flown margin
    (less WIRE_TOLERANCE_M, the rounding)."""
    wire = np.column_stack(e7_to_local(leg.lat_e7, leg.lon_e7, world.origin))
    margin = max(flown.margin_m - WIRE_TOLERANCE_M, 0.0)
    if not path_is_clear(world, wire, margin):
        why = first_conflict(world, wire, margin) or "not clear"
        raise NoPathError(f"plan for {flown.scenario} {flown.case} at scale {k:g}: {why}")


def acceptance_radius_m(autopilot: str, flight: Flight) -> float:
    """The waypoints' param2: the map's acceptance radius, on PX4 at least PX4_MIN_ACCEPTANCE_RADIUS_M."""
    if autopilot == "px4":
        return max(float(flight.acceptance_radius_m), PX4_MIN_ACCEPTANCE_RADIUS_M)
    return float(flight.acceptance_radius_m)


def track_model(autopilot: str, flight: Flight, *, takeoff: bool = False, integrator_m_s2=(0.0, 0.0)) -> TrackModel:
    """The corner model of the autopilot that flies the mission (mission.corner_cut.TrackModel): PX4
    switches at the items' acceptance radius (param2, ``acceptance_radius_m``); ``takeoff``: the
    mission starts on the ground (PX4's model climbs to the flight altitude first)."""
    climb = float(flight.altitude_m) if takeoff and autopilot == "px4" else 0.0
    integrator = tuple(float(a) for a in integrator_m_s2) if autopilot == "px4" else (0.0, 0.0)
    return TrackModel(autopilot=autopilot, acceptance_radius_m=acceptance_radius_m(autopilot, flight), takeoff_m=climb,
                      start_integrator_m_s2=integrator)


def corner_holds(world: Scenario, leg: Leg, *, margin_m: float, model: TrackModel = TrackModel()) -> CornerHolds:
    """The corner checks of ``leg`` at the cruise speed with the autopilot's corner ``model``, the
    holds they place where the predicted flown track would not keep the margin (less
    WIRE_TOLERANCE_M), and the predicted flown clearance with them; corners renumbered to plan
    waypoints."""
    speed = world.flight.speed_m_s
    corners = check_corners(world, leg.points_m, speed_m_s=speed, required_clearance_m=_flown_margin_m(margin_m, model),
                            model=model)
    holds = frozenset(c.index for c in corners if c.mitigate)
    predicted = predicted_clearance_m(world, leg.points_m, speed_m_s=speed, stops=holds, model=model)
    corners = tuple(replace(c, index=leg.plan_indices[c.index]) for c in corners)
    return CornerHolds(corners, holds, predicted)


def _flown_margin_m(margin_m: float, model: TrackModel = TrackModel()) -> float:
    """What the predicted flown track must keep: the model's share of the margin
    (TrackModel.required_clearance_m), less the degE7 rounding."""
    return max(model.required_clearance_m(margin_m) - WIRE_TOLERANCE_M, 0.0)


def require_predicted_clear(world: Scenario, flown: Plan, legs: list[CornerHolds], k: float,
                            model: TrackModel = TrackModel()) -> None:
    """NoPathError unless the predicted flown track of every leg, with its holds, keeps what the
    ``model``'s track must keep of the margin (TrackModel.required_clearance_m, less
    WIRE_TOLERANCE_M): the corner-cut model's half of the invariant that nothing reaches the
    uploader unless exact geometry shows it clear."""
    worst = min(leg.predicted_clearance_m for leg in legs)
    need = _flown_margin_m(flown.margin_m, model)
    if worst < need:
        raise NoPathError(f"plan for {flown.scenario} {flown.case} at scale {k:g}: the predicted flown track "
                          f"comes within {worst:.3f} m of an obstacle, even with holds (it must keep {need:.3f} m; "
                          f"margin {flown.margin_m:g} m)")


def home_of(leg: Leg, world: Scenario) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) of the leg's first point, at the origin's altitude."""
    lat, lon, _ = local_to_geodetic(*leg.points_m[0], world.origin)
    return float(lat), float(lon), float(world.origin.alt_m)


def _item(command: int, *, x=0, y=0, z=0.0, p1=0.0, p2=0.0, p3=0.0, frame=FRAME_POSITION) -> MissionItem:
    return MissionItem(seq=0, frame=frame, command=command, param1=float(p1), param2=float(p2),
                       param3=float(p3), x=int(x), y=int(y), z=float(z))


def head_items(autopilot: str, leg: Leg, world: Scenario) -> list[MissionItem]:
    """ArduPilot's home item, then DO_CHANGE_SPEED to the cruise speed, then NAV_TAKEOFF at the start."""
    flight = world.flight
    items = [home_item(*home_of(leg, world))] if autopilot == "ardupilot" else []
    items.append(_item(mavlink2.MAV_CMD_DO_CHANGE_SPEED, p1=SPEED_TYPE_GROUND, p2=flight.speed_m_s, p3=-1,
                       frame=FRAME_COMMAND))
    items.append(_item(mavlink2.MAV_CMD_NAV_TAKEOFF, x=leg.lat_e7[0], y=leg.lon_e7[0], z=flight.altitude_m))
    return items


def waypoint_items(leg: Leg, holds, flight: Flight, radius_m: float, radii=None) -> list[MissionItem]:
    """One NAV_WAYPOINT per point of the leg after its first, HOLD_S at the indices in ``holds``,
    acceptance radius (param2) ``radius_m``, or ``radii[i]`` where given (TrackModel.item_radii)."""
    radii = radii or {}
    return [_item(mavlink2.MAV_CMD_NAV_WAYPOINT, x=leg.lat_e7[i], y=leg.lon_e7[i], z=flight.altitude_m,
                  p1=HOLD_S if i in holds else 0.0, p2=radii.get(i, radius_m))
            for i in range(1, len(leg))]


def ending_items(end: str, out: Leg, flight: Flight) -> list[MissionItem]:
    """NAV_LAND at the goal | NAV_RETURN_TO_LAUNCH (after the way back) | NAV_LOITER_UNLIM at the goal."""
    if end == "land":
        return [_item(mavlink2.MAV_CMD_NAV_LAND, x=out.lat_e7[-1], y=out.lon_e7[-1])]
    if end == "rtl":
        return [_item(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=FRAME_COMMAND)]
    return [_item(mavlink2.MAV_CMD_NAV_LOITER_UNLIM, x=out.lat_e7[-1], y=out.lon_e7[-1], z=flight.altitude_m)]


def home_item(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    """ArduPilot's item 0: home, NAV_WAYPOINT in MAV_FRAME_GLOBAL_INT at an AMSL altitude, current=1
    (what Mission Planner and MAVProxy write there; the autopilot replaces it with its home)."""
    return MissionItem(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL_INT, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                       current=1, x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_m))


def renumber(items) -> list[MissionItem]:
    """Items with seq 0, 1, ... in order and current=1 on seq 0 only."""
    return [replace(it, seq=s, current=1 if s == 0 else 0) for s, it in enumerate(items)]


def for_autopilot(mission: Mission, autopilot: str) -> Mission:
    """The same mission laid out for the other autopilot: ArduPilot gets the home item at seq 0
    (from ``mission.home``), PX4 loses it, and DO_JUMP targets (seqs) move with their items.
    Fence and rally items are unchanged."""
    if autopilot not in AUTOPILOTS:
        raise InputError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    if autopilot == mission.autopilot:
        return mission
    if autopilot == "ardupilot":
        items = renumber([home_item(*mission.home)] + list(mission.items))
        shift = 1
    else:
        items = renumber(list(mission.items)[1:])
        shift = -1
    items = [replace(it, param1=it.param1 + shift) if it.command == mavlink2.MAV_CMD_DO_JUMP else it
             for it in items]
    return replace(mission, items=items, autopilot=autopilot,
                   waypoint_seqs=tuple(s + shift for s in mission.waypoint_seqs),
                   return_seqs=tuple(s + shift for s in mission.return_seqs))

