"""Exact reference planner: the shortest path among the obstacles inflated by the margin.

The shortest path between two points among polygonal obstacles is a polyline whose inner vertices
are convex vertices of the obstacles (Lozano-Perez and Wesley, "An algorithm for planning
collision-free paths among polyhedral obstacles", CACM 22(10), 1979), so a visibility graph over
those vertices and Dijkstra's algorithm on it give the optimum. Only edges tangent to the obstacle
at both ends can lie on a shortest path (the reduced visibility graph), which prunes most pairs
before the exact shapely test.

The obstacles are the scenario's (circles and ellipses as circumscribing 64-gons) inflated with
``Obstacle.inflated`` (round joins, 32 segments per quarter circle): the same shapes the path
validation uses. Graph nodes are their convex vertices pushed out by ``PUSH_M`` along the corner's
mitre, so an edge along a boundary is not judged colliding by tangency; the optimum found is
therefore longer than the true one by a few micrometres plus the polygonisation of the arcs.
The corner-to-corner part of the graph depends only on the scenario and the margin and is cached;
each case adds the start and goal edges and runs Dijkstra.
"""
from __future__ import annotations

import heapq
import math
from functools import lru_cache

import numpy as np
import shapely
from shapely.geometry.polygon import orient

from ..geometry import obstacle_field, points_clear, segments_clear
from ..scenario import Case, Scenario

PUSH_M = 1e-6  # graph nodes lie this far outside the inflated obstacles
_TANGENT_SIN = 1e-3  # a vertex neighbour this close to the edge's line counts as on either side
_MAX_MITRE = 10.0  # cap of the push factor at very sharp corners


def shortest_path(scenario: Scenario, case: Case, margin_m: float | None = None) -> np.ndarray | None:
    """The shortest clear path from ``case.start`` to ``case.goal`` as an (n, 2) array (start first,
    goal last), or None when no clear path exists (an endpoint blocked or the goal unreachable)."""
    margin = scenario.margin_m if margin_m is None else float(margin_m)
    start, goal = np.asarray(case.start, float), np.asarray(case.goal, float)
    if not points_clear(scenario, np.stack([start, goal]), margin).all():
        return None
    if segments_clear(scenario, start, goal, margin)[0]:
        return np.stack([start, goal])

    nodes, neighbours = case_graph(scenario, case, margin)
    distance, parent = dijkstra(neighbours, 0, target=1)
    return None if math.isinf(distance[1]) else nodes[route_to(parent, 1)]


def case_graph(scenario: Scenario, case: Case, margin_m: float) -> tuple[np.ndarray, list]:
    """The case's reduced visibility graph: (nodes (n, 2), adjacency lists of (node, length)), node
    0 the start, node 1 the goal, the corners from 2 (the endpoints need no tangency)."""
    start, goal = np.asarray(case.start, float), np.asarray(case.goal, float)
    corners, to_before, to_after, i, j = _corner_graph(scenario, margin_m)
    nodes = np.vstack([start, goal, corners])
    tangent = _tangent_matrix(corners, np.stack([start, goal]), to_before, to_after)  # (corners, 2)
    corner, end = np.nonzero(tangent)
    clear = segments_clear(scenario, corners[corner], nodes[end], margin_m)
    i = np.concatenate([i + 2, end[clear]])
    j = np.concatenate([j + 2, corner[clear] + 2])
    if segments_clear(scenario, start, goal, margin_m)[0]:
        i, j = np.append(i, 0), np.append(j, 1)
    weight = np.hypot(*(nodes[j] - nodes[i]).T)
    neighbours: list[list[tuple[int, float]]] = [[] for _ in range(len(nodes))]
    for a, b, w in zip(i.tolist(), j.tolist(), weight.tolist()):
        neighbours[a].append((b, w))
        neighbours[b].append((a, w))
    return nodes, neighbours


def connected(scenario: Scenario, case: Case, margin_m: float | None = None) -> bool:
    """Whether start and goal lie in one connected piece of the free space: the bounds less every
    obstacle inflated by the margin, by exact geometry (shapely). False proves that no clear path
    exists, whatever the planner; True says only that the pieces do not separate them (two
    obstacles touching at one point may still leave a piece no clear path can cross)."""
    margin = scenario.margin_m if margin_m is None else float(margin_m)
    pieces = _free_pieces(scenario, margin)
    start, goal = shapely.points([case.start, case.goal])
    return any(piece.covers(start) and piece.covers(goal) for piece in pieces)


