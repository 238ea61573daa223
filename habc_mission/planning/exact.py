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

Scale (maps of hundreds to thousands of obstacles). Every rounded corner of an inflated obstacle
is ~33 vertices, so the graph of a 1,000-building map would have ~150,000 nodes. Two measures
keep it usable:

- **Coarser arcs above a node budget.** When the validation polygons have more than
  ``NODE_BUDGET`` convex corners, the graph's nodes are taken from coarser polygons instead: each
  obstacle buffered by ``reach / cos(pi / (2 q))`` with q = 16, 8, 4 or 2 segments per quarter
  circle (the largest q within the budget). Their chords stay at least ``reach`` from the obstacle,
  so they contain the validation polygons, their pushed-out corners are clear, and every edge is
  still tested against the validation polygons: every path found is clear. It is longer than the
  fine optimum by at most ``(reach / cos(pi / (2 q)) - reach) * pi`` per obstacle it passes (half
  a turn at each of two rounded corners, a bound; 2 % of the margin per bend at q = 8). Then
  **refined**: the fine (validation) corners of the obstacles within that distance of the coarse
  route get their own exact graph (with start and goal), and its optimum is kept when shorter. The
  result is the fine optimum whenever the fine optimum passes the same obstacles (the common case),
  and within the bound otherwise (:func:`graph_arcs` says which q a map used).
- **Compiled, pruned edge tests.** The bitangent test runs compiled (numba) over the pairs, and a
  pair that passes is first walked over an occupancy raster (cells lying wholly inside an
  inflated obstacle): a sample in such a cell proves the edge blocked, so only edges that may be
  clear reach the exact shapely test, which is vectorised against the prepared union (itself an
  indexed, STRtree-like structure in GEOS). Dijkstra runs in scipy (csgraph).

The corner-to-corner part of the graph depends only on the scenario and the margin and is cached;
each case adds the start and goal edges and runs Dijkstra.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse
import shapely
from scipy.sparse import csgraph
from shapely.geometry.polygon import orient

from ..geometry import obstacle_field, points_clear, same_map, segments_clear
from ..scenario import INFLATE_QUAD_SEGS, Case, Scenario, inflation_reach_m
from .kernel import kernel

PUSH_M = 1e-6  # graph nodes lie this far outside the inflated obstacles
_TANGENT_SIN = 1e-3  # a vertex neighbour this close to the edge's line counts as on either side
_MAX_MITRE = 10.0  # cap of the push factor at very sharp corners
NODE_BUDGET = 20_000  # convex corners in the graph; above it, coarser arcs (module docstring)
COARSE_QUAD_SEGS = (16, 8, 4, 2)
OCCUPANCY_CELLS = 1024  # cells along the longer side of the occupancy raster


@dataclass(frozen=True)
class CornerGraph:
    """The case-independent part of the graph: clear corners (pushed out), the unit directions to
    their ring neighbours, the owning obstacle of each, and the clear bitangent edges (i < j)."""

    corners: np.ndarray  # (n, 2)
    to_before: np.ndarray
    to_after: np.ndarray
    owner: np.ndarray  # (n,) obstacle index
    i: np.ndarray
    j: np.ndarray
    quad_segs: int  # segments per quarter circle of the polygons the corners come from


def shortest_path(scenario: Scenario, case: Case, margin_m: float | None = None) -> np.ndarray | None:
    """The shortest clear path from ``case.start`` to ``case.goal`` as an (n, 2) array (start first,
    goal last), or None when no clear path exists (an endpoint blocked or the goal unreachable)."""
    margin = scenario.margin_m if margin_m is None else float(margin_m)
    scenario = same_map(scenario)  # the caches below are per map
    start, goal = np.asarray(case.start, float), np.asarray(case.goal, float)
    if not points_clear(scenario, np.stack([start, goal]), margin).all():
        return None
    if segments_clear(scenario, start, goal, margin)[0]:
        return np.stack([start, goal])
    nodes, graph = case_graph(scenario, case, margin)
    path = judged_route(scenario, margin, nodes, graph)
    if path is None:
        return None
    corners = _corner_graph(scenario, margin)
    if corners.quad_segs < INFLATE_QUAD_SEGS:
        path = _refine(scenario, margin, path, corners.quad_segs)
    return path


