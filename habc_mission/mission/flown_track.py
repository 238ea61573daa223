"""Waypoints placed for the flown track: a post-pass over the planned path so that the corner-cut
model's predicted flown track keeps the margin, instead of stopping the vehicle with holds.

    fit_flown_track(scenario, waypoints, *, speed_m_s, margin_m) -> Placement
    merge_short_legs(...), place_for_flown_track(...)   (its two steps)

Why: the planner's path touches the obstacles inflated by the margin wherever it bends around one
(the shortest way round hugs them), and the vehicle cuts such a bend towards the obstacle
(mission.corner_cut), so every such bend used to get a 1 s hold: the vehicle stopped there. And
the path rounds each inflated corner with legs of a few centimetres, on which the vehicle cannot
reach its cruise speed and at each end of which it slows down.

1. ``merge_short_legs``: a short leg between two bends the same way is replaced by the point where
   the legs before and after it meet when extended (the path runs along the same two lines,
   outside the corner), if shapely shows the result clear of every obstacle inflated by the margin.
2. ``place_for_flown_track``, repeated until the predicted track (at the cruise speed) keeps the
   margin everywhere: take the predicted track's point closest to an obstacle; if it is nearer
   than the margin, try moves of the interior waypoints within the model's blend window of it,
   away from that obstacle by the shortfall (a waypoint alone straight away, along the extension of
   one of its legs or along its outer bisector; the waypoints in the window together; the nearest
   with its neighbours each away from their own nearest obstacle, for a bend in a gap). The first
   move that shapely shows clear (path outside every obstacle inflated by the margin, inside the
   bounds) and that raises the worst predicted clearance is kept. If none is, the vehicle must stop
   at the nearest waypoint: it becomes a hold, and the pass carries on with the rest.
3. ``fit_flown_track`` undoes a merge next to a hold (a stop costs more than a waypoint) and keeps,
   of its tries, the one with the fewest holds, then the fewest waypoints.

Start and goal never move; the mission builder re-checks the result as the vehicle gets it
(degE7) and places its holds with ``corner_cut.check_corners``, which the placed path leaves
without work except where no placement exists. What it costs: the path gets longer (on the paper's
map, seed 1: 0 to 7 % without the time polish, 0 to 13 % with it, where a longer path of longer
legs flies faster) and the mission's waypoints lie off the planned path by up to 0.54 m without
the polish, 0.78 m with it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from ..geometry import BOUNDS_TOLERANCE_M, obstacle_field, path_is_clear
from ..planning.kernel import kernel
from ..scenario import Scenario
from .corner_cut import (ARDUPILOT_TRACK, HOLD_S, NEAR_OUTLINE_M, PX4_SHORT_LEG_RADII, TrackModel,
                         _outline_kernel_nearer, _outline_kernel_nearest, _outlines,
                         nearest_clearance_m, nearest_obstacle_index, path_half_windows_m, predicted_track,
                         stop_distance_m)
from .flown_time import path_time_s
from .px4_track import CARRY_SIZE, _fly_leg, _fly_start, _track_buffers

STEP_SLACK_M = 0.002  # each move overshoots the shortfall by this much, so the loop ends
CLEAR_TOLERANCE_M = 1e-6  # a predicted clearance this close below the target counts as kept
MIN_GAIN_M = 1e-4  # a move is kept only if it raises the worst predicted clearance by this much
STEP_FRACTIONS = (1.0, 0.5, 0.25)  # of the estimated step, tried in turn while a move is not clear
_FRACTIONS = np.array(STEP_FRACTIONS)[:, None, None]
MIN_ALONG = 0.25  # a direction must point at least this much away from the obstacle
CHAIN_SHARES = (0.5, 1.0)  # of the step, for the neighbours in a chain move
MAX_ROUNDS = 400  # moves tried in all, before the remaining shortfalls get holds
MERGE_LEGS_BELOW = 2.0  # legs shorter than this many stop distances (speed up, slow down) are merged if clear
MERGE_MAX_DETOUR = 0.5  # ... and if the merge lengthens the path by at most this share of the leg
MERGE_MAX_STRETCH = 0.03  # ... and the merged path is at most this share longer than the input
MERGE_RETRIES = 3  # passes that undo the merges next to a hold
TIME_STEPS_M = (0.32, 0.16, 0.08, 0.04, 0.02, 0.01)  # waypoint moves tried by the time polish, coarse to fine
TIME_MIN_GAIN_S = 0.001  # a polish move is kept only if it saves this much modelled time
TIME_MAX_MOVES = 1500  # moves the polish may try (plan_to_mission runs in flight too)
_DIRECTIONS = tuple(np.array([math.cos(a), math.sin(a)]) for a in np.arange(8) * math.pi / 4)


@dataclass(frozen=True)
class Placement:
    """The waypoints after the post-pass and what it did."""

    waypoints_m: np.ndarray  # (m, 2), start and goal unchanged
    spans: tuple[tuple[int, ...], ...]  # per waypoint: the input waypoints it stands for (merges)
    moved_m: tuple[float, ...]  # per waypoint: how far it lies off the input path
    holds: tuple[int, ...]  # waypoints where no clear move keeps the margin: stop there
    predicted_clearance_m: float  # of the predicted flown track, stopping at ``holds``


def fit_flown_track(scenario: Scenario, waypoints, *, speed_m_s: float, margin_m: float,
                    target_m: float | None = None, for_time: bool = True,
                    model: TrackModel = ARDUPILOT_TRACK, fixed=frozenset(), incremental: bool = True) -> Placement:
    """The post-pass (module docstring): short legs merged, then waypoints placed. A merge that
    leaves a corner needing a hold is undone (a hold costs the vehicle a stop, a waypoint only a
    slowdown): the input waypoints around each hold are frozen and the pass runs again, at most
    ``MERGE_RETRIES`` times; of all the tries the one with the fewest holds, then the fewest
    waypoints, wins (the unmerged path among them), then ``polish_for_time`` (unless not
    ``for_time``: it costs a few hundred time-model evaluations, 0.1-1 s on the paper's map).
    ``target_m``: what the predicted track must keep (default ``margin_m``, what the path keeps).
    ``model``: whose flown track (mission.corner_cut.TrackModel) the waypoints are placed for.
    ``fixed``: indices of interior waypoints that stay where they are (never merged nor moved).
    ``incremental``: as place_for_flown_track's (the same result either way)."""
    p = np.asarray(waypoints, float)
    fixed = frozenset(fixed)
    frozen: set[int] = set(fixed)
    tries = []
    placed: dict = {}  # what each input placed to (the passes below often place one path again)

    def place(merged, spans) -> Placement:
        # a retry whose frozen merges leave the path as it was, and the unmerged try where nothing
        # was merged, place the same waypoints as a try before them: 31 % of the placements of
        # PX4's in-flight missions, and of their time, on the paper map (seeds 0-10)
        key = (merged.tobytes(), tuple(spans))
        if key not in placed:
            placed[key] = place_for_flown_track(scenario, merged, speed_m_s=speed_m_s, margin_m=margin_m,
                                                target_m=target_m, spans=spans, original=p, model=model,
                                                fixed=_kept(spans, fixed), incremental=incremental)
        return placed[key]

    for _ in range(MERGE_RETRIES + 1):
        merged, spans = merge_short_legs(scenario, p, speed_m_s=speed_m_s, margin_m=margin_m,
                                         frozen=frozenset(frozen))
        tries.append(place(merged, spans))
        if not tries[-1].holds:
            break
        # first the merges at the holds themselves, then those next to them
        for reach in (0, 1):
            near = {i for h in tries[-1].holds for k in range(h - reach, h + reach + 1)
                    if 0 < k < len(spans) - 1 for i in spans[k]}
            if not near <= frozen:
                break
        else:
            break
        frozen |= near
    if tries[-1].holds:
        tries.append(place(p, [(i,) for i in range(len(p))]))
    best = min(tries, key=lambda t: (len(t.holds), len(t.waypoints_m)))
    if not for_time:
        return best
    return polish_for_time(scenario, best, speed_m_s=speed_m_s, margin_m=margin_m,
                           target_m=margin_m if target_m is None else target_m, original=p, model=model,
                           fixed=_kept(best.spans, fixed), incremental=incremental)


def _kept(spans, fixed) -> frozenset[int]:
    """The indices after merge_short_legs of the input waypoints in ``fixed`` (never merged)."""
    return frozenset(k for k, span in enumerate(spans) if fixed.intersection(span))


def merge_short_legs(scenario: Scenario, waypoints, *, speed_m_s: float, margin_m: float,
                     frozen=frozenset()) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """The path with its short legs between two interior waypoints merged away, and for each
    waypoint left the input waypoints it stands for (in order).

    A leg B -> C shorter than ``MERGE_LEGS_BELOW`` stop distances (corner_cut.stop_distance_m:
    the leg on which the vehicle can speed up to the cruise speed and slow down), bending the same way at both
    ends, is replaced by the point X where the legs before and after it meet when extended (A -> B
    and D -> C): the path A -> X -> D runs along the same two lines, outside the corner. Kept only
    if shapely shows it clear of every obstacle inflated by the margin and it is at most
    ``MERGE_MAX_DETOUR`` times the leg longer and the whole path at most ``MERGE_MAX_STRETCH``
    longer than the input (merges chain: each one alone may be short and their sum not); input
    waypoints in ``frozen`` are never merged.
    Shortest leg first. Why: the vehicle slows at every waypoint and cannot reach its cruise speed
    on a short leg, and the planner's paths round the inflated obstacles' corners with legs of a
    few centimetres."""
    p = np.asarray(waypoints, float).copy()
    spans: list[tuple[int, ...]] = [(i,) for i in range(len(p))]
    limit = MERGE_LEGS_BELOW * float(stop_distance_m(speed_m_s))
    longest = (1.0 + MERGE_MAX_STRETCH) * _length_m(p)
    while len(p) > 3:
        lengths = np.hypot(*np.diff(p, axis=0).T)
        legs = [i for i in range(1, len(p) - 2) if lengths[i] < limit
                and not frozen.intersection(spans[i] + spans[i + 1])]
        for i in sorted(legs, key=lambda i: lengths[i]):
            x = _extended_corner(p[i - 1], p[i], p[i + 1], p[i + 2])
            if x is None:
                continue
            candidate = np.vstack([p[:i], x[None, :], p[i + 2:]])
            detour = np.hypot(*(x - p[i])) + np.hypot(*(p[i + 1] - x)) - lengths[i]
            if detour <= MERGE_MAX_DETOUR * lengths[i] and _length_m(candidate) <= longest \
                    and path_is_clear(scenario, candidate, margin_m):
                p, spans = candidate, spans[:i] + [spans[i] + spans[i + 1]] + spans[i + 2:]
                break
        else:
            break
    return p, spans


def _extended_corner(a, b, c, d) -> np.ndarray | None:
    """Where the lines a -> b and d -> c meet beyond b and c, if b and c bend the same way."""
    u, w = b - a, c - d
    cross = _cross(u, w)
    if abs(cross) < 1e-12:
        return None
    turn_b = _cross(b - a, c - b)
    turn_c = _cross(c - b, d - c)
    if turn_b * turn_c <= 0:
        return None
    # a + s u = d + r w
    rhs = d - a
    s = _cross(rhs, w) / cross
    r = _cross(rhs, u) / cross
    if s < 1.0 or r < 1.0:
        return None
    return a + s * u


def place_for_flown_track(scenario: Scenario, waypoints, *, speed_m_s: float, margin_m: float,
                          target_m: float | None = None, spans=None, original=None,
                          model: TrackModel = ARDUPILOT_TRACK, fixed=frozenset(),
                          incremental: bool = True) -> Placement:
    """The waypoints moved so the predicted flown track at ``speed_m_s`` keeps ``margin_m`` from
    every obstacle, and the holds where no clear move does (module docstring). ``scenario`` is
    the flown map; ``waypoints`` start first, goal last, clear of the obstacles inflated by
    ``margin_m``, as every returned path is. ``spans`` and ``original``: what the waypoints stand
    for when they come from ``merge_short_legs`` (default: themselves). ``target_m``: what the
    predicted track must keep (default ``margin_m``). ``fixed``: waypoints never moved.
    ``incremental``: PX4's tracks flown again only from the first leg a move changes (Px4Tracks;
    the same placement, False flies every try whole: tools/bench_making.py compares the two)."""
    target = margin_m if target_m is None else float(target_m)
    start = np.asarray(waypoints, float)
    spans = tuple(spans) if spans is not None else tuple((i,) for i in range(len(start)))
    original = start if original is None else np.asarray(original, float)
    p = start.copy()
    holds: set[int] = set()
    tracks = Px4Tracks(scenario, speed_m_s, model, incremental=incremental)
    worst = tracks.worst(p, holds)
    # every move kept is clear: known once, only the legs a move changes need checking
    legs = _MovedLegs(scenario, margin_m) if incremental and path_is_clear(scenario, p, margin_m) else None
    aways = {} if incremental else None
    for _ in range(MAX_ROUNDS):
        if worst[0] >= target - CLEAR_TOLERANCE_M:
            break
        if model.px4:  # PX4 flies a leg on its line: the waypoints it starts and ends at
            nearby = _leg_ends(p, worst[1], exclude=holds)
        else:
            half = float(path_half_windows_m(p, speed_m_s).max())  # the corners' reach changes as they move
            nearby = _interior_near(p, worst[1], half, exclude=holds)
        if not nearby:
            break
        movable = [i for i in nearby if i not in fixed]
        moved = None if not movable else _first_clear_move(scenario, p, movable, worst, margin_m=margin_m,
                                                           target_m=target, holds=holds, tracks=tracks, fixed=fixed,
                                                           legs=legs, aways=aways)
        if moved is None:
            holds.add(nearby[0])
            worst = tracks.worst(p, holds)
        else:
            p, worst = moved
    planned = shapely.LineString(original)
    moved_m = tuple(float(d) for d in shapely.distance(planned, shapely.points(p)))
    return Placement(waypoints_m=p, spans=spans, moved_m=moved_m, holds=tuple(sorted(holds)),
                     predicted_clearance_m=float(worst[0]))


def _first_clear_move(scenario, p, nearby, worst, *, margin_m, target_m, holds, tracks: Px4Tracks,
                      fixed=frozenset(), legs: _MovedLegs | None = None, aways=None):
    """(waypoints, worst) after the first move (cheapest in path length first, step 2 of the
    module docstring) that is clear and raises the worst predicted clearance (of ``tracks``), or None.
    ``legs``: ``p`` is known clear (path_is_clear), so only the legs a move changes are checked;
    ``aways``: a cache for _away_from_obstacles (pure: the same answer for the same points)."""
    clearance = worst[0]
    for indices, displacement in _moves(scenario, p, nearby, worst, target_m=target_m, holds=holds, fixed=fixed,
                                        aways={} if aways is None else aways):
        candidates = np.repeat(p[None], len(STEP_FRACTIONS), axis=0)  # one per fraction of the step
        candidates[:, indices] += _FRACTIONS * displacement[None]
        clear = legs.clear_each(candidates, indices) if legs else \
            [path_is_clear(scenario, candidate, margin_m) for candidate in candidates]
        for candidate, ok in zip(candidates, clear):
            if not ok:
                continue
            after = tracks.worst(candidate, holds, reject_at=clearance + MIN_GAIN_M)
            if after is not None and after[0] > clearance + MIN_GAIN_M:
                return candidate, after
    return None


def _moves(scenario, p, nearby, worst, *, target_m, holds, fixed, aways):
    """_first_clear_move's moves in the order tried: (waypoint indices, (k, 2) displacements for the
    whole step), cheapest in length first; each made only when the ones before it failed."""
    clearance, _, point = worst
    shortfall = target_m - clearance + STEP_SLACK_M

    def away_of(here, waypoint):
        key = (here.tobytes(), waypoint.tobytes())
        if key not in aways:
            aways[key] = _away_from_obstacles(scenario, here, waypoint)
        return aways[key]

    away = away_of(point, p[nearby[0]])
    for i in nearby[:2]:
        away_i = away_of(point, p[i])
        for d in _directions(p, i, away_i):
            yield [i], (shortfall / max(float(d @ away_i), MIN_ALONG) * d)[None, :]
    if len(nearby) > 1:
        yield list(nearby), np.tile(shortfall * away, (len(nearby), 1))
    # the nearest away from the obstacle, its neighbours each away from their own nearest obstacle
    # by a share of the step: a bend in a chain of legs tangent to obstacles on alternate sides
    # (a gap) opens up only when the legs next to it turn too
    i = nearby[0]
    for reach in (1, 2):
        chain = [k for k in range(i - reach, i + reach + 1)
                 if k != i and 0 < k < len(p) - 1 and k not in holds and k not in fixed]
        if not chain:
            continue
        own = np.array([away_of(p[k], p[k]) for k in chain])
        for share in CHAIN_SHARES:
            shares = np.array([share ** abs(k - i) for k in chain])[:, None]
            yield [i] + chain, np.vstack([shortfall * away, shares * shortfall * own])


class _MovedLegs:
    """path_is_clear of a move of some waypoints of a path known clear: only the legs into and out
    of the moved waypoints, and only those in the bounds (path_is_clear and segments_clear are leg
    by leg; the same predicates on the same points). The placement checks ~40000 moves per flight:
    which legs a move of given waypoints changes is worked out once per waypoints moved."""

    def __init__(self, scenario: Scenario, margin_m: float):
        self.blocked = obstacle_field(scenario, margin_m).blocked
        self.low = np.asarray(scenario.bounds_min) - BOUNDS_TOLERANCE_M  # points_in_bounds' edges
        self.high = np.asarray(scenario.bounds_max) + BOUNDS_TOLERANCE_M
        self._legs: dict = {}  # (n, moved waypoints) -> (their indices, (k, 2) start and end of each leg)

    def clear_each(self, candidates: np.ndarray, indices) -> np.ndarray:
        """(f,) bool: each of the (f, n, 2) ``candidates``, moves of the same ``indices`` of one
        path, is clear (one shapely call for them all)."""
        n = candidates.shape[1]
        key = (n, tuple(indices))
        legs = self._legs.get(key)
        if legs is None:
            changed = sorted({j for i in indices for j in (i - 1, i) if 0 <= j < n - 1})
            legs = self._legs[key] = (np.array(indices, np.int64), np.array([(j, j + 1) for j in changed], np.int64))
        moved = candidates[:, legs[0]]
        inside = ((moved >= self.low) & (moved <= self.high)).all(axis=(1, 2))
        lines = shapely.linestrings(candidates[:, legs[1]].reshape(-1, 2, 2))
        return inside & ~shapely.intersects(self.blocked, lines).reshape(len(candidates), -1).any(axis=1)


def _directions(p: np.ndarray, i: int, away: np.ndarray) -> list[np.ndarray]:
    """Unit moves of waypoint ``i`` that take it away from the obstacle: straight away, along its
    incoming leg (that leg stays on its line), back along its outgoing leg (likewise), and along the
    outer bisector of its corner."""
    incoming, outgoing = p[i] - p[i - 1], p[i] - p[i + 1]
    options = [away]
    for v in (incoming, outgoing, _unit(incoming) + _unit(outgoing)):
        u = _unit(v)
        if u @ away >= MIN_ALONG:
            options.append(u)
    return options


def _length_m(points: np.ndarray) -> float:
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(*v))
    return v / n if n > 1e-12 else np.zeros(2)


