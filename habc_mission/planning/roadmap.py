"""Topology-aware initial paths: distinct routes of the visibility graph, resampled to waypoints.

ABC's random initial paths (abc.py) reach the ways around the obstacles only by chance, and its
one-coordinate moves rarely carry a path across an obstacle to another way around: on maze-like
maps a run can end on the wrong side of a wall (plan.py then restarts it). Here part of the colony
starts on the ways that matter instead, as sampling-based planners seed from a roadmap:

- **Routes**: the reduced visibility graph of the case (exact.case_graph) searched from the start
  and from the goal (two Dijkstra trees); the route through node v is the shortest start -> v
  plus v -> goal. Taken in increasing length, a route is kept if it passes the obstacles on other
  sides than every route kept before (a different homology class: its signed crossings of one
  upward ray from inside each obstacle differ), so the routes are the shortest ways around the
  obstacles of up to ``count`` distinct classes (the "via-node" alternatives of Abraham et al.,
  "Alternative routes in road networks", SEA 2010). The first is the exact optimum.
- **Bends**: the corners a route turns at; the vertices of one rounded corner of an inflated
  obstacle (within the margin of each other) count as one bend. A bend of turn angle theta gets
  1, 2 or 3 waypoints (theta up to 45, 120, 180 degrees): the corners of a polyline around the
  bend's vertices, ``OFFSET_M`` outside them, whose edges turn by equal angles (around a 90-degree
  arc of radius r: 2 r with one point, 1.66 r with two, against 1.57 r along the arc).
- **Resampling**: the remaining waypoints go on the straight legs between bends, in proportion to
  their lengths, so a seeded path is the route itself.

The number of waypoints a map needs follows from its optimum's bends (:func:`waypoints_for`):
fewer than its bends cannot follow it. Nothing here is random: the routes depend only on the map,
the case and the margin, so :func:`guided_start` keeps them per map, case and margin (a bench
plans every case many times; building them took ~4 ms of a ~40 ms paper-map plan).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..geometry import same_map
from ..scenario import Case, Scenario
from .exact import case_graph, dijkstra, route_to
from .kernel import kernel

OFFSET_M = 0.005  # seeded bends lie this far outside the inflated obstacles (5 x the cost's epsilon)
BEND_FRACTION = 0.02  # route vertices closer than this share of the route's span form one bend
BEND_SPAN_CAP_M = 100.0  # ... of at most this span: across a city, 2 % of the span (tens of metres)
# would merge the corners of different buildings into one bend and cut between them
MIN_EXTRA_WAYPOINTS = 2  # waypoints beyond the optimum's bend points, for the legs
MAX_CANDIDATES = 400  # via nodes examined per case for distinct routes
MAX_TREE_SIGNATURES = 4_000_000  # nodes x obstacles up to which both trees' signatures are summed at once


def distinct_routes(scenario: Scenario, case: Case, margin_m: float, count: int) -> list[np.ndarray]:
    """Up to ``count`` routes (n, 2), start first, each in its own homology class, shortest first;
    [] when the goal cannot be reached."""
    nodes, graph = case_graph(scenario, case, margin_m)
    from_start, parent_start = dijkstra(graph, 0)
    if math.isinf(from_start[1]):
        return []
    from_goal, parent_goal = dijkstra(graph, 1)
    anchors = _obstacle_points(scenario)
    through = from_start + from_goal
    candidates = np.argsort(through, kind="stable")[:MAX_CANDIDATES].tolist()
    if len(nodes) * len(anchors) <= MAX_TREE_SIGNATURES:
        # The signature of the route through v is that of the start tree's path to v less that of
        # the goal tree's path to v (walked backwards), so each tree's signatures are summed once.
        signatures = _tree_signatures(nodes, parent_start, from_start, anchors) \
            - _tree_signatures(nodes, parent_goal, from_goal, anchors)
    else:
        # (nodes x obstacles) integers would not fit: the candidates' routes only, in one pass
        candidates = [v for v in candidates if not math.isinf(through[v])]
        paths = {v: route_to(parent_start, v) + route_to(parent_goal, v)[::-1][1:] for v in candidates}
        signatures = dict(zip(candidates, _route_signatures([nodes[paths[v]] for v in candidates], anchors)))
    routes, seen = [], set()
    for via in candidates:
        if len(routes) >= count or math.isinf(through[via]):
            break
        signature = signatures[via].tobytes()
        if signature in seen:
            continue
        indices = route_to(parent_start, via) + route_to(parent_goal, via)[::-1][1:]
        if len(set(indices)) == len(indices):  # not out and back along the same nodes
            seen.add(signature)
            routes.append(nodes[indices])
    return routes


def _route_signatures(routes: list[np.ndarray], anchors: np.ndarray) -> np.ndarray:
    """(routes, anchors): homology_signature of each route, each segment visiting only the anchors
    whose rays it can cross (x within its span, by the anchors sorted by x), compiled."""
    p = np.vstack([r[:-1] for r in routes])
    q = np.vstack([r[1:] for r in routes])
    owner = np.repeat(np.arange(len(routes)), [len(r) - 1 for r in routes])
    order = np.argsort(anchors[:, 0], kind="stable")
    return _signature_kernel(p, q, owner, len(routes), anchors[order], order)


@kernel
def _signature_kernel(p, q, owner, routes, sorted_anchors, order):
    """The counts of _crossings, summed per route, over the anchors in each segment's x span."""
    out = np.zeros((routes, sorted_anchors.shape[0]), np.int64)
    xs = sorted_anchors[:, 0]
    for k in range(p.shape[0]):
        px, py, qx, qy = p[k, 0], p[k, 1], q[k, 0], q[k, 1]
        lo, hi = min(px, qx), max(px, qx)
        dx = qx - px
        for a in range(np.searchsorted(xs, lo, side="right"), np.searchsorted(xs, hi, side="right")):
            ax, ay = xs[a], sorted_anchors[a, 1]
            rightward = px < ax <= qx
            leftward = qx < ax <= px
            if not (rightward or leftward):
                continue
            t = (ax - px) / dx
            if py + t * (qy - py) > ay:
                out[owner[k], order[a]] += 1 if rightward else -1
    return out