def judged_route(scenario: Scenario, margin_m: float, nodes: np.ndarray, graph) -> np.ndarray | None:
    """The shortest route from node 0 to node 1 whose every segment shapely calls clear: an edge
    the compiled test passed but shapely does not (a rounding case) is removed and Dijkstra run
    again. None when node 1 cannot be reached."""
    graph = graph.copy()
    while True:
        distance, parent = dijkstra(graph, 0)
        if math.isinf(distance[1]):
            return None
        route = route_to(parent, 1)
        path = nodes[route]
        bad = np.flatnonzero(~segments_clear(scenario, path[:-1], path[1:], margin_m))
        if not len(bad):
            return path
        for k in bad.tolist():
            graph[route[k], route[k + 1]] = 0.0
            graph[route[k + 1], route[k]] = 0.0
        graph.eliminate_zeros()


def graph_arcs(scenario: Scenario, margin_m: float) -> int:
    """Segments per quarter circle of the polygons the graph's corners come from (32: the
    validation polygons themselves, the exact optimum; fewer: see the module docstring)."""
    return _corner_graph(same_map(scenario), float(margin_m)).quad_segs


def case_graph(scenario: Scenario, case: Case, margin_m: float) -> tuple[np.ndarray, scipy.sparse.csr_matrix]:
    """The case's reduced visibility graph: (nodes (n, 2), symmetric sparse matrix of edge lengths),
    node 0 the start, node 1 the goal, the corners from 2 (the endpoints need no tangency)."""
    scenario = same_map(scenario)
    g = _corner_graph(scenario, margin_m)
    return _with_ends(scenario, margin_m, g.corners, g.to_before, g.to_after, g.i, g.j, case)