def _worst(scenario: Scenario, waypoints: np.ndarray, speed_m_s: float, holds,
           model: TrackModel = ARDUPILOT_TRACK) -> tuple[float, float, np.ndarray]:
    """(clearance, arc length along the planned path, point) of the predicted track's point
    closest to an obstacle (not inflated; negative inside), the vehicle stopping at ``holds``."""
    s, track = predicted_track(waypoints, speed_m_s, stops=holds, model=model)
    if not scenario.obstacles:
        return math.inf, 0.0, track[0]
    clearance, j = nearest_clearance_m(scenario, track)
    return clearance, float(s[j]), track[j]


def _interior_near(waypoints: np.ndarray, s: float, half_m: float, *, exclude) -> list[int]:
    """Interior waypoints within the blend window of arc length ``s``, not excluded, nearest first."""
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(waypoints, axis=0).T))])
    free = [i for i in range(1, len(waypoints) - 1)
            if i not in exclude and abs(offsets[i] - s) <= half_m + 1e-9]
    return sorted(free, key=lambda i: abs(offsets[i] - s))


def _leg_ends(waypoints: np.ndarray, s: float, *, exclude) -> list[int]:
    """PX4: the interior waypoints the leg at arc length ``s`` starts and ends at (the bend it swings
    out of first), not excluded."""
    offsets = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(waypoints, axis=0).T))])
    interior = range(1, len(waypoints) - 1)
    passed = [i for i in interior if offsets[i] <= s + 1e-9][-1:]
    ahead = [i for i in interior if offsets[i] > s + 1e-9][:1]
    return [i for i in passed + ahead if i not in exclude]