@lru_cache(maxsize=16)
def _free_pieces(scenario: Scenario, margin_m: float) -> tuple:
    """The connected pieces of the free space (polygons, prepared), cached per scenario and margin."""
    bounds = shapely.box(*scenario.bounds_min, *scenario.bounds_max)
    pieces = tuple(shapely.get_parts(bounds.difference(obstacle_field(scenario, margin_m).blocked)))
    for piece in pieces:
        shapely.prepare(piece)
    return pieces


@lru_cache(maxsize=16)
def _corner_graph(scenario: Scenario, margin_m: float):
    """The part of the visibility graph that does not depend on the case: clear corners, their
    neighbour directions and the clear corner-to-corner edges tangent at both ends (i < j)."""
    corners, before, after = _convex_corners(scenario, margin_m)
    keep = points_clear(scenario, corners, margin_m) if len(corners) else np.zeros(0, bool)
    corners, before, after = corners[keep], before[keep], after[keep]
    to_before, to_after = _unit(before - corners), _unit(after - corners)
    tangent = _tangent_matrix(corners, corners, to_before, to_after)
    i, j = np.nonzero(np.triu(tangent & tangent.T, k=1))
    clear = segments_clear(scenario, corners[i], corners[j], margin_m)
    return corners, to_before, to_after, i[clear], j[clear]


def _convex_corners(scenario: Scenario, margin_m: float):
    """Convex corners of every inflated obstacle ring, pushed out: (points, previous, next)."""
    field = obstacle_field(scenario, margin_m)
    points, prev_all, next_all = [], [], []
    for geometry in field.inflated:
        for polygon in getattr(geometry, "geoms", [geometry]):
            polygon = orient(polygon, sign=1.0)  # material on the left of every ring
            for ring in [polygon.exterior, *polygon.interiors]:
                v = np.asarray(ring.coords)[:-1]
                prev, nxt = np.roll(v, 1, axis=0), np.roll(v, -1, axis=0)
                d_in, d_out = v - prev, nxt - v
                turn = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
                convex = turn > 1e-15
                n_in = _right_normal(d_in)
                n_out = _right_normal(d_out)
                cos = np.sum(n_in * n_out, axis=1)
                mitre = (n_in + n_out) / np.maximum(1.0 + cos, 2.0 / _MAX_MITRE ** 2)[:, None]
                points.append((v + PUSH_M * mitre)[convex])
                prev_all.append(prev[convex])
                next_all.append(nxt[convex])
    if not points:
        empty = np.zeros((0, 2))
        return empty, empty, empty
    return np.vstack(points), np.vstack(prev_all), np.vstack(next_all)


def _right_normal(d: np.ndarray) -> np.ndarray:
    length = np.hypot(d[:, 0], d[:, 1])
    length[length == 0] = 1.0
    return np.column_stack([d[:, 1], -d[:, 0]]) / length[:, None]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-300)[:, None]


def _tangent_matrix(corners: np.ndarray, targets: np.ndarray, to_before: np.ndarray,
                    to_after: np.ndarray, block: int = 256) -> np.ndarray:
    """(corners, targets) bool: the line from corner r towards target c leaves both ring
    neighbours of the corner (unit vectors ``to_before``, ``to_after``) on one side, within the
    angle ``_TANGENT_SIN``. Computed in row blocks to bound memory."""
    out = np.empty((len(corners), len(targets)), dtype=bool)
    tol2 = _TANGENT_SIN ** 2
    for lo in range(0, len(corners), block):
        rows = slice(lo, min(lo + block, len(corners)))
        dx = targets[None, :, 0] - corners[rows, 0, None]
        dy = targets[None, :, 1] - corners[rows, 1, None]
        bound = tol2 * (dx * dx + dy * dy)
        a = dx * to_before[rows, 1, None] - dy * to_before[rows, 0, None]
        b = dx * to_after[rows, 1, None] - dy * to_after[rows, 0, None]
        out[rows] = ~((a * b < 0) & (a * a > bound) & (b * b > bound))
    return out


def dijkstra(neighbours: list, source: int, target: int | None = None) -> tuple[list, list]:
    """Shortest distances and parents from ``source`` over adjacency lists of (node, length);
    with ``target``, stops once the target is settled (the other distances may be too long)."""
    distance = [math.inf] * len(neighbours)
    parent = [-1] * len(neighbours)
    distance[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, node = heapq.heappop(heap)
        if node == target:
            break
        if d > distance[node]:
            continue
        for other, w in neighbours[node]:
            candidate = d + w
            if candidate < distance[other]:
                distance[other] = candidate
                parent[other] = node
                heapq.heappush(heap, (candidate, other))
    return distance, parent


def route_to(parent: list, node: int) -> list[int]:
    """The nodes from the tree's source to ``node``, following ``parent``."""
    route = [node]
    while parent[route[-1]] >= 0:
        route.append(parent[route[-1]])
    return route[::-1]