def _with_ends(scenario, margin_m, corners, to_before, to_after, i, j, case):
    start, goal = np.asarray(case.start, float), np.asarray(case.goal, float)
    nodes = np.vstack([start, goal, corners])
    ends = np.stack([start, goal])
    tangent = _tangent_matrix(corners, ends, to_before, to_after)  # (corners, 2)
    corner, end = np.nonzero(tangent)
    clear = ~_edges_hit(scenario, margin_m, corners[corner], nodes[end])
    i = np.concatenate([i + 2, end[clear]])
    j = np.concatenate([j + 2, corner[clear] + 2])
    if segments_clear(scenario, start, goal, margin_m)[0]:
        i, j = np.append(i, 0), np.append(j, 1)
    weight = np.hypot(*(nodes[j] - nodes[i]).T)
    # A zero-length edge would vanish from the sparse matrix: keep it as the smallest weight.
    weight = np.maximum(weight, np.finfo(float).tiny)
    n = len(nodes)
    graph = scipy.sparse.coo_matrix((np.concatenate([weight, weight]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                                    shape=(n, n)).tocsr()
    return nodes, graph


def connected(scenario: Scenario, case: Case, margin_m: float | None = None) -> bool:
    """Whether start and goal lie in one connected piece of the free space: the bounds less every
    obstacle inflated by the margin, by exact geometry (shapely). False proves that no clear path
    exists, whatever the planner; True says only that the pieces do not separate them (two
    obstacles touching at one point may still leave a piece no clear path can cross)."""
    margin = scenario.margin_m if margin_m is None else float(margin_m)
    pieces, tree = _free_pieces(same_map(scenario), margin, threading.get_ident())
    start, goal = shapely.points([case.start, case.goal])
    for k in tree.query(start, predicate="covered_by").tolist():
        if pieces[k].covers(goal):
            return True
    return False


@lru_cache(maxsize=64)
def _free_pieces(scenario: Scenario, margin_m: float, _thread: int) -> tuple:
    """The connected pieces of the free space (polygons, prepared) and an STRtree over them,
    cached per scenario, margin and thread: a prepared geometry queried from two threads at once
    crashes GEOS (libgeos/geos#825), as geometry.obstacle_field says (plan() on a Dask worker
    planning two cases in its two threads)."""
    bounds = shapely.box(*scenario.bounds_min, *scenario.bounds_max)
    pieces = tuple(shapely.get_parts(bounds.difference(obstacle_field(scenario, margin_m).blocked)))
    for piece in pieces:
        shapely.prepare(piece)
    return pieces, shapely.STRtree(pieces)


@lru_cache(maxsize=16)
def _corner_graph(scenario: Scenario, margin_m: float) -> CornerGraph:
    """The part of the visibility graph that does not depend on the case: clear corners, their
    neighbour directions and the clear corner-to-corner edges tangent at both ends (i < j)."""
    field = obstacle_field(scenario, margin_m)
    quad_segs = INFLATE_QUAD_SEGS
    corners, before, after, owner = _convex_corners(field.inflated)
    reach = inflation_reach_m(margin_m)
    for q in COARSE_QUAD_SEGS:
        if len(corners) <= NODE_BUDGET or reach <= 0:
            break
        distance = reach / math.cos(math.pi / (2 * q))
        coarse = [o.geometry.buffer(distance, quad_segs=q) for o in scenario.obstacles]
        corners, before, after, owner = _convex_corners(coarse)
        quad_segs = q
    keep = points_clear(scenario, corners, margin_m) if len(corners) else np.zeros(0, bool)
    corners, before, after, owner = corners[keep], before[keep], after[keep], owner[keep]
    to_before, to_after = _unit(before - corners), _unit(after - corners)
    i, j = _clear_bitangents(scenario, margin_m, corners, to_before, to_after)
    return CornerGraph(corners, to_before, to_after, owner, i, j, quad_segs)


def _clear_bitangents(scenario, margin_m, corners, to_before, to_after):
    """Pairs (i < j) of corners whose segment is tangent at both ends and clear."""
    occupancy, origin, inv_cell = _occupancy(scenario, margin_m)
    i, j = _bitangent_pairs(corners, to_before, to_after, _TANGENT_SIN ** 2, occupancy, origin, inv_cell)
    clear = ~_edges_hit(scenario, margin_m, corners[i], corners[j])
    return i[clear], j[clear]


def _refine(scenario: Scenario, margin_m: float, path: np.ndarray, quad_segs: int) -> np.ndarray:
    """The coarse optimum ``path`` tightened on the fine (validation) corners of the obstacles
    within the coarse polygons' excess of it (module docstring); the shorter of the two."""
    field = obstacle_field(scenario, margin_m)
    reach = inflation_reach_m(margin_m)
    slack = 2.0 * (reach / math.cos(math.pi / (2 * quad_segs)) - reach) + 1e-6
    tree = _inflated_tree(scenario, margin_m)
    near = np.unique(tree.query(shapely.linestrings(path), predicate="dwithin", distance=slack))
    corners, before, after, _ = _convex_corners([field.inflated[k] for k in near.tolist()])
    keep = points_clear(scenario, corners, margin_m) if len(corners) else np.zeros(0, bool)
    corners, before, after = corners[keep], before[keep], after[keep]
    to_before, to_after = _unit(before - corners), _unit(after - corners)
    i, j = _clear_bitangents(scenario, margin_m, corners, to_before, to_after)
    case = Case("refine", tuple(path[0]), tuple(path[-1]))
    nodes, graph = _with_ends(scenario, margin_m, corners, to_before, to_after, i, j, case)
    refined = judged_route(scenario, margin_m, nodes, graph)
    return path if refined is None or _length(refined) >= _length(path) else refined


def _length(path: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(path, axis=0).T)))


@lru_cache(maxsize=16)
def _inflated_tree(scenario: Scenario, margin_m: float) -> shapely.STRtree:
    return shapely.STRtree(obstacle_field(scenario, margin_m).inflated)