def _away_from_obstacles(scenario: Scenario, point: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
    """Unit vector from the nearest obstacle's nearest point towards ``point`` (away from it; out of
    it when ``point`` is inside); towards the waypoint where that is undefined."""
    here = shapely.Point(point)
    nearest = scenario.obstacles[nearest_obstacle_index(scenario, point)]
    inside = nearest.geometry.contains(here)
    edge = nearest.geometry.boundary if inside else nearest.geometry
    foot = np.asarray(shapely.shortest_line(edge, here).coords[0])
    v = (foot - point) if inside else (point - foot)
    if np.hypot(*v) < 1e-12:
        v = waypoint - point
    return _unit(v)


def polish_for_time(scenario: Scenario, placement: Placement, *, speed_m_s: float, margin_m: float,
                    target_m: float, original=None, model: TrackModel = ARDUPILOT_TRACK,
                    fixed=frozenset(), incremental: bool = True) -> Placement:
    """``placement``, or a faster one with no more holds: interior waypoints moved (one, or two
    neighbours together: a leg shifted; ``_DIRECTIONS`` times ``TIME_STEPS_M``, coarse to fine,
    each gain kept) while the modelled time (flown_time.path_time_s) drops by at least
    ``TIME_MIN_GAIN_S`` and shapely shows the path clear of every obstacle inflated by
    ``margin_m``; then ``place_for_flown_track`` from there, so the predicted flown track keeps
    ``target_m`` again (the time search may bring corners closer). At most ``TIME_MAX_MOVES`` moves
    are tried (plan_to_mission also runs in flight)."""
    p = placement.waypoints_m
    if len(p) < 3 or speed_m_s <= 0:
        return placement
    holds = set(placement.holds)
    before_s = path_time_s(p, speed_m_s, stops=holds)
    faster = _faster_clear_path(scenario, p, speed_m_s=speed_m_s, margin_m=margin_m, holds=holds, time_s=before_s,
                                fixed=fixed)
    if faster is None:
        return placement
    spans = placement.spans
    original = p if original is None else np.asarray(original, float)
    replaced = place_for_flown_track(scenario, faster, speed_m_s=speed_m_s, margin_m=margin_m, target_m=target_m,
                                     spans=spans, original=original, model=model, fixed=fixed,
                                     incremental=incremental)
    if len(replaced.holds) > len(placement.holds) or \
            path_time_s(replaced.waypoints_m, speed_m_s, stops=set(replaced.holds)) > before_s - TIME_MIN_GAIN_S:
        return placement
    return replaced


def _faster_clear_path(scenario: Scenario, p: np.ndarray, *, speed_m_s: float, margin_m: float,
                       holds, time_s: float, fixed=frozenset()) -> np.ndarray | None:
    """The pattern search of ``polish_for_time`` from ``p``, whose modelled time is ``time_s``
    (path clear, predicted track not checked); None if no move saves time."""
    p, best_s = p.copy(), time_s
    groups = [(i,) for i in range(1, len(p) - 1)] + [(i, i + 1) for i in range(1, len(p) - 2)]
    groups = [g for g in groups if not fixed.intersection(g)]
    moves, found = 0, False
    for step in TIME_STEPS_M:
        improved = True
        while improved and moves < TIME_MAX_MOVES:
            improved = False
            for group in groups:
                for d in _DIRECTIONS:
                    moves += 1
                    candidate = p.copy()
                    candidate[list(group)] += step * d
                    time_s = path_time_s(candidate, speed_m_s, stops=holds)
                    if time_s <= best_s - TIME_MIN_GAIN_S and path_is_clear(scenario, candidate, margin_m):
                        p, best_s, improved, found = candidate, time_s, True, True
    return p if found else None


class Px4Tracks:
    """PX4's predicted tracks (mission.px4_track) of the paths one placement tries, each flown only
    from the first leg whose inputs differ from the last path flown to its end (the base): leg k
    reads waypoints k-1..k+1, its radius and flags and the state the legs before it leave
    (px4_track._fly_leg), so a move of waypoint i flies again from leg i-1 on. The clearance is
    measured leg by leg from the smallest of the legs before (corner_cut._outline_kernel_nearer:
    the same points measured against the same obstacles as nearest_clearance_m on the whole
    track), and a try is dropped at the first leg that comes no farther than ``reject_at`` from an
    obstacle. So ``worst`` answers what ``_worst`` does, to the bit (tests/mission/test_flown_track.py
    compares the placements). Why: in flight the placement of a PX4 mission flew the whole model
    ~1000 times, ~1 ms each. ``incremental=False``: ``_worst`` every time."""

    def __init__(self, scenario: Scenario, speed_m_s: float, model: TrackModel, *, incremental: bool = True):
        self.scenario, self.speed_m_s, self.model = scenario, float(speed_m_s), model
        outlines = _outlines(scenario.obstacles) if scenario.obstacles else None
        self.outlines = outlines if incremental and model.px4 and speed_m_s > 0 else None
        self.base: dict | None = None  # per leg k (0: the start): its carry, first point, the lowest so far
        self._hold_flags: dict = {}  # (n, holds) -> their flags (a placement adds a hold at a time)
        self._starts: dict = {}  # (n, start) -> _started's base

    def worst(self, waypoints: np.ndarray, holds, reject_at: float = -math.inf):
        """``_worst`` of ``waypoints`` stopping at ``holds``; None if its clearance is at most
        ``reject_at`` (then only known to be so)."""
        p = np.ascontiguousarray(waypoints, float)
        if self.outlines is None or len(p) < 2:
            return _worst(self.scenario, p, self.speed_m_s, holds, self.model)
        inputs, first = self._inputs(p, holds)
        base = self.base
        if first == 1:
            base = self._started(p)
            if base is None:
                return _worst(self.scenario, p, self.speed_m_s, holds, self.model)
        low, low_at = float(base["low"][first - 1]), int(base["low_at"][first - 1])
        if low <= reject_at:
            return None
        if first == len(p):
            return self._answer(base, low, low_at)
        kept = int(base["begins"][first])
        corners, radii, stops, hold_flags, offsets = inputs
        xs, ys, along, m, carries, begins, lows, lows_at, unsure, rejected = _fly_on_checked(
            corners, radii, stops, hold_flags, self.speed_m_s, HOLD_S, offsets, base["carries"][first].copy(), first,
            *self.outlines, low, low_at, kept, reject_at)
        if unsure:  # a point on an outline: shapely says which side (nearest_clearance_m)
            return _worst(self.scenario, p, self.speed_m_s, holds, self.model)
        if rejected:
            return None
        flown = {"inputs": inputs,
                 "carries": np.vstack([base["carries"][:first], carries[first:]]),
                 "begins": np.concatenate([base["begins"][:first], begins[first:] + kept]),
                 "low": np.concatenate([base["low"][:first], lows[first:]]),
                 "low_at": np.concatenate([base["low_at"][:first], lows_at[first:]]),
                 "xs": np.concatenate([base["xs"][:kept], xs[:m]]), "ys": np.concatenate([base["ys"][:kept], ys[:m]]),
                 "along": np.concatenate([base["along"][:kept], along[:m]])}
        self.base = flown
        return self._answer(flown, float(lows[-1]), int(lows_at[-1]))

    def _inputs(self, p: np.ndarray, holds) -> tuple[tuple, int]:
        """(px4_track's inputs for ``p`` stopping at ``holds``, as px4_inputs(p, stops=holds,
        radii=model.item_radii(p, holds)) makes them; the first leg (1..n-1) whose inputs differ
        from the base's: n if none, 1 without a base), in one compiled call (_try_inputs): in numpy
        the two cost a third of a PX4 swap's making (paper map)."""
        n, model = len(p), self.model
        key = (n, frozenset(holds))
        hold_flags = self._hold_flags.get(key)
        if hold_flags is None:
            hold_flags = np.zeros(n, np.bool_)
            hold_flags[[int(i) for i in holds]] = True
            self._hold_flags[key] = hold_flags
        old = None if self.base is None else self.base["inputs"]
        known = old is not None and len(old[0]) == n
        if not known:
            old = (p, hold_flags, hold_flags, hold_flags)  # not read
        held = model.held_radius_m
        radii, offsets, first = _try_inputs(p, hold_flags, float(model.acceptance_radius_m), float(held),
                                            PX4_SHORT_LEG_RADII * model.acceptance_radius_m,
                                            model.px4 and held < model.acceptance_radius_m, model.short_legs,
                                            old[0], old[1], old[2], old[3], known)
        # one array for both flags: a placement's stops are all holds (px4_inputs with no rests)
        return (p, radii, hold_flags, hold_flags, offsets), int(first)

    def _started(self, p: np.ndarray) -> dict | None:
        """A base holding only the start (its clearance) and the state there, or None if the start
        lies on an outline; made once per start and length (the placement never moves the start;
        every base built on it copies what it reads)."""
        key = (len(p), p[0].tobytes())
        if key not in self._starts:
            self._starts[key] = self._start_base(p)
        return self._starts[key]

    def _start_base(self, p: np.ndarray) -> dict | None:
        model = self.model
        ix, iy = model.start_integrator_m_s2
        carry = _fly_start(p[0, 0], p[0, 1], 0.0, 0.0, float(model.takeoff_m), float(ix), float(iy))
        low, _, unsure = _outline_kernel_nearest(p[:1, 0].copy(), p[:1, 1].copy(), *self.outlines, NEAR_OUTLINE_M)
        if unsure:
            return None
        n = len(p)
        carries = np.zeros((n, CARRY_SIZE))
        carries[1] = carry
        return {"inputs": None, "carries": carries, "begins": np.ones(n, np.int64), "low": np.full(n, low),
                "low_at": np.zeros(n, np.int64), "xs": p[:1, 0].copy(), "ys": p[:1, 1].copy(), "along": np.zeros(1)}

    @staticmethod
    def _answer(flown: dict, clearance: float, j: int) -> tuple[float, float, np.ndarray]:
        return clearance, float(flown["along"][j]), np.array([flown["xs"][j], flown["ys"][j]])


@kernel
def _fly_on_checked(corners, radii, stop_flags, hold_flags, speed_m_s: float, hold_s: float, offsets, carry,
                    first: int, vertices, starts, boxes, low: float, low_at: int, kept: int, reject_at: float):
    """Px4Tracks' flight of legs ``first``.. from ``carry``, the track before them ``kept`` points
    long with its smallest clearance ``low`` first at point ``low_at``: px4_track._fly's points from
    there; per leg (indexed by the waypoint flown to) its carry at its start, its first point's index
    (from the first flown here), the smallest clearance so far and the first point with it (of the
    whole track); whether a point measured lay on an outline, whether it stopped at a leg that came
    no farther than ``reject_at``."""
    n = corners.shape[0]
    xs, ys, legs, along = _track_buffers(1024)
    carries, begins = np.zeros((n, carry.shape[0])), np.zeros(n, np.int64)
    lows, lows_at = np.full(n, low), np.full(n, low_at)
    m, unsure = 0, False
    for k in range(first, n):
        carries[k] = carry
        begins[k] = m
        xs, ys, legs, along, m = _fly_leg(corners, radii, stop_flags, hold_flags, speed_m_s, hold_s, offsets, carry,
                                          k, xs, ys, legs, along, m)
        lower, at, near = _outline_kernel_nearer(xs[begins[k]:m], ys[begins[k]:m], vertices, starts, boxes,
                                                 NEAR_OUTLINE_M, low)
        if at >= 0:
            low, low_at = lower, kept + begins[k] + at
        lows[k], lows_at[k] = low, low_at
        unsure = unsure or near
        if low <= reject_at:
            return xs, ys, along, m, carries, begins, lows, lows_at, unsure, True
    return xs, ys, along, m, carries, begins, lows, lows_at, unsure, False


@kernel
def _try_inputs(p, hold_flags, radius_m: float, held_m: float, short_m: float, use_held: bool, short_legs: bool,
                old_corners, old_radii, old_stops, old_holds, known: bool):
    """Px4Tracks._inputs' compiled part: (the acceptance radii as px4_inputs sets them from
    TrackModel.item_radii, px4_inputs' arc length offsets, the first leg whose inputs differ from
    the old ones: n if none, 1 unless ``known``). numpy's arithmetic there (np.hypot is C's hypot,
    cumsum adds in order), so the same figures to the bit."""
    n = p.shape[0]
    legs = np.empty(max(n - 1, 0))
    offsets = np.empty(n)
    offsets[0] = 0.0
    for i in range(n - 1):
        legs[i] = math.hypot(p[i + 1, 0] - p[i, 0], p[i + 1, 1] - p[i, 1])
        offsets[i + 1] = offsets[i] + legs[i]
    radii = np.full(n, radius_m)
    if use_held:
        if short_legs:
            for i in range(1, n - 1):
                if min(legs[i - 1], legs[i]) < short_m:
                    radii[i] = held_m
        for i in range(n):
            if hold_flags[i]:
                radii[i] = held_m
    if not known:
        return radii, offsets, 1
    moved = np.empty(n, np.bool_)
    for i in range(n):
        moved[i] = p[i, 0] != old_corners[i, 0] or p[i, 1] != old_corners[i, 1]
    for k in range(1, n):  # leg k reads waypoints k - 1, k and k + 1, its radius and flags
        if moved[k - 1] or moved[k] or (k + 1 < n and moved[k + 1]) or radii[k] != old_radii[k] \
                or hold_flags[k] != old_stops[k] or hold_flags[k] != old_holds[k]:
            return radii, offsets, k
    return radii, offsets, n