def homology_signature(route: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Per anchor point (one inside each obstacle), the signed count of the route's crossings of
    the upward vertical ray from it. Routes with the same ends and different signatures pass some
    obstacle on different sides."""
    return _crossings(route[:-1], route[1:], anchors).sum(axis=0)


def _crossings(p: np.ndarray, q: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """(segments, anchors): +1 where segment p -> q crosses the anchor's upward ray rightwards,
    -1 leftwards, else 0 (half-open in x, so a path through a ray's x counts once)."""
    p, q = p[:, None, :], q[:, None, :]
    ax, ay = anchors[None, :, 0], anchors[None, :, 1]
    rightward = (p[..., 0] < ax) & (ax <= q[..., 0])
    leftward = (q[..., 0] < ax) & (ax <= p[..., 0])
    dx = np.broadcast_to(q[..., 0] - p[..., 0], rightward.shape)
    t = np.divide(ax - p[..., 0], dx, out=np.zeros(rightward.shape), where=dx != 0)
    above = p[..., 1] + t * (q[..., 1] - p[..., 1]) > ay
    return (rightward & above).astype(np.int64) - (leftward & above).astype(np.int64)


def _tree_signatures(nodes: np.ndarray, parent, distance, anchors: np.ndarray) -> np.ndarray:
    """(nodes, anchors): the signature of each node's path from the tree's root."""
    parent = np.asarray(parent)
    reached = np.flatnonzero(parent >= 0)
    edges = np.zeros((len(nodes), len(anchors)), dtype=np.int64)
    edges[reached] = _crossings(nodes[parent[reached]], nodes[reached], anchors)
    out = np.zeros_like(edges)
    for v in reached[np.argsort(np.asarray(distance)[reached], kind="stable")].tolist():
        out[v] = out[parent[v]] + edges[v]  # a parent is nearer the root, so it is done first
    return out


def _obstacle_points(scenario: Scenario) -> np.ndarray:
    if not scenario.obstacles:
        return np.zeros((0, 2))
    return np.array([o.geometry.representative_point().coords[0] for o in scenario.obstacles])


def bends(route: np.ndarray, margin_m: float) -> list[np.ndarray]:
    """The route's interior vertices grouped into bends: runs of consecutive vertices closer than
    the margin or BEND_FRACTION of the route's span (one rounded corner of an inflated obstacle,
    or the many short edges of a circle or ellipse), each as an (m, 2) array."""
    near = max(margin_m, BEND_FRACTION * min(float(np.hypot(*np.ptp(route, axis=0))), BEND_SPAN_CAP_M))
    inner = route[1:-1]
    if not len(inner):
        return []
    apart = np.flatnonzero(np.hypot(*np.diff(inner, axis=0).T) > near) + 1
    return np.split(inner, apart)


def bend_points(before: np.ndarray, vertices: np.ndarray, after: np.ndarray, count: int) -> np.ndarray:
    """``count`` points around a bend: the corners of a polyline from the incoming direction
    (before -> first vertex) to the outgoing one (last vertex -> after), its edges turning by equal
    angles, each edge on a supporting line of the vertices moved OFFSET_M outwards."""
    d_in = vertices[0] - before
    d_out = after - vertices[-1]
    a_in, a_out = math.atan2(d_in[1], d_in[0]), math.atan2(d_out[1], d_out[0])
    turn = (a_out - a_in + math.pi) % (2 * math.pi) - math.pi
    side = -1.0 if turn > 0 else 1.0  # the outside of a left turn is on the right
    angles = a_in + turn * np.arange(count + 1) / count
    normals = side * np.column_stack([-np.sin(angles), np.cos(angles)])  # outward, per edge line
    offsets = ((vertices @ normals.T).max(axis=0) + OFFSET_M).tolist()  # each line: normal . x = offset
    (nx, ny), points = normals.T.tolist(), []
    for k in range(count):  # corner k: where edge lines k and k + 1 meet (Cramer's rule)
        det = nx[k] * ny[k + 1] - ny[k] * nx[k + 1]
        if abs(det) < 1e-9:
            points.append(vertices[len(vertices) // 2].tolist())
        else:
            points.append([(offsets[k] * ny[k + 1] - ny[k] * offsets[k + 1]) / det,
                           (nx[k] * offsets[k + 1] - offsets[k] * nx[k + 1]) / det])
    return np.array(points)


def points_per_bend(before: np.ndarray, vertices: np.ndarray, after: np.ndarray) -> int:
    """1, 2 or 3 waypoints for a bend turning by up to 45, 120 or 180 degrees."""
    d_in, d_out = vertices[0] - before, after - vertices[-1]
    cos = float(d_in @ d_out) / max(float(np.hypot(*d_in) * np.hypot(*d_out)), 1e-300)
    turn = math.degrees(math.acos(min(1.0, max(-1.0, cos))))
    return 1 if turn <= 45.0 else 2 if turn <= 120.0 else 3


def bend_polyline(route: np.ndarray, margin_m: float, budget: int | None = None) -> np.ndarray:
    """The route with each bend replaced by its bend points (start and goal kept); with a
    ``budget`` of interior points smaller than that needs, every bend gets one point."""
    groups = bends(route, margin_m)
    anchors = [route[0]] + [g[len(g) // 2] for g in groups] + [route[-1]]
    counts = [points_per_bend(anchors[k], g, anchors[k + 2]) for k, g in enumerate(groups)]
    if budget is not None and sum(counts) > budget:
        counts = [1] * len(groups)
    # The neighbours of a bend are the neighbouring bends' vertices, not their new points: the
    # supporting lines only need the direction in and out.
    out = [route[0]]
    for k, (g, c) in enumerate(zip(groups, counts)):
        before = groups[k - 1][-1] if k else route[0]
        after = groups[k + 1][0] if k + 1 < len(groups) else route[-1]
        out.extend(bend_points(before, g, after, c))
    out.append(route[-1])
    return np.array(out)


def waypoints_for(route: np.ndarray, margin_m: float, at_least: int) -> int:
    """The waypoints a problem needs to follow ``route`` (the optimum): its bend points plus
    MIN_EXTRA_WAYPOINTS, and no fewer than ``at_least``."""
    return max(at_least, len(bend_polyline(route, margin_m)) - 2 + MIN_EXTRA_WAYPOINTS)


def resample(polyline: np.ndarray, waypoints: int) -> np.ndarray:
    """A decision vector of ``waypoints`` points along ``polyline`` (start and goal excluded): its
    interior vertices, and the rest on its legs in proportion to their lengths. With fewer
    waypoints than interior vertices, points evenly spaced by length instead."""
    inner = len(polyline) - 2
    legs = np.hypot(*np.diff(polyline, axis=0).T)
    if inner > waypoints:
        along = np.concatenate([[0.0], np.cumsum(legs)])
        s = along[-1] * np.arange(1, waypoints + 1) / (waypoints + 1)
        return np.column_stack([np.interp(s, along, polyline[:, 0]), np.interp(s, along, polyline[:, 1])]).ravel()
    spare = waypoints - inner
    share = legs / max(legs.sum(), 1e-300) * spare
    extra = np.floor(share).astype(int)
    extra[np.argsort(-(share - extra), kind="stable")[:spare - extra.sum()]] += 1  # largest remainders
    points = []
    for k in range(len(legs)):
        a, b = polyline[k], polyline[k + 1]
        if k:
            points.append(a)
        f = np.arange(1, extra[k] + 1) / (extra[k] + 1)
        points.extend(a + f[:, None] * (b - a))
    return np.array(points).ravel()


def initial_paths(routes: list[np.ndarray], margin_m: float, waypoints: int | None = None, *,
                  at_least: int = 1, most: int = 64) -> np.ndarray:
    """Each route as a decision vector: (len(routes), 2 * waypoints). ``waypoints`` None: what the
    first route (the optimum) needs (:func:`waypoints_for`), within ``at_least`` .. ``most``."""
    polylines = [bend_polyline(routes[0], margin_m)]
    if waypoints is None:
        waypoints = min(most, max(at_least, len(polylines[0]) - 2 + MIN_EXTRA_WAYPOINTS))
    if len(polylines[0]) - 2 > waypoints:
        polylines = [bend_polyline(routes[0], margin_m, waypoints)]
    polylines += [bend_polyline(r, margin_m, waypoints) for r in routes[1:]]
    rows = [resample(p, waypoints) for p in polylines]
    return np.array(rows).reshape(len(routes), 2 * waypoints)


def guided_start(scenario: Scenario, case: Case, margin_m: float, count: int, waypoints: int | None = None,
                 *, at_least: int = 1, most: int = 64) -> np.ndarray | None:
    """initial_paths of the case's ``count`` distinct_routes, None when the goal cannot be reached;
    cached per map (geometry.same_map), case, margin and settings, read-only."""
    return _guided_start(same_map(scenario), case, float(margin_m), count, waypoints, at_least, most)


@lru_cache(maxsize=256)
def _guided_start(scenario, case, margin_m, count, waypoints, at_least, most):
    routes = distinct_routes(scenario, case, margin_m, count)
    if not routes:
        return None
    guides = initial_paths(routes, margin_m, waypoints, at_least=at_least, most=most)
    guides.setflags(write=False)
    return guides