@lru_cache(maxsize=16)
def _occupancy(scenario: Scenario, margin_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(cells (nx, ny) bool, origin, 1 / cell): True where the whole cell lies inside an obstacle
    inflated by the margin (its centre inside the inflated polygon shrunk by half a diagonal), so a
    segment with a point in a True cell is surely blocked."""
    lo = np.asarray(scenario.bounds_min, float)
    hi = np.asarray(scenario.bounds_max, float)
    cell = max(float(np.max(hi - lo)) / OCCUPANCY_CELLS, 1e-6)
    nx, ny = (np.ceil((hi - lo) / cell).astype(int) + 1).tolist()
    grid = np.zeros((nx, ny), dtype=np.bool_)
    # The obstacle grown by the margin less half a cell diagonal (a coarse buffer lies inside the
    # true one, which lies inside the inflated polygon): a cell whose centre is in it is blocked.
    grow = float(margin_m) - cell * math.sqrt(0.5) * 1.001
    for obstacle in scenario.obstacles:
        inner = obstacle.geometry.buffer(grow, quad_segs=2)
        if inner.is_empty:
            continue
        x0, y0, x1, y1 = inner.bounds
        i0, j0 = max(0, int((x0 - lo[0]) / cell)), max(0, int((y0 - lo[1]) / cell))
        i1, j1 = min(nx, int((x1 - lo[0]) / cell) + 2), min(ny, int((y1 - lo[1]) / cell) + 2)
        if i0 >= i1 or j0 >= j1:
            continue
        gx, gy = np.meshgrid(lo[0] + cell * (np.arange(i0, i1) + 0.5), lo[1] + cell * (np.arange(j0, j1) + 0.5),
                             indexing="ij")
        grid[i0:i1, j0:j1] |= shapely.contains_xy(inner, gx, gy)
    return grid, lo, 1.0 / cell


def _surely_blocked(scenario: Scenario, margin_m: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) bool: segment a[k] -> b[k] has a sample in a wholly blocked cell (see _occupancy)."""
    occupancy, origin, inv_cell = _occupancy(scenario, margin_m)
    return _blocked_kernel(np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float),
                           occupancy, origin, inv_cell)


def _convex_corners(polygons):
    """Convex corners of every polygon ring, pushed out: (points, previous, next, owner index)."""
    points, prev_all, next_all, owners = [], [], [], []
    for index, geometry in enumerate(polygons):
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
                owners.append(np.full(int(convex.sum()), index, dtype=np.intp))
    if not points:
        empty = np.zeros((0, 2))
        return empty, empty, empty, np.zeros(0, np.intp)
    return np.vstack(points), np.vstack(prev_all), np.vstack(next_all), np.concatenate(owners)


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


@kernel
def _walk_blocked(ax, ay, bx, by, occupancy, ox, oy, inv_cell):
    """Whether segment a -> b has a sample (every half cell, ends excluded) in a True cell."""
    nx, ny = occupancy.shape
    steps = int(2.0 * math.hypot(bx - ax, by - ay) * inv_cell) + 1
    for s in range(1, steps):
        t = s / steps
        i = int((ax + t * (bx - ax) - ox) * inv_cell)
        j = int((ay + t * (by - ay) - oy) * inv_cell)
        if 0 <= i < nx and 0 <= j < ny and occupancy[i, j]:
            return True
    return False


@kernel
def _blocked_kernel(a, b, occupancy, origin, inv_cell):
    out = np.empty(a.shape[0], dtype=np.bool_)
    for k in range(a.shape[0]):
        out[k] = _walk_blocked(a[k, 0], a[k, 1], b[k, 0], b[k, 1], occupancy, origin[0], origin[1], inv_cell)
    return out


@kernel
def _bitangent_pairs(corners, to_before, to_after, tol2, occupancy, origin, inv_cell):
    """(i, j), i < j: the pairs tangent at both ends (_tangent_matrix's test, both ways, the same
    float operations) whose segment is not surely blocked on the occupancy raster."""
    n = corners.shape[0]
    cap = max(1024, 8 * n)
    out_i = np.empty(cap, np.intp)
    out_j = np.empty(cap, np.intp)
    count = 0
    for i in range(n):
        xi, yi = corners[i, 0], corners[i, 1]
        bx, by, ax, ay = to_before[i, 0], to_before[i, 1], to_after[i, 0], to_after[i, 1]
        for j in range(i + 1, n):
            dx = corners[j, 0] - xi
            dy = corners[j, 1] - yi
            bound = tol2 * (dx * dx + dy * dy)
            a = dx * by - dy * bx
            b = dx * ay - dy * ax
            if a * b < 0 and a * a > bound and b * b > bound:
                continue  # not tangent at i
            a = -dx * to_before[j, 1] - -dy * to_before[j, 0]
            b = -dx * to_after[j, 1] - -dy * to_after[j, 0]
            if a * b < 0 and a * a > bound and b * b > bound:
                continue  # not tangent at j
            if _walk_blocked(xi, yi, corners[j, 0], corners[j, 1], occupancy, origin[0], origin[1], inv_cell):
                continue
            if count == cap:
                cap *= 2
                grown_i = np.empty(cap, np.intp)
                grown_j = np.empty(cap, np.intp)
                grown_i[:count] = out_i[:count]
                grown_j[:count] = out_j[:count]
                out_i, out_j = grown_i, grown_j
            out_i[count] = i
            out_j[count] = j
            count += 1
    return out_i[:count].copy(), out_j[:count].copy()


# --------------------------------------------------------------------------- the compiled edge test

@dataclass(frozen=True)
class RingEdges:
    """Every ring edge of the inflated obstacles (the validation polygons), binned on a uniform
    grid (CSR: the edges of cell c are ``items[start[c]:start[c + 1]]``), for the exact test of
    many graph edges at once."""

    edges: np.ndarray  # (E, 4) x0, y0, x1, y1
    start: np.ndarray
    items: np.ndarray
    origin: np.ndarray
    inv_cell: float
    nx: int
    ny: int


@lru_cache(maxsize=16)
def _ring_edges(scenario: Scenario, margin_m: float) -> RingEdges:
    rings = []
    for polygon in obstacle_field(scenario, margin_m).inflated:
        for part in getattr(polygon, "geoms", [polygon]):
            for ring in [part.exterior, *part.interiors]:
                v = np.asarray(ring.coords)
                rings.append(np.hstack([v[:-1], v[1:]]))
    edges = np.vstack(rings) if rings else np.zeros((0, 4))
    lo = np.asarray(scenario.bounds_min, float)
    hi = np.asarray(scenario.bounds_max, float)
    side = int(min(2048, max(1, math.sqrt(max(len(edges), 1)))))
    cell = max(float(np.max(hi - lo)) / side, 1e-6)
    nx, ny = (np.ceil((hi - lo) / cell).astype(int) + 1).tolist()
    start, items = _bin_edges(edges, lo, 1.0 / cell, nx, ny)
    return RingEdges(edges, start, items, lo, 1.0 / cell, nx, ny)


@kernel
def _cell_range(lo, hi, origin, inv_cell, n):
    """The cells (first, last) a coordinate interval [lo, hi] overlaps, a little widened so that a
    point on a cell border is in both cells, clamped into the grid."""
    first = int(math.floor((lo - origin) * inv_cell - 1e-7))
    last = int(math.floor((hi - origin) * inv_cell + 1e-7))
    return min(max(first, 0), n - 1), min(max(last, 0), n - 1)


@kernel
def _bin_edges(edges, origin, inv_cell, nx, ny):
    counts = np.zeros(nx * ny + 1, np.intp)
    for pass_ in range(2):
        if pass_ == 1:
            start = np.zeros(nx * ny + 1, np.intp)
            for c in range(nx * ny):
                start[c + 1] = start[c] + counts[c]
            items = np.empty(start[-1], np.intp)
            fill = start[:-1].copy()
        for e in range(edges.shape[0]):
            i0, i1 = _cell_range(min(edges[e, 0], edges[e, 2]), max(edges[e, 0], edges[e, 2]), origin[0], inv_cell, nx)
            j0, j1 = _cell_range(min(edges[e, 1], edges[e, 3]), max(edges[e, 1], edges[e, 3]), origin[1], inv_cell, ny)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    if pass_ == 0:
                        counts[i * ny + j] += 1
                    else:
                        items[fill[i * ny + j]] = e
                        fill[i * ny + j] += 1
    return start, items


@kernel
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@kernel
def _on(ax, ay, bx, by, cx, cy):
    """c (collinear with a, b) lies on the closed segment a b."""
    return min(ax, bx) <= cx <= max(ax, bx) and min(ay, by) <= cy <= max(ay, by)


@kernel
def _segments_meet(ax, ay, bx, by, cx, cy, dx, dy):
    """The closed segments a b and c d share a point (touching counts, as in shapely)."""
    d1 = _orient(cx, cy, dx, dy, ax, ay)
    d2 = _orient(cx, cy, dx, dy, bx, by)
    d3 = _orient(ax, ay, bx, by, cx, cy)
    d4 = _orient(ax, ay, bx, by, dx, dy)
    if ((d1 > 0 and d2 < 0) or (d1 < 0 and d2 > 0)) and ((d3 > 0 and d4 < 0) or (d3 < 0 and d4 > 0)):
        return True
    return ((d1 == 0 and _on(cx, cy, dx, dy, ax, ay)) or (d2 == 0 and _on(cx, cy, dx, dy, bx, by))
            or (d3 == 0 and _on(ax, ay, bx, by, cx, cy)) or (d4 == 0 and _on(ax, ay, bx, by, dx, dy)))


@kernel
def _hits_kernel(a, b, edges, start, items, origin, inv_cell, nx, ny):
    """(n,) bool: segment a[k] -> b[k] meets a ring edge. The cells a segment passes are walked in
    order (Amanatides and Woo, "A fast voxel traversal algorithm", Eurographics 1987), each
    ring edge tested once per segment."""
    out = np.zeros(a.shape[0], np.bool_)
    stamp = np.full(edges.shape[0], -1, np.intp)
    for k in range(a.shape[0]):
        ax, ay, bx, by = a[k, 0], a[k, 1], b[k, 0], b[k, 1]
        gx, gy = (ax - origin[0]) * inv_cell, (ay - origin[1]) * inv_cell
        hx, hy = (bx - origin[0]) * inv_cell, (by - origin[1]) * inv_cell
        i, j = int(math.floor(gx)), int(math.floor(gy))
        i_end, j_end = int(math.floor(hx)), int(math.floor(hy))
        step_i = 1 if hx > gx else -1
        step_j = 1 if hy > gy else -1
        ddx, ddy = hx - gx, hy - gy
        t_dx = abs(1.0 / ddx) if ddx != 0 else np.inf
        t_dy = abs(1.0 / ddy) if ddy != 0 else np.inf
        t_x = ((i + (step_i > 0)) - gx) / ddx if ddx != 0 else np.inf
        t_y = ((j + (step_j > 0)) - gy) / ddy if ddy != 0 else np.inf
        hit = False
        for _ in range(abs(i_end - i) + abs(j_end - j) + 3):
            # Edges are binned with their ranges widened, so a segment passing a cell corner
            # (where the walk visits only two of the four cells) still meets every edge there.
            c = min(max(i, 0), nx - 1) * ny + min(max(j, 0), ny - 1)
            for p in range(start[c], start[c + 1]):
                e = items[p]
                if stamp[e] == k:
                    continue
                stamp[e] = k
                if _segments_meet(ax, ay, bx, by, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]):
                    hit = True
                    break
            if hit or (i == i_end and j == j_end):
                break
            if t_x < t_y:
                i += step_i
                t_x += t_dx
            else:
                j += step_j
                t_y += t_dy
        out[k] = hit
    return out


def _edges_hit(scenario: Scenario, margin_m: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) bool: segment a[k] -> b[k] meets the boundary of an obstacle inflated by the margin.
    For segments whose ends are clear (graph nodes, a case's ends) that is shapely's
    ``intersects`` with the inflated obstacles; the path found is still judged by shapely
    (:func:`shortest_path`). Occupancy first: most long candidate edges are surely blocked."""
    if not len(a):
        return np.zeros(0, bool)
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    hit = _surely_blocked(scenario, margin_m, a, b)
    rest = np.flatnonzero(~hit)
    r = _ring_edges(scenario, margin_m)
    hit[rest] = _hits_kernel(a[rest], b[rest], r.edges, r.start, r.items, r.origin, r.inv_cell, r.nx, r.ny)
    return hit


def dijkstra(graph: scipy.sparse.csr_matrix, source: int) -> tuple[np.ndarray, np.ndarray]:
    """Shortest distances and parents (-1 for the source and unreached nodes) from ``source``."""
    distance, parent = csgraph.dijkstra(graph, directed=True, indices=source, return_predecessors=True)
    parent = np.where(parent < 0, -1, parent)
    return distance, parent


def route_to(parent, node: int) -> list[int]:
    """The nodes from the tree's source to ``node``, following ``parent``."""
    route = [int(node)]
    while parent[route[-1]] >= 0:
        route.append(int(parent[route[-1]]))
    return route[::-1]
