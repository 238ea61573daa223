"""The path problem: decision vector, cost (paper Eq. 1-2), fitness (Eq. 6), probabilities (Eq. 7).

A solution is the decision vector of Eq. (3): ``n`` intermediate waypoints between the fixed start
and goal, flattened as (x1, y1, ..., xn, yn) in local metres; the path is the polyline
start, w1, ..., wn, goal. Its cost is the paper's Eq. (1)-(2) as the source code the paper was built
on computes it (G. Gilardi, PathPlanning, 2021; see shared/paper/fig3-reconstruction.json)::

    f = (1 + E) * L
    L = polyline length (exact sum of segment lengths)
    E = sum over obstacles o, over sample points p inside o inflated by the margin, of k_o / |p - c_o|
        + sum over (segment, capsule) pairs that touch, of k_o / rho_o      (exact term, see below)

``c_o`` is ``Obstacle.centroid`` and ``k_o`` is ``Obstacle.k``. The sample points are
``SAMPLES_PER_SEGMENT`` evenly spaced points per segment (t = 0, 1/S, ..., (S-1)/S of each segment).

Sampled term (the paper's). Whether a sample point is inside an inflated obstacle, and its k/d, are
read from a raster prepared once per (obstacles, margin): cells of ``RASTER_CELL_M`` (coarser on maps
that would need more than ``MAX_RASTER_CELLS``), each holding
the sum of k/d over the obstacles whose inflated shape contains the cell centre, the shape shrunk by
half a cell diagonal so a clear point never reads a marked cell. Membership is therefore exact
except within a cell of an inflated boundary, and d is measured from the cell centre (an error of at
most ``RASTER_CELL_M / sqrt(2)``). Reading it is one gather for the whole colony.

Exact term (ours: "a path that crosses an inflated obstacle always costs more than a clear path of
similar length"). Sampling misses thin crossings and clipped corners, so every segment is also tested
in closed form against capsules (segments grown by a radius) that together cover every inflated
obstacle: a polygon grown by the margin is the union of its edges' capsules of radius margin and the
polygon itself, and a path can only enter the polygon by touching an edge ("the margin" here is
``scenario.inflation_reach_m(margin)``, the reach of the polygons validation checks against, 0.12 %
more than the margin, so the model covers them at any margin); an ellipse is replaced by
the ``ELLIPSE_EDGES``-gon circumscribing it (scaled to hold the scenario's stored polygon too), at
most 2 % of its semi-axes larger; a circle is one point-capsule of radius radius + margin. Every
radius is grown by ``CLEARANCE_EPSILON_M`` so rounding never calls a touching path clear. Each
touching (segment, capsule) pair adds ``k_o / rho_o``, rho_o the largest distance from the centroid
to the obstacle's capsules: no less than one sample point inside would add. So any crossing path
costs at least (1 + k/rho) times its length (29 times on the paper's map), and a path clear of the
capsules (which cover the inflated obstacles with at most the ellipse's 2 % and 1 mm to spare)
exactly L.

Two ways to score. :meth:`PathProblem.cost` / :meth:`PathProblem.score` evaluate a whole colony
from scratch in vectorised numpy (segments x samples, segments x capsules). The optimisers move one
waypoint per candidate, which changes two segments, so they score moves incrementally: a
:class:`Scored` keeps every source's per-segment length and penalty, and compiled (numba) kernels
score a whole cycle of moves in one call (:meth:`PathProblem.abc_cycle` for ABC's employed and
onlooker phases, :meth:`PathProblem.late_acceptance` for LAHC), computing the sampled term only
for candidates whose new length could beat the acceptance threshold and the exact term only for
those whose cheap bound (1 + E_sampled) * L still does (the others are rejected whatever their
other terms; the bounds are exact lower bounds in floating point, so the choices are the same). The kernels repeat the float operations of the numpy functions, and the tests check
that both agree.

DEFAULT_WAYPOINTS (the paper mode's count, and the least plan() uses otherwise, see
roadmap.waypoints_for), chosen by experiment (HABC, paper settings, plan() with the shortcut pass,
margin 0.2 m, 11 paper cases; excess = mean length over the exact optimum): 4 waypoints cannot
follow the paths into the U block's cavity (cases 7, 8, 10: 12, 24, 9 % excess over 10 seeds),
6 still 4-8 %; with 40 LAHC iterations per refinement 8 and 10 waypoints reach a worst case of
2.7 and 2.8 % (6 seeds of the 5 hardest cases), 12 only 5.8 %. With 10 waypoints and 300 LAHC
iterations (the defaults) the worst case mean excess is 1.2 % (case 8, 30 seeds; 0.1 % at margin 0). Nothing here prints, reads files or keeps
state beyond the per-(map, margin) obstacle cache.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import shapely

from .. import validate
from ..errors import InputError
from ..geometry import same_map
from ..scenario import Case, Obstacle, Scenario, inflation_reach_m
from .kernel import kernel as _kernel

DEFAULT_WAYPOINTS = 10
LOG_MIN_FRACTION = math.log(1e-3)  # LAHC's pull and slide moves: a log-uniform fraction in [0.001, 1]
MAX_PROBLEM_WAYPOINTS = 4 * validate.MAX_WAYPOINTS  # what a map's optimum may need (roadmap.waypoints_for:
# a long route across a city has more bends than --waypoints, validate.MAX_WAYPOINTS, lets a user ask for)
SAMPLES_PER_SEGMENT = 8
RASTER_CELL_M = 0.02
MAX_RASTER_CELLS = 2_000_000  # larger maps get coarser cells (16 MB at most)
CLEARANCE_EPSILON_M = 1e-3
ELLIPSE_EDGES = 16  # edges of the polygon that stands for an ellipse in the exact term (paper mode)
SUMS_TOLERANCE = 1e-12  # relative to the coordinates' scale: far above the last-bit rounding differences
SUMS_UNSURE = 1_000_000  # _crossing_sums: a test too close to call; PathProblem.segment_crossing uses numpy
BOX_PAD_M = 1e-6  # _crossing_sums skips capsules only this far outside their boxes (rounding is far less)
GRID_MIN_OBSTACLES = 64  # above this many obstacles the exact term looks obstacles up on a grid
GRID_MAX_SIDE = 512
GRID_MAX_CELLS = 64  # a segment whose box spans more cells scans every obstacle instead
FINE_ELLIPSE_EDGES = 48  # the same outside paper mode: within 0.2 % of the ellipse, so paths along
# the exact optimum (roadmap.py seeds them) are not taken for crossings


# --------------------------------------------------------------------------- Eq. (6) and (7)

def fitness(cost: np.ndarray) -> np.ndarray:
    """Eq. (6): 1 / (1 + f) where f >= 0, else 1 + |f| (the paper prints 1 + f; Karaboga's reference
    code has 1 + |f|, which keeps fitness above 1 for negative costs; ours are never negative)."""
    cost = np.asarray(cost, dtype=float)
    if cost.size and cost.min() >= 0.0:  # always so for path costs: skip the other branch
        return 1.0 / (1.0 + cost)
    return np.where(cost >= 0.0, 1.0 / (1.0 + np.abs(cost)), 1.0 + np.abs(cost))


def onlooker_probabilities(fit: np.ndarray) -> np.ndarray:
    """Eq. (7): P_i = fitness_i / sum_j fitness_j."""
    fit = np.asarray(fit, dtype=float)
    return fit / fit.sum()


# --------------------------------------------------------------------------- obstacle arrays

@dataclass(frozen=True)
class ObstacleArrays:
    """Every inflated obstacle as capsules (complex numbers x + iy stand for points).

    Capsule c is the segment a_c -> a_c + e_c grown by radius r_c: the edges of polygons (and of
    the polygon circumscribing an ellipse) with r = margin, a circle as one zero-length capsule
    with r = radius + margin. ``nxt[c]`` is the next vertex of the same ring (c itself for a circle).
    """

    cap_a: np.ndarray  # (C,) complex
    cap_e: np.ndarray  # (C,) complex
    cap_conj_e: np.ndarray
    cap_e2: np.ndarray  # |e|^2
    cap_r: np.ndarray  # radius
    cap_re: np.ndarray  # r * |e|
    cap_nxt: np.ndarray
    cap_weight: np.ndarray  # k / rho of the owning obstacle
    cap_box: np.ndarray  # (C, 8) x min, x max, y min, y max of each capsule (grown by its radius),
    # then the same of the union of its obstacle's capsules
    cap_end: np.ndarray  # (C,) one past the last capsule of the capsule's obstacle
    cap_grid: np.ndarray  # float64: [nx, ny, x0, y0, 1 / cell, CSR starts, first capsules] or [0]
    raster: np.ndarray  # flat (nx * ny): sum of k/d of the inflated obstacles containing each cell centre
    raster_origin: complex  # centre of cell (0, 0) minus half a cell, so truncation finds the nearest cell
    raster_ny: int
    inv_cell: float

    @cached_property
    def cap_scale(self) -> float:
        """A bound on the capsules' coordinates and edge lengths (segment_crossing's tolerance)."""
        if not len(self.cap_a):
            return 0.0
        return float(np.abs(self.cap_a).max() + np.abs(self.cap_e).max() + self.cap_r.max())


@lru_cache(maxsize=32)
def prepare_obstacles(obstacles: tuple[Obstacle, ...], margin_m: float, lower: tuple[float, float],
                      upper: tuple[float, float], cell_m: float = RASTER_CELL_M,
                      ellipse_edges: int = ELLIPSE_EDGES) -> ObstacleArrays:
    """The arrays the cost reads, built once per (obstacles, margin, bounds) and cached."""
    grow = inflation_reach_m(margin_m) + CLEARANCE_EPSILON_M  # covers Obstacle.inflated(margin_m)
    cap_a, cap_e, cap_r, cap_nxt, cap_w, cap_owner = [], [], [], [], [], []
    for index, obstacle in enumerate(obstacles):
        if obstacle.kind == "circle":
            centre = complex(*obstacle.center)
            ring = np.asarray(obstacle.geometry.exterior.coords)
            radius = max(obstacle.radius_m, float(np.max(np.abs(ring[:, 0] + 1j * ring[:, 1] - centre))))
            rings = [np.array([centre])]
            radii = [radius + grow]
        elif obstacle.kind == "ellipse":
            rings = [_ellipse_ring(obstacle, ellipse_edges)]
            radii = [grow]
        else:
            geometry = obstacle.geometry
            rings = [_ring(geometry.exterior.coords)] + [_ring(i.coords) for i in geometry.interiors]
            radii = [grow] * len(rings)
        cx, cy = obstacle.centroid
        rho = max(float(np.max(np.abs(z - complex(cx, cy)))) + r for z, r in zip(rings, radii))
        for z, r in zip(rings, radii):
            first = len(cap_a)
            cap_a.extend(z)
            cap_e.extend(np.roll(z, -1) - z)
            cap_r.extend([r] * len(z))
            cap_nxt.extend(first + (np.arange(len(z)) + 1) % len(z))
            cap_w.extend([obstacle.k / rho] * len(z))
            cap_owner.extend([index] * len(z))
    e = np.asarray(cap_e, dtype=complex)
    r = np.asarray(cap_r, dtype=float)
    raster, origin, ny, cell_m = _rasterise(obstacles, margin_m, lower, upper, cell_m)
    return ObstacleArrays(
        cap_a=np.asarray(cap_a, dtype=complex), cap_e=e, cap_conj_e=np.conj(e), cap_e2=np.abs(e) ** 2,
        cap_r=r, cap_re=r * np.abs(e), cap_nxt=np.asarray(cap_nxt, dtype=np.intp),
        cap_weight=np.asarray(cap_w, dtype=float),
        cap_box=_capsule_boxes(np.asarray(cap_a, dtype=complex), e, r, np.asarray(cap_owner, dtype=np.intp)),
        cap_end=_group_ends(np.asarray(cap_owner, dtype=np.intp)),
        cap_grid=_obstacle_grid(np.asarray(cap_a, dtype=complex), e, r, np.asarray(cap_owner, dtype=np.intp),
                                len(obstacles), lower, upper),
        raster=raster, raster_origin=origin, raster_ny=ny, inv_cell=1.0 / cell_m,
    )


def combine_obstacles(first: ObstacleArrays, second: ObstacleArrays, lower: tuple[float, float],
                      upper: tuple[float, float]) -> ObstacleArrays:
    """The arrays of ``first``'s obstacles followed by ``second``'s, both prepared with the same
    margin, bounds (``lower``, ``upper``) and cell: the same as preparing all of them at once (the
    raster is a sum over obstacles, the capsules a list grouped by obstacle; the obstacle grid is
    rebuilt, since its cells depend on the obstacle count). In-flight replanning
    (habc_mission.replan) adds a zone to a prepared map this way instead of rasterising the whole
    map again."""
    if (first.raster.shape != second.raster.shape or first.raster_origin != second.raster_origin
            or first.raster_ny != second.raster_ny or first.inv_cell != second.inv_cell):
        raise InputError("combine_obstacles: the arrays were prepared on different rasters")
    offset = len(first.cap_a)
    join = np.concatenate
    cap_a, cap_e, cap_r = join([first.cap_a, second.cap_a]), join([first.cap_e, second.cap_e]), \
        join([first.cap_r, second.cap_r])
    cap_end = join([first.cap_end, second.cap_end + offset]).astype(np.intp)
    ends, owner = np.unique(cap_end, return_inverse=True)  # ends rise with the obstacle order
    return ObstacleArrays(
        cap_a=join([first.cap_a, second.cap_a]), cap_e=join([first.cap_e, second.cap_e]),
        cap_conj_e=join([first.cap_conj_e, second.cap_conj_e]), cap_e2=join([first.cap_e2, second.cap_e2]),
        cap_r=join([first.cap_r, second.cap_r]), cap_re=join([first.cap_re, second.cap_re]),
        cap_nxt=join([first.cap_nxt, second.cap_nxt + offset]).astype(np.intp),
        cap_weight=join([first.cap_weight, second.cap_weight]),
        cap_box=np.vstack([first.cap_box.reshape(-1, 8), second.cap_box.reshape(-1, 8)]),
        cap_end=cap_end,
        cap_grid=_obstacle_grid(cap_a, cap_e, cap_r, owner.astype(np.intp), len(ends), lower, upper),
        raster=first.raster + second.raster, raster_origin=first.raster_origin,
        raster_ny=first.raster_ny, inv_cell=first.inv_cell,
    )


@lru_cache(maxsize=32)
def _scenario_arrays(scenario: Scenario, margin_m: float, ellipse_edges: int) -> ObstacleArrays:
    """prepare_obstacles for a scenario, cached by the scenario (whose hash is cached) rather than
    by its obstacles (which would hash every geometry on every plan)."""
    lower = (float(scenario.bounds_min[0]), float(scenario.bounds_min[1]))
    upper = (float(scenario.bounds_max[0]), float(scenario.bounds_max[1]))
    return prepare_obstacles(tuple(scenario.obstacles), margin_m, lower, upper, ellipse_edges=ellipse_edges)


def _capsule_boxes(a: np.ndarray, e: np.ndarray, r: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """Each capsule's box, then its obstacle's (the union of the boxes of its capsules)."""
    b = a + e
    box = np.column_stack([np.minimum(a.real, b.real) - r, np.maximum(a.real, b.real) + r,
                           np.minimum(a.imag, b.imag) - r, np.maximum(a.imag, b.imag) + r])
    if not len(a):
        return np.zeros((0, 8))
    # The capsules of an obstacle are contiguous: one reduction per obstacle, not a mask per one.
    first = np.flatnonzero(np.r_[True, np.diff(owner) != 0])
    size = np.diff(np.r_[first, len(a)])
    group = np.column_stack([np.minimum.reduceat(box[:, 0], first), np.maximum.reduceat(box[:, 1], first),
                             np.minimum.reduceat(box[:, 2], first), np.maximum.reduceat(box[:, 3], first)])
    return np.hstack([box, np.repeat(group, size, axis=0)]).reshape(len(a), 8)


def _obstacle_grid(a, e, r, owner, count: int, lower, upper) -> np.ndarray:
    """The candidate filter of the exact term on maps of more than GRID_MIN_OBSTACLES obstacles:
    a uniform grid over the bounds whose cells list the obstacles (by first capsule) whose box
    overlaps them, so a segment visits only the obstacles near it instead of all (see
    _crossing_one). Packed in one float array for the compiled kernels; [0] (no grid) on smaller
    maps, which keep the sequential scan and so their sums bit for bit."""
    if count <= GRID_MIN_OBSTACLES:
        return np.zeros(1)
    boxes = _capsule_boxes(a, e, r, owner)[:, 4:]
    first = np.flatnonzero(np.r_[True, np.diff(owner) != 0])
    side = int(min(GRID_MAX_SIDE, max(1, 2 * math.sqrt(len(first)))))
    cell = max(max(upper[0] - lower[0], upper[1] - lower[1]) / side, 1e-9)
    nx = int(math.ceil((upper[0] - lower[0]) / cell)) + 1
    ny = int(math.ceil((upper[1] - lower[1]) / cell)) + 1
    header = np.array([nx, ny, lower[0], lower[1], 1.0 / cell])
    start, items = _grid_lists(boxes[first], first.astype(np.intp), header)
    return np.concatenate([header, start.astype(float), items.astype(float)])


@_kernel(inline=True)
def _grid_cells(x0, x1, y0, y1, grid):
    """The cell range (i0, i1, j0, j1) of a box on the packed grid, clamped into it."""
    nx, ny, inv = int(grid[0]), int(grid[1]), grid[4]
    i0 = min(max(int(math.floor((x0 - grid[2]) * inv)), 0), nx - 1)
    i1 = min(max(int(math.floor((x1 - grid[2]) * inv)), 0), nx - 1)
    j0 = min(max(int(math.floor((y0 - grid[3]) * inv)), 0), ny - 1)
    j1 = min(max(int(math.floor((y1 - grid[3]) * inv)), 0), ny - 1)
    return i0, i1, j0, j1


@_kernel
def _grid_lists(boxes, first, header):
    """CSR lists of the obstacles (first capsule) per cell, in obstacle order."""
    nx, ny = int(header[0]), int(header[1])
    counts = np.zeros(nx * ny + 1, np.intp)
    for g in range(boxes.shape[0]):
        i0, i1, j0, j1 = _grid_cells(boxes[g, 0], boxes[g, 1], boxes[g, 2], boxes[g, 3], header)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                counts[i * ny + j + 1] += 1
    start = np.cumsum(counts)
    items = np.empty(start[-1], np.intp)
    fill = start[:-1].copy()
    for g in range(boxes.shape[0]):
        i0, i1, j0, j1 = _grid_cells(boxes[g, 0], boxes[g, 1], boxes[g, 2], boxes[g, 3], header)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                items[fill[i * ny + j]] = first[g]
                fill[i * ny + j] += 1
    return start, items


def _group_ends(owner: np.ndarray) -> np.ndarray:
    """For each capsule, one past the last capsule of the same obstacle (capsules are grouped)."""
    ends = np.append(np.flatnonzero(np.diff(owner)) + 1, len(owner)).astype(np.intp)
    return ends[np.searchsorted(ends, np.arange(len(owner)), side="right")]


def _ring(coords) -> np.ndarray:
    pts = np.asarray(coords)
    z = pts[:, 0] + 1j * pts[:, 1]
    return z[:-1] if z[0] == z[-1] else z


def _ellipse_ring(obstacle: Obstacle, edges: int) -> np.ndarray:
    """The ``edges``-gon circumscribing the ellipse, scaled to hold the scenario's stored polygon too."""
    a, b = obstacle.semi_axes_m
    angle = math.radians(obstacle.angle_deg)
    turn = complex(math.cos(angle), math.sin(angle))
    centre = complex(*obstacle.center)
    stored = _ring(obstacle.geometry.exterior.coords)
    local = (stored - centre) * turn.conjugate()
    scale = max(1.0, float(np.max(np.hypot(local.real / a, local.imag / b))))
    t = 2.0 * math.pi * (np.arange(edges) + 0.5) / edges  # edges tangent at the tips
    grow = scale / math.cos(math.pi / edges)
    return centre + turn * (grow * a * np.cos(t) + 1j * grow * b * np.sin(t))


def _rasterise(obstacles, margin_m, lower, upper, cell_m):
    """Sum of k/d per cell over the obstacles containing the cell centre when inflated by the margin
    less half a cell diagonal, so that a point clear of the inflated obstacle never reads a marked
    cell (the exact term, not the raster, is what guarantees clearance). Each obstacle is visited
    over its own bounding box only."""
    area = (upper[0] - lower[0]) * (upper[1] - lower[1])
    cell_m = max(cell_m, math.sqrt(area / MAX_RASTER_CELLS))
    pad = 2 * cell_m
    x0, y0 = lower[0] - pad, lower[1] - pad
    nx = int(math.ceil((upper[0] + pad - x0) / cell_m)) + 1
    ny = int(math.ceil((upper[1] + pad - y0) / cell_m)) + 1
    grid = np.zeros((nx, ny), dtype=float)
    shrink = cell_m / math.sqrt(2.0)  # half a cell diagonal: a clear point never reads a marked cell
    for obstacle in obstacles:
        inflated = obstacle.geometry.buffer(margin_m - shrink, quad_segs=16)
        if inflated.is_empty:
            continue
        bx0, by0, bx1, by1 = inflated.bounds
        i0 = max(0, int(math.floor((bx0 - x0) / cell_m)))
        i1 = min(nx, int(math.ceil((bx1 - x0) / cell_m)) + 1)
        j0 = max(0, int(math.floor((by0 - y0) / cell_m)))
        j1 = min(ny, int(math.ceil((by1 - y0) / cell_m)) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        gx, gy = np.meshgrid(x0 + cell_m * np.arange(i0, i1), y0 + cell_m * np.arange(j0, j1), indexing="ij")
        inside = shapely.contains_xy(inflated, gx, gy)
        cx, cy = obstacle.centroid
        d = np.maximum(np.hypot(gx - cx, gy - cy), cell_m)
        grid[i0:i1, j0:j1] += np.where(inside, obstacle.k / d, 0.0)
    origin = complex(x0 - 0.5 * cell_m, y0 - 0.5 * cell_m)
    return grid.ravel(), origin, ny, cell_m


# --------------------------------------------------------------------------- scored colonies

@dataclass
class Scored:
    """Food sources with their per-segment terms (mutable; the optimisers update it in place).

    ``z`` holds the paths as complex points (m, waypoints + 2); ``x`` is a float view of the
    intermediate waypoints (m, dimension), the decision vectors of Eq. (3).
    """

    z: np.ndarray
    seg_length: np.ndarray  # (m, segments)
    seg_penalty: np.ndarray  # (m, segments): sampled + exact
    length: np.ndarray  # (m,)
    penalty: np.ndarray  # (m,) E
    cost: np.ndarray  # (m,) (1 + E) * L

    @property
    def x(self) -> np.ndarray:
        return self.z[:, 1:-1].view(np.float64)

    def take(self, rows) -> "Scored":
        """A copy of some rows (``rows`` a list or an index array: numpy's indexing copies)."""
        return Scored(self.z[rows], self.seg_length[rows], self.seg_penalty[rows], self.length[rows],
                      self.penalty[rows], self.cost[rows])

    def row(self, r: int) -> "Scored":
        """Row ``r`` as a one-row view (no copy): what changes in it changes here."""
        rows = slice(r, r + 1)
        return Scored(self.z[rows], self.seg_length[rows], self.seg_penalty[rows], self.length[rows],
                      self.penalty[rows], self.cost[rows])

    def put(self, rows, other: "Scored") -> None:
        """Overwrite some rows with ``other``'s rows (in order)."""
        self.z[rows] = other.z
        self.seg_length[rows] = other.seg_length
        self.seg_penalty[rows] = other.seg_penalty
        self.length[rows] = other.length
        self.penalty[rows] = other.penalty
        self.cost[rows] = other.cost


# --------------------------------------------------------------------------- compiled move scoring

@_kernel(inline=True)
def _sampled_one(a, b, raster, origin, inv_cell, ny, t):
    """Sampled Eq. (2) term of one segment a -> b: the same float operations as
    PathProblem.segment_length_sampled, so both read the same cells."""
    base = (a - origin) * inv_cell
    step = (b - a) * inv_cell
    last = raster.shape[0] - 1
    total = 0.0
    for s in range(t.shape[0]):
        cell = base + step * t[s]
        flat = int(cell.real) * ny + int(cell.imag)
        total += raster[min(max(flat, 0), last)]
    return total


@_kernel
def _crossing_one(p, q, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """Exact term of one segment p -> q (the tests of PathProblem.segment_crossing). With a grid
    (more than GRID_MIN_OBSTACLES obstacles), only the obstacles listed in the cells of the
    segment's box, each once: in the first cell of its box's overlap with the segment's."""
    x0, x1 = min(p.real, q.real), max(p.real, q.real)
    y0, y1 = min(p.imag, q.imag), max(p.imag, q.imag)
    if cap_grid[0] > 0:
        i0, i1, j0, j1 = _grid_cells(x0, x1, y0, y1, cap_grid)
        if (i1 - i0 + 1) * (j1 - j0 + 1) <= GRID_MAX_CELLS:
            ny = int(cap_grid[1])
            base = 5 + int(cap_grid[0]) * ny + 1  # the items follow the header and the starts
            total = 0.0
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    cell = i * ny + j
                    for k in range(int(cap_grid[5 + cell]), int(cap_grid[6 + cell])):
                        g = int(cap_grid[base + k])
                        gi0, _, gj0, _ = _grid_cells(cap_box[g, 4], cap_box[g, 5], cap_box[g, 6], cap_box[g, 7],
                                                     cap_grid)
                        if max(i0, gi0) != i or max(j0, gj0) != j:
                            continue  # counted in another cell of the overlap
                        total += _capsules_crossing(p, q, g, cap_end[g], cap_a, cap_conj_e, cap_e2, cap_r,
                                                    cap_re, cap_nxt, cap_weight, cap_box, cap_end)
            return total
    return _capsules_crossing(p, q, 0, cap_a.shape[0], cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt,
                              cap_weight, cap_box, cap_end)


@_kernel(inline=True)
def _capsules_crossing(p, q, first, last, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box,
                       cap_end):
    """The exact term of p -> q over capsules first..last - 1 (whole obstacles), in order."""
    d = q - p
    dc = d.conjugate()
    length = abs(d)
    length2 = length * length
    total = 0.0
    x0, x1 = min(p.real, q.real), max(p.real, q.real)
    y0, y1 = min(p.imag, q.imag), max(p.imag, q.imag)
    c = first
    while c < last:
        if x1 < cap_box[c, 4] or x0 > cap_box[c, 5] or y1 < cap_box[c, 6] or y0 > cap_box[c, 7]:
            c = cap_end[c]  # apart from the whole obstacle: none of its capsules is hit
            continue
        if x1 < cap_box[c, 0] or x0 > cap_box[c, 1] or y1 < cap_box[c, 2] or y0 > cap_box[c, 3]:
            c += 1
            continue  # the boxes are apart: no hit
        r = cap_r[c]
        wp = p - cap_a[c]
        wq = q - cap_a[c]
        hit = abs(wp) < r or abs(wq) < r
        ep = wp * cap_conj_e[c]
        eq = wq * cap_conj_e[c]
        if not hit:
            hit = ((ep.real > 0.0 and ep.real < cap_e2[c] and abs(ep.imag) < cap_re[c])
                   or (eq.real > 0.0 and eq.real < cap_e2[c] and abs(eq.imag) < cap_re[c]))
        if not hit:
            x = wp * dc
            hit = x.real < 0.0 and x.real > -length2 and abs(x.imag) < r * length
            if not hit:
                x_next = (p - cap_a[cap_nxt[c]]) * dc
                hit = x.imag * x_next.imag < 0.0 and ep.imag * eq.imag < 0.0
        if hit:
            total += cap_weight[c]
        c += 1
    return total


@_kernel
def _crossing_many(p, q, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """_crossing_one over arrays of segments (the from-scratch score on maps with a grid)."""
    out = np.empty(p.shape[0])
    for k in range(p.shape[0]):
        out[k] = _crossing_one(p[k], q[k], cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight,
                               cap_box, cap_end, cap_grid)
    return out


@_kernel
def _score_kernel(z, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight,
                  cap_box, cap_end, cap_grid):
    """Paths z (m, points) scored from scratch with the compiled moves' own terms (_sampled_one,
    _crossing_one, sums in segment order): (seg_length, seg_penalty, length, penalty, cost)."""
    m, segments = z.shape[0], z.shape[1] - 1
    seg_length = np.empty((m, segments))
    seg_penalty = np.empty((m, segments))
    length = np.zeros(m)
    penalty = np.zeros(m)
    for r in range(m):
        for k in range(segments):
            a, b = z[r, k], z[r, k + 1]
            seg_length[r, k] = abs(b - a)
            seg_penalty[r, k] = (_sampled_one(a, b, raster, origin, inv_cell, ny, t)
                                 + _crossing_one(a, b, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt,
                                                 cap_weight, cap_box, cap_end, cap_grid))
            length[r] += seg_length[r, k]
            penalty[r] += seg_penalty[r, k]
    return seg_length, seg_penalty, length, penalty, (1.0 + penalty) * length


@_kernel(inline=True)
def _below(lhs, rhs, tolerance):
    """lhs < rhs: 1 true, 0 false, -1 too close to tell (within ``tolerance``)."""
    if lhs < rhs - tolerance:
        return 1
    if lhs > rhs + tolerance:
        return 0
    return -1


@_kernel(inline=True)
def _all3(a, b, c):
    """Three-valued and of _below's answers."""
    if a == 0 or b == 0 or c == 0:
        return 0
    if a == 1 and b == 1 and c == 1:
        return 1
    return -1


@_kernel(inline=True)
def _opposite(f, g, tolerance):
    """f * g < 0 as _below answers it: signs told apart only beyond ``tolerance``."""
    if abs(f) <= tolerance or abs(g) <= tolerance:
        return -1
    return 1 if (f < 0.0) != (g < 0.0) else 0


@_kernel
def _crossing_sums(p, q, seg_len, tol_m, tol_m2, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight,
                   cap_box, cap_end):
    """PathProblem.segment_crossing's tests, capsule by capsule in order, for maps without a grid:
    (per segment the sum of the weights it touches, the most capsules one segment touches, or
    SUMS_UNSURE when a test came out within ``tol_m`` (a distance) or ``tol_m2`` (a product of
    two) of its threshold: compiled complex products may round differently from numpy's in the
    last bit, so only answers clear of that are taken). ``seg_len`` are numpy's segment lengths.
    The obstacles and capsules whose boxes, grown by BOX_PAD_M, are apart from the segment's are
    skipped: that far apart no rounding makes a test true."""
    out = np.zeros(p.shape[0])
    most = 0
    for k in range(p.shape[0]):
        a, b = p[k], q[k]
        dc = (b - a).conjugate()
        length = seg_len[k]
        x0, x1 = min(a.real, b.real) - BOX_PAD_M, max(a.real, b.real) + BOX_PAD_M
        y0, y1 = min(a.imag, b.imag) - BOX_PAD_M, max(a.imag, b.imag) + BOX_PAD_M
        hits = 0
        c = 0
        while c < cap_a.shape[0]:
            if x1 < cap_box[c, 4] or x0 > cap_box[c, 5] or y1 < cap_box[c, 6] or y0 > cap_box[c, 7]:
                c = cap_end[c]
                continue
            if x1 < cap_box[c, 0] or x0 > cap_box[c, 1] or y1 < cap_box[c, 2] or y0 > cap_box[c, 3]:
                c += 1
                continue
            wp = a - cap_a[c]
            wq = b - cap_a[c]
            ep = wp * cap_conj_e[c]
            eq = wq * cap_conj_e[c]
            x = wp * dc
            x_next = (a - cap_a[cap_nxt[c]]) * dc
            r = cap_r[c]
            edge = cap_e2[c] > 0.0  # else a circle's point capsule: ep, eq are exactly 0 here and in numpy
            tests = (_below(abs(wp), r, tol_m), _below(abs(wq), r, tol_m),
                     _all3(_below(0.0, ep.real, tol_m2), _below(ep.real, cap_e2[c], tol_m2),
                           _below(abs(ep.imag), cap_re[c], tol_m2)) if edge else 0,
                     _all3(_below(0.0, eq.real, tol_m2), _below(eq.real, cap_e2[c], tol_m2),
                           _below(abs(eq.imag), cap_re[c], tol_m2)) if edge else 0,
                     _all3(_below(x.real, 0.0, tol_m2), _below(-(length * length), x.real, tol_m2),
                           _below(abs(x.imag), r * length, tol_m2)) if length > 0.0 else 0,
                     _all3(_opposite(x.imag, x_next.imag, tol_m2), _opposite(ep.imag, eq.imag, tol_m2), 1)
                     if length > 0.0 and edge else 0)  # a point: x and x_next are exactly 0 here and in numpy
            hit = 0
            for answer in tests:
                if answer == 1:
                    hit = 1
                    break
                if answer == -1:
                    hit = -1
            if hit == -1:
                return out, SUMS_UNSURE
            if hit:
                out[k] += cap_weight[c]
                hits += 1
            c += 1
        most = max(most, hits)
    return out, most


@_kernel(inline=True)
def _move_floor(z, seg_length, seg_penalty, length, penalty, r, w, b):
    """_move_one's lower bound of the cost of source r with waypoint w moved to b (the same float
    operations, so the same number)."""
    l1 = abs(b - z[r, w])
    l2 = abs(z[r, w + 2] - b)
    total_l = length[r] + ((l1 - seg_length[r, w]) + (l2 - seg_length[r, w + 1]))
    pen_floor = penalty[r] + ((0.0 - seg_penalty[r, w]) + (0.0 - seg_penalty[r, w + 1]))
    return (1.0 + pen_floor) * total_l


@_kernel(inline=True)
def _move_one(z, seg_length, seg_penalty, length, penalty, r, w, b, bound, pen_bound, raster, origin,
              inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """Source r with waypoint w moved to b: (cost, length, penalty, l1, l2, p1, p2). Lazily: the
    sampled term only if the new length (with the penalty of the other segments) could beat
    ``bound`` or a penalty could be <= ``pen_bound``, the exact term only if the cheap bound beats
    ``bound`` or the sampled penalty is <= ``pen_bound`` (else cost and penalty are lower bounds)."""
    a = z[r, w]
    e = z[r, w + 2]
    l1 = abs(b - a)
    l2 = abs(e - b)
    total_l = length[r] + ((l1 - seg_length[r, w]) + (l2 - seg_length[r, w + 1]))
    # The sampled terms are >= 0 and float sums and products are monotone, so these bound the
    # penalty and cost computed below from below, bit for bit: a move they reject is rejected anyway.
    pen_floor = penalty[r] + ((0.0 - seg_penalty[r, w]) + (0.0 - seg_penalty[r, w + 1]))
    floor = (1.0 + pen_floor) * total_l  # = _move_floor
    if floor >= bound and pen_floor > pen_bound:
        return floor, total_l, pen_floor, l1, l2, 0.0, 0.0
    s1 = _sampled_one(a, b, raster, origin, inv_cell, ny, t)
    s2 = _sampled_one(b, e, raster, origin, inv_cell, ny, t)
    pen = penalty[r] + ((s1 - seg_penalty[r, w]) + (s2 - seg_penalty[r, w + 1]))
    cost = (1.0 + pen) * total_l
    if cost < bound or pen <= pen_bound:
        x1 = _crossing_one(a, b, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
        if x1 > 0.0:  # the first segment crosses: the second's term (>= 0) only adds, so this
            # bounds the result from below as the floor does, and may already reject the move
            pen_floor = pen + x1
            floor = (1.0 + pen_floor) * total_l
            if floor >= bound and pen_floor > pen_bound:
                return floor, total_l, pen_floor, l1, l2, 0.0, 0.0
        x2 = _crossing_one(b, e, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
        s1 += x1
        s2 += x2
        pen += x1 + x2
        cost = (1.0 + pen) * total_l
    return cost, total_l, pen, l1, l2, s1, s2


@_kernel
def _greedy_kernel(z, seg_length, seg_penalty, length, penalty, cost, rows, dims, partners, phi,
                   trials, feasibility_first, lo, hi, raster, origin, inv_cell, ny, t, cap_a,
                   cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """ABC search with greedy selection (abc.py, Eq. 5 / 8), bee after bee in the given order, in
    place: bee c moves coordinate dims[c] of source rows[c] by phi[c] times its difference to source
    partners[c], keeps the move if it costs less (``feasibility_first``: if its penalty E is lower,
    or equal with a shorter path; Deb's rules), and counts a trial otherwise."""
    improved = 0
    for c in range(rows.shape[0]):
        r = rows[c]
        w = dims[c] >> 1
        here = z[r, w + 1]
        there = z[partners[c], w + 1]
        if dims[c] & 1:
            y = min(max(here.imag + phi[c] * (here.imag - there.imag), lo.imag), hi.imag)
            moved = complex(here.real, y)
        else:
            x = min(max(here.real + phi[c] * (here.real - there.real), lo.real), hi.real)
            moved = complex(x, here.imag)
        if feasibility_first:
            bound, pen_bound = -np.inf, penalty[r]
        else:
            bound, pen_bound = cost[r], -1.0
        new_cost, total_l, pen, l1, l2, s1, s2 = _move_one(
            z, seg_length, seg_penalty, length, penalty, r, w, moved, bound, pen_bound, raster, origin,
            inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
        if feasibility_first:
            better = pen < penalty[r] or (pen == penalty[r] and total_l < length[r])
        else:
            better = new_cost < cost[r]
        if better:
            z[r, w + 1] = moved
            length[r], penalty[r], cost[r] = total_l, pen, new_cost
            seg_length[r, w], seg_length[r, w + 1] = l1, l2
            seg_penalty[r, w], seg_penalty[r, w + 1] = s1, s2
            trials[r] = 0
            improved += 1
        else:
            trials[r] += 1
    return improved


@_kernel
def _spread_kernel(start, goal, u, used, normal, lo, hi):
    """PathProblem.spread_colony from its draws: ``u`` (paths, vias, 2) uniforms for the via points,
    ``used`` via points per path, ``normal`` (paths, waypoints, 2) for the jitter. The float
    operations are those the numpy version did (a leg's length as sqrt(dx dx + dy dy), lengths
    summed in order), so the paths are the same to the bit."""
    count, vias, waypoints = u.shape[0], u.shape[1], normal.shape[1]
    out = np.empty((count, waypoints, 2))
    corners = np.empty((vias + 2, 2))
    legs = np.empty(vias + 1)
    along = np.empty(vias + 2)
    for r in range(count):
        corners[0] = start
        corners[vias + 1] = goal
        for k in range(vias):  # unused via points collapse onto the goal (zero-length legs)
            for c in range(2):
                corners[k + 1, c] = lo[c] + u[r, k, c] * (hi[c] - lo[c]) if k < used[r] else goal[c]
        along[0] = 0.0
        for k in range(vias + 1):
            dx, dy = corners[k + 1, 0] - corners[k, 0], corners[k + 1, 1] - corners[k, 1]
            legs[k] = np.sqrt(dx * dx + dy * dy)
            along[k + 1] = along[k] + legs[k]
        for i in range(waypoints):
            s = ((i + 1) / (waypoints + 1)) * along[vias + 1]
            leg = 0
            for k in range(1, vias + 2):
                leg += s >= along[k]
            leg = min(leg, vias)
            f = (s - along[leg]) / max(legs[leg], 1e-12)
            for c in range(2):
                point = corners[leg, c] + f * (corners[leg + 1, c] - corners[leg, c])
                point = point + (0.01 * (hi[c] - lo[c])) * normal[r, i, c]
                out[r, i, c] = min(max(point, lo[c]), hi[c])
    return out


@_kernel
def _pairwise_sum(a):
    """numpy's sum of a contiguous float64 vector, bit for bit (its pairwise summation: eight
    partial sums over blocks of up to 128, halves above), so the compiled cycle reproduces the
    onlooker probabilities numpy computes."""
    n = a.shape[0]
    if n < 8:
        total = 0.0
        for i in range(n):
            total += a[i]
        return total
    if n <= 128:
        r = a[:8].copy()
        i = 8
        while i < n - (n % 8):
            for j in range(8):
                r[j] += a[i + j]
            i += 8
        total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        while i < n:
            total += a[i]
            i += 1
        return total
    half = n // 2
    half -= half % 8
    return _pairwise_sum(a[:half]) + _pairwise_sum(a[half:])


@_kernel
def _sampled_many(p, q, raster, origin, inv_cell, ny, t):
    """The sampled term of PathProblem.segment_length_sampled_numpy, compiled: the same cells (the
    float operations of _sampled_one: products by reals, which round as numpy's), each segment's
    samples summed as numpy sums a row (_pairwise_sum)."""
    sampled = np.empty(p.shape[0])
    values = np.empty(t.shape[0])
    last = raster.shape[0] - 1
    for k in range(p.shape[0]):
        d = q[k] - p[k]
        base = (p[k] - origin) * inv_cell
        step = d * inv_cell
        for s in range(t.shape[0]):
            cell = base + step * t[s]
            values[s] = raster[min(max(int(cell.real) * ny + int(cell.imag), 0), last)]
        sampled[k] = _pairwise_sum(values)
    return sampled


@_kernel
def _bee_phase(u, rows, dimension, z, seg_length, seg_penalty, length, penalty, cost, trials,
               feasibility_first, lo, hi, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2,
               cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """One ABC search phase (abc.py) for the bees visiting sources ``rows`` in order: a random
    dimension, a random partner k != i and phi ~ U(-1, 1) each, from the uniforms ``u`` (3, bees)."""
    sn = cost.shape[0]
    m = rows.shape[0]
    dims = np.empty(m, np.intp)
    partners = np.empty(m, np.intp)
    phi = np.empty(m)
    for c in range(m):
        dims[c] = np.intp(u[0, c] * dimension)
        partners[c] = (np.intp(u[1, c] * (sn - 1)) + rows[c] + 1) % sn
        phi[c] = 2.0 * u[2, c] - 1.0
    _greedy_kernel(z, seg_length, seg_penalty, length, penalty, cost, rows, dims, partners, phi, trials,
                   feasibility_first, lo, hi, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2,
                   cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)


@_kernel
def _abc_cycle_kernel(u, dimension, z, seg_length, seg_penalty, length, penalty, cost, trials,
                      feasibility_first, keep_best, lo, hi, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e,
                      cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """The employed and onlooker phases of one ABC cycle (abc.py) with the 7 x sources uniforms
    ``u``, used in the order the phases drew them (3 x sn, sn, 3 x sn); returns (cheapest source,
    source with most trials, the cheapest excepted with ``keep_best``; the first of equals)."""
    sn = cost.shape[0]
    _bee_phase(u[:3 * sn].reshape((3, sn)), np.arange(sn), dimension, z, seg_length, seg_penalty, length, penalty, cost, trials,
               feasibility_first, lo, hi, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2,
               cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
    fit = np.empty(sn)  # Eq. (6), as fitness()
    for i in range(sn):
        fit[i] = 1.0 / (1.0 + cost[i]) if cost[i] >= 0.0 else 1.0 + abs(cost[i])
    cumulative = np.cumsum(fit / _pairwise_sum(fit))  # Eq. (7)
    draw = u[3 * sn:4 * sn] * cumulative[-1]
    rows = np.minimum(np.searchsorted(cumulative, draw), sn - 1)  # Eq. (8), roulette
    _bee_phase(u[4 * sn:].reshape((3, sn)), rows, dimension, z, seg_length, seg_penalty, length, penalty, cost, trials,
               feasibility_first, lo, hi, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2,
               cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
    cheapest = np.argmin(cost)
    if not keep_best or sn < 2:
        return cheapest, np.argmax(trials)
    most, top = -1, -1
    for i in range(sn):
        if i != cheapest and trials[i] > top:
            most, top = i, trials[i]
    return cheapest, most


@_kernel
def _abc_cycles_kernel(rng, refine_share, limit, scout_vias, ends, box, best_x, best_cost, history, dimension, z,
                       seg_length, seg_penalty, length, penalty, cost, trials, feasibility_first, keep_best, lo, hi,
                       raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight,
                       cap_box, cap_end, cap_grid):
    """ABC cycles (_abc_cycle_kernel, each with its 7 x sources uniforms drawn from the Generator
    ``rng`` itself, the very numbers rng.random would give) until one needs Python, at most
    history.shape[0]: a cycle whose source with most trials exceeds ``limit`` (the scout's) or, when
    ``refine_share`` >= 0 (HABC), whose next uniform is below it (an LAHC refinement). With
    ``scout_vias`` > 0 the scout is done here instead (_scout: a spread source through up to that
    many via points, ``ends`` the start and goal, ``box`` the bounds, scored as _score_kernel
    does) and the cycles go on. Keeps the best source ever seen in ``best_x`` (complex waypoints)
    and writes the best cost after each cycle that needed nothing into ``history``; returns
    (cycles run, best cost, source with most trials of the last, 1 if it needs the scout, 1 if
    the refinement, scouts done here)."""
    sn = cost.shape[0]
    most = 0
    scouts = 0
    for c in range(history.shape[0]):
        u = rng.random(7 * sn)
        cheapest, most = _abc_cycle_kernel(u, dimension, z, seg_length, seg_penalty, length, penalty, cost, trials,
                                           feasibility_first, keep_best, lo, hi, raster, origin, inv_cell, ny, t,
                                           cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box,
                                           cap_end, cap_grid)
        if cost[cheapest] < best_cost:
            best_cost = cost[cheapest]
            best_x[:] = z[cheapest, 1:-1]
        if trials[most] > limit:
            if scout_vias == 0:
                return c + 1, best_cost, most, 1, 0, scouts
            _scout(rng, most, scout_vias, ends, box, z, seg_length, seg_penalty, length, penalty, cost, raster,
                   origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box,
                   cap_end, cap_grid)
            trials[most] = 0
            scouts += 1
            if cost[most] < best_cost:  # only the new source can beat the best ever seen
                best_cost = cost[most]
                best_x[:] = z[most, 1:-1]
        if refine_share >= 0.0 and rng.random() < refine_share:
            return c + 1, best_cost, most, 0, 1, scouts
        history[c] = best_cost
    return history.shape[0], best_cost, most, 0, 0, scouts


@_kernel
def _scout(rng, s, vias, ends, box, z, seg_length, seg_penalty, length, penalty, cost, raster, origin, inv_cell, ny,
           t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """Source ``s`` replaced by a new spread source (PathProblem.spread_colony's draws, in its
    order, from ``rng``) and scored (_score_kernel), in place."""
    waypoints = z.shape[1] - 2
    u = np.empty((1, vias, 2))
    for k in range(vias):
        for c in range(2):
            u[0, k, c] = rng.random()
    used = np.ones(1, np.intp)
    if vias > 1:
        used[0] = 1 + np.intp(rng.random() * vias)
    normal = np.empty((1, waypoints, 2))
    for k in range(waypoints):
        for c in range(2):
            normal[0, k, c] = rng.standard_normal()
    fresh = _spread_kernel(ends[0], ends[1], u, used, normal, box[0], box[1])
    for k in range(waypoints):
        z[s, k + 1] = complex(fresh[0, k, 0], fresh[0, k, 1])
    scored = _score_kernel(z[s:s + 1], raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re,
                           cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
    seg_length[s], seg_penalty[s] = scored[0][0], scored[1][0]
    length[s], penalty[s], cost[s] = scored[2][0], scored[3][0], scored[4][0]


@_kernel(inline=True)
def _lahc_neighbour(z, w, pull, kind, fraction, step, lo, hi):
    """Waypoint w of the one-row path z moved as lahc.py says: with ``pull`` a log-uniform
    ``fraction`` of the way to the midpoint of its neighbours (``kind`` < 0.5) or to the previous
    (< 0.75) or the next point, else by the Gaussian ``step``; clipped into the bounds."""
    here = z[0, w + 1]
    if not pull:
        moved = here + step
    elif kind < 0.5:
        moved = here + fraction * (0.5 * (z[0, w] + z[0, w + 2]) - here)
    elif kind < 0.75:
        moved = here + fraction * (z[0, w] - here)
    else:
        moved = here + fraction * (z[0, w + 2] - here)
    return complex(min(max(moved.real, lo.real), hi.real), min(max(moved.imag, lo.imag), hi.imag))


@_kernel
def _lahc_iteration(z, seg_length, seg_penalty, length, penalty, cost, history, iteration, moved_at, waypoint_of,
                    floors, order, best_z, best_seg_length, best_seg_penalty, best_length, best_penalty, best_costs,
                    best_cost, since, raster,
                    origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box,
                    cap_end, cap_grid):
    """One iteration of Algorithm 1 on the one-row path z, in place, its neighbours (waypoint
    ``waypoint_of[b]`` moved to ``moved_at[b]``) already drawn: the cheapest neighbour is
    accepted if it costs no more than f_v or f(X); X* (``best_*``: points, per-segment terms,
    length, penalty, cost) is kept. Returns (best cost, iterations since X* last improved)."""
    v = iteration % history.shape[0]
    threshold = max(history[v], cost[0])
    bound = np.nextafter(threshold, np.inf)
    neighbours = moved_at.shape[0]
    # Every neighbour's cheap lower bound first (its new length with the other segments'
    # penalty, as _move_one computes it), then the full scores in increasing order of it:
    # once a bound reaches the cheapest score found, no later neighbour can win, so a clear
    # path scores about one neighbour in full instead of every one cheaper than those before
    # it. The choice is the one of scoring them in order: the cheapest, the first of equals.
    for b in range(neighbours):
        floors[b] = _move_floor(z, seg_length, seg_penalty, length, penalty, 0, waypoint_of[b], moved_at[b])
        k = b  # insertion sort of the indices by bound, equal bounds in index order
        while k > 0 and floors[order[k - 1]] > floors[b]:
            order[k] = order[k - 1]
            k -= 1
        order[k] = b
    chosen_b = neighbours  # none yet
    chosen_cost = bound
    chosen = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(neighbours):
        b = order[k]
        if floors[b] > chosen_cost or floors[b] >= bound:
            break
        if floors[b] == chosen_cost and b > chosen_b:
            continue  # at best equal, and later in order
        if chosen_b == neighbours:
            limit = bound
        elif b > chosen_b:
            limit = chosen_cost
        else:  # an earlier neighbour wins a tie
            limit = min(bound, np.nextafter(chosen_cost, np.inf))
        c, total_l, pen, l1, l2, s1, s2 = _move_one(
            z, seg_length, seg_penalty, length, penalty, 0, waypoint_of[b], moved_at[b], limit, -1.0, raster,
            origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end,
            cap_grid)
        if c < limit:
            chosen_cost = c
            chosen_b = b
            chosen = (total_l, pen, l1, l2, s1, s2)
    if chosen_b < neighbours:  # chosen_cost <= threshold
        w = waypoint_of[chosen_b]
        z[0, w + 1] = moved_at[chosen_b]
        length[0], penalty[0] = chosen[0], chosen[1]
        seg_length[0, w], seg_length[0, w + 1] = chosen[2], chosen[3]
        seg_penalty[0, w], seg_penalty[0, w + 1] = chosen[4], chosen[5]
        cost[0] = chosen_cost
        if chosen_cost < best_cost:
            best_cost = chosen_cost
            best_z[:] = z[0]
            best_seg_length[:] = seg_length[0]
            best_seg_penalty[:] = seg_penalty[0]
            best_length[0], best_penalty[0], best_costs[0] = length[0], penalty[0], chosen_cost
            since = -1
    history[v] = cost[0]
    return best_cost, since + 1


@_kernel(inline=True)
def _lahc_scratch(neighbours):
    """The per-iteration scratch of the LAHC kernels (_lahc_iteration's arguments): each
    neighbour's cost floor, moved point and waypoint, and the order of the floors."""
    return (np.empty(neighbours), np.empty(neighbours, np.complex128), np.empty(neighbours, np.intp),
            np.empty(neighbours, np.intp))


@_kernel
def _lahc_kernel(z, seg_length, seg_penalty, length, penalty, cost, history, iteration, u, pull_share,
                 fraction, scale, normal, lo, hi, best_z, best_seg_length, best_seg_penalty, best_length,
                 best_penalty, best_costs, best_cost,
                 patience, since, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt,
                 cap_weight, cap_box, cap_end, cap_grid):
    """Late acceptance hill climbing (lahc.py, Algorithm 1) on the one-row path z, in place, for
    u.shape[1] iterations of u.shape[2] neighbours each, or until ``patience`` iterations in a row
    have not improved X* (``since`` of them before this call); returns (best_cost, iteration,
    iterations run, iterations since X* last improved). Neighbour (i, b) moves
    waypoint int(u[0, i, b] * waypoints); with probability ``pull_share`` (u[1]) a pull or slide
    (u[2]) by ``fraction``, else a step of ``scale`` times the Gaussian pair ``normal[:, i, b]``."""
    waypoints = z.shape[1] - 2
    neighbours = u.shape[2]
    floors, moved_at, waypoint_of, order = _lahc_scratch(neighbours)
    done = 0
    for i in range(u.shape[1]):
        if since >= patience:
            break
        for b in range(neighbours):
            waypoint_of[b] = np.intp(u[0, i, b] * waypoints)
            moved_at[b] = _lahc_neighbour(z, waypoint_of[b], u[1, i, b] < pull_share, u[2, i, b], fraction[i, b],
                                          complex(scale[i, b] * normal[0, i, b], scale[i, b] * normal[1, i, b]),
                                          lo, hi)
        best_cost, since = _lahc_iteration(
            z, seg_length, seg_penalty, length, penalty, cost, history, iteration, moved_at, waypoint_of, floors,
            order, best_z, best_seg_length, best_seg_penalty, best_length, best_penalty, best_costs, best_cost, since,
            raster, origin, inv_cell,
            ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
        iteration += 1
        done += 1
    return best_cost, iteration, done, since


@_kernel
def _lahc_drawing_kernel(rng, iterations, neighbours, pull_share, log_step_min, log_step_max, z, seg_length,
                         seg_penalty, length, penalty, cost, history, iteration, lo, hi, best_z, best_seg_length,
                         best_seg_penalty, best_length, best_penalty, best_costs, best_cost, patience, since, raster,
                         origin, inv_cell, ny, t,
                         cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid):
    """_lahc_kernel with each move drawn here from the Generator ``rng`` when it is made, and only
    the numbers it uses: the waypoint and the kind, then a pull's direction and log-uniform
    fraction, or a step's log-uniform scale (``log_step_min``..``log_step_max``) and its Gaussian
    pair; nothing is drawn for the iterations a stop by ``patience`` leaves out."""
    waypoints = z.shape[1] - 2
    floors, moved_at, waypoint_of, order = _lahc_scratch(neighbours)
    done = 0
    for _ in range(iterations):
        if since >= patience:
            break
        for b in range(neighbours):
            w = np.intp(rng.random() * waypoints)
            waypoint_of[b] = w
            if rng.random() < pull_share:
                kind = rng.random()
                fraction = np.exp(rng.uniform(LOG_MIN_FRACTION, 0.0))
                moved_at[b] = _lahc_neighbour(z, w, True, kind, fraction, 0j, lo, hi)
            else:
                scale = np.exp(rng.uniform(log_step_min, log_step_max))
                dx = scale * rng.standard_normal()
                dy = scale * rng.standard_normal()
                moved_at[b] = _lahc_neighbour(z, w, False, 0.0, 0.0, complex(dx, dy), lo, hi)
        best_cost, since = _lahc_iteration(
            z, seg_length, seg_penalty, length, penalty, cost, history, iteration, moved_at, waypoint_of, floors,
            order, best_z, best_seg_length, best_seg_penalty, best_length, best_penalty, best_costs, best_cost, since,
            raster, origin, inv_cell,
            ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box, cap_end, cap_grid)
        iteration += 1
        done += 1
    return best_cost, iteration, done, since


@_kernel
def _habc_kernel(rng, refine_share, limit, scout_vias, ends, box, best_x, best_cost, history, dimension, z,
                 seg_length, seg_penalty, length, penalty, cost, trials, feasibility_first, keep_best, lo, hi,
                 lahc_history, refine_iterations, neighbours, pull_share, log_step_min, log_step_max, patience,
                 raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight,
                 cap_box, cap_end, cap_grid):
    """HABC (habc.py) for history.shape[0] cycles in one call: the ABC cycles of
    _abc_cycles_kernel with their scouts (``scout_vias`` > 0), and each refinement they call for
    done here as habc.HABC.refine does it with per-move draws (lahc.refine: _lahc_drawing_kernel
    from a copy of the cheapest source, with a history of ``lahc_history`` costs; X* back in
    that source's slot, its trials reset, then the best ever seen updated), the same numbers
    from ``rng`` in the same order. Returns (best cost, evaluations, refinements)."""
    sn, points = cost.shape[0], z.shape[1]
    current_z = np.empty((1, points), np.complex128)
    current_length, current_penalty, current_cost = np.empty(1), np.empty(1), np.empty(1)
    current_seg_length, current_seg_penalty = np.empty((1, points - 1)), np.empty((1, points - 1))
    star_z = np.empty(points, np.complex128)
    star_seg_length, star_seg_penalty = np.empty(points - 1), np.empty(points - 1)
    star_length, star_penalty, star_cost = np.empty(1), np.empty(1), np.empty(1)
    costs = np.empty(lahc_history)
    cycle, evaluations, refinements = 0, 0, 0
    while cycle < history.shape[0]:
        ran, best_cost, _, _, refine, scouts = _abc_cycles_kernel(
            rng, refine_share, limit, scout_vias, ends, box, best_x, best_cost, history[cycle:], dimension, z,
            seg_length, seg_penalty, length, penalty, cost, trials, feasibility_first, keep_best, lo, hi, raster,
            origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight, cap_box,
            cap_end, cap_grid)
        cycle += ran
        evaluations += 2 * sn * ran + scouts
        if not refine:
            continue
        b = np.argmin(cost)
        current_z[0], star_z[:] = z[b], z[b]
        current_seg_length[0], star_seg_length[:] = seg_length[b], seg_length[b]
        current_seg_penalty[0], star_seg_penalty[:] = seg_penalty[b], seg_penalty[b]
        current_length[0], current_penalty[0], current_cost[0] = length[b], penalty[b], cost[b]
        star_length[0], star_penalty[0], star_cost[0] = length[b], penalty[b], cost[b]
        costs[:] = cost[b]
        _, _, done, _ = _lahc_drawing_kernel(
            rng, refine_iterations, neighbours, pull_share, log_step_min, log_step_max, current_z,
            current_seg_length, current_seg_penalty, current_length, current_penalty, current_cost, costs, 0, lo,
            hi, star_z, star_seg_length, star_seg_penalty, star_length, star_penalty, star_cost, cost[b], patience,
            0, raster, origin, inv_cell, ny, t, cap_a, cap_conj_e, cap_e2, cap_r, cap_re, cap_nxt, cap_weight,
            cap_box, cap_end, cap_grid)
        evaluations += done * neighbours
        z[b], seg_length[b], seg_penalty[b] = star_z, star_seg_length, star_seg_penalty
        length[b], penalty[b], cost[b] = star_length[0], star_penalty[0], star_cost[0]
        trials[b] = 0
        refinements += 1
        cheapest = np.argmin(cost)  # abc.remember_best
        if cost[cheapest] < best_cost:
            best_cost = cost[cheapest]
            best_x[:] = z[cheapest, 1:-1]
        history[cycle - 1] = best_cost
    return best_cost, evaluations, refinements


# --------------------------------------------------------------------------- the problem

class PathProblem:
    """Start, goal, bounds and prepared obstacles; scores whole colonies (n x dimension) at once."""

    def __init__(self, start, goal, lower, upper, waypoints: int, obstacles: ObstacleArrays,
                 samples_per_segment: int = SAMPLES_PER_SEGMENT, guides: np.ndarray | None = None,
                 numpy_scores: bool = True):
        validate.integer(waypoints, "", 1, MAX_PROBLEM_WAYPOINTS, what="waypoints")
        if not isinstance(numpy_scores, bool):
            raise InputError(f"numpy_scores must be True or False, got {numpy_scores!r}")
        if not isinstance(samples_per_segment, (int, np.integer)) or not 1 <= samples_per_segment <= 1000:
            raise InputError(f"samples_per_segment must be an integer in 1..1000, got {samples_per_segment!r}")
        self.start = np.asarray(start, dtype=float)
        self.goal = np.asarray(goal, dtype=float)
        self.waypoints = int(waypoints)
        self.dimension = 2 * self.waypoints
        self.lower = np.tile(np.asarray(lower, dtype=float), self.waypoints)
        self.upper = np.tile(np.asarray(upper, dtype=float), self.waypoints)
        self.obstacles = obstacles
        # True: score() gives numpy's numbers to the bit and LAHC's X* is scored again from scratch
        # (the paper's reproduced runs depend on both); False: both as the compiled moves compute
        # them (_score_kernel; lahc.refine keeps X*'s terms), which the default plan mode uses.
        self.numpy_scores = numpy_scores
        self._z_start = complex(*self.start)
        self._z_goal = complex(*self.goal)
        self._zlo = complex(*self.lower[:2])
        self._zhi = complex(*self.upper[:2])
        self._t = np.arange(samples_per_segment) / samples_per_segment
        # Initial decision vectors on distinct ways around the obstacles (roadmap.py), best first;
        # the optimisers may start part of their population there.
        self.guides = self.clip(np.zeros((0, self.dimension)) if guides is None
                                else np.asarray(guides, dtype=float).reshape(-1, self.dimension))

    @classmethod
    def from_scenario(cls, scenario: Scenario, case: Case, *, waypoints: int = DEFAULT_WAYPOINTS,
                      margin_m: float | None = None, samples_per_segment: int = SAMPLES_PER_SEGMENT,
                      guides: np.ndarray | None = None, ellipse_edges: int = ELLIPSE_EDGES,
                      numpy_scores: bool = True) -> "PathProblem":
        """The problem of one case; ``margin_m`` None means the scenario's margin."""
        margin = scenario.margin_m if margin_m is None else margin_m
        if (isinstance(margin, bool) or not isinstance(margin, (int, float))
                or not (math.isfinite(margin) and margin >= 0)):
            raise InputError(f"margin_m must be a finite number >= 0, got {margin_m!r}")
        lower = (float(scenario.bounds_min[0]), float(scenario.bounds_min[1]))
        upper = (float(scenario.bounds_max[0]), float(scenario.bounds_max[1]))
        arrays = _scenario_arrays(same_map(scenario), float(margin), ellipse_edges)
        return cls(case.start, case.goal, lower, upper, waypoints, arrays, samples_per_segment, guides,
                   numpy_scores)

    # ---------------------------------------------------------------- decoding

    def path(self, vector: np.ndarray) -> np.ndarray:
        """The path of one decision vector: (waypoints + 2, 2), start first, goal last."""
        vector = np.asarray(vector, dtype=float).reshape(self.waypoints, 2)
        return np.vstack([self.start, vector, self.goal])

    def points(self, colony: np.ndarray) -> np.ndarray:
        """The paths of a colony (m x dimension) as complex points (m, waypoints + 2)."""
        colony = np.atleast_2d(np.asarray(colony, dtype=float))
        if colony.shape[1] != self.dimension:
            raise InputError(f"colony must have {self.dimension} columns, got {colony.shape[1]}")
        z = np.empty((colony.shape[0], self.waypoints + 2), dtype=complex)
        z[:, 0] = self._z_start
        z[:, -1] = self._z_goal
        z[:, 1:-1].view(np.float64)[...] = colony
        return z

    def clip(self, colony: np.ndarray) -> np.ndarray:
        return np.clip(colony, self.lower, self.upper)

    def clip_points(self, z: np.ndarray) -> np.ndarray:
        """Complex points clipped into the bounds."""
        x = np.minimum(np.maximum(z.real, self._zlo.real), self._zhi.real)
        y = np.minimum(np.maximum(z.imag, self._zlo.imag), self._zhi.imag)
        return x + 1j * y

    # ---------------------------------------------------------------- cost

    def cost(self, colony: np.ndarray) -> np.ndarray:
        """Eq. (1)-(2) for every row of ``colony`` (m x dimension) -> (m,)."""
        return self.score(colony).cost

    def score(self, colony: np.ndarray) -> Scored:
        """Score a colony from scratch, keeping the per-segment terms: numpy's numbers, or with
        ``numpy_scores`` False those of the compiled moves, in one compiled call (_score_kernel)."""
        z = self.points(colony)
        if not self.numpy_scores:
            o = self.obstacles
            return Scored(z, *_score_kernel(z, o.raster, o.raster_origin, o.inv_cell, o.raster_ny, self._t,
                                            o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt,
                                            o.cap_weight, o.cap_box, o.cap_end, o.cap_grid))
        p, q = z[:, :-1].ravel(), z[:, 1:].ravel()
        length, sampled = self.segment_length_sampled(p, q)
        penalty = sampled + self.segment_crossing(p, q)
        shape = (z.shape[0], self.waypoints + 1)
        return self._scored(z, length.reshape(shape), penalty.reshape(shape))

    @staticmethod
    def _scored(z, seg_length, seg_penalty) -> Scored:
        length = seg_length.sum(axis=1)
        penalty = seg_penalty.sum(axis=1)
        return Scored(z, seg_length, seg_penalty, length, penalty, (1.0 + penalty) * length)

    def terms(self, colony: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L, sampled E, exact E) per row; cost = (1 + sampled + exact) * L."""
        z = self.points(colony)
        p, q = z[:, :-1].ravel(), z[:, 1:].ravel()
        length, sampled = self.segment_length_sampled(p, q)
        crossing = self.segment_crossing(p, q)
        shape = (z.shape[0], self.waypoints + 1)
        return (length.reshape(shape).sum(1), sampled.reshape(shape).sum(1), crossing.reshape(shape).sum(1))

    def segment_length_sampled(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Length and sampled penalty (Eq. 2 over the segment's sample points) of segments p -> q,
        the penalty compiled (_sampled_many); :meth:`segment_length_sampled_numpy` gives the same
        numbers in numpy."""
        o = self.obstacles
        sampled = _sampled_many(np.ascontiguousarray(p), np.ascontiguousarray(q), o.raster, o.raster_origin,
                                o.inv_cell, o.raster_ny, self._t)
        return np.abs(q - p), sampled  # numpy's hypot: the compiled one rounds differently

    def segment_length_sampled_numpy(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """segment_length_sampled in numpy (what the compiled version repeats, bit for bit)."""
        o = self.obstacles
        d = q - p
        cells = ((p - o.raster_origin) * o.inv_cell)[:, None] + (d * o.inv_cell)[:, None] * self._t
        flat = cells.real.astype(np.intp)
        flat *= o.raster_ny
        flat += cells.imag.astype(np.intp)
        return np.abs(d), o.raster.take(flat, mode="clip").sum(axis=1)

    def segment_crossing(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Exact term of segments p -> q: sum of k/rho over the capsules each one touches.

        Segment and capsule axis are closer than r iff an end of one is within r of the other
        (a vertex disc, or the band beside the other's interior) or they cross.
        """
        o = self.obstacles
        p, q = np.ascontiguousarray(p), np.ascontiguousarray(q)
        if o.cap_grid[0] > 0:  # a large map: the compiled scan over the grid's candidates
            return _crossing_many(p, q, o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt,
                                  o.cap_weight, o.cap_box, o.cap_end, o.cap_grid)
        # Compiled first: where every test is clear of its threshold and no segment touches more
        # than one capsule (clear paths, most crossings of a thin edge), each sum is that one
        # weight or 0, exactly what the product below gives; otherwise the product, whose
        # summation order (BLAS) the paper's reproduced runs depend on.
        scale = max(float(np.abs(p).max(initial=0.0)), float(np.abs(q).max(initial=0.0))) + o.cap_scale
        total, most = _crossing_sums(p, q, np.abs(q - p), SUMS_TOLERANCE * scale, SUMS_TOLERANCE * scale * scale,
                                     o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt,
                                     o.cap_weight, o.cap_box, o.cap_end)
        if most <= 1:
            return total
        return self.segment_crossing_numpy(p, q)

    def segment_crossing_numpy(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """segment_crossing on a map without a grid, in numpy (every segment, every capsule)."""
        o = self.obstacles
        k = p.shape[0]
        d = q - p
        w = np.concatenate((p, q))[:, None] - o.cap_a  # segment ends relative to the vertices
        hit_end = np.abs(w) < o.cap_r
        we = w * o.cap_conj_e  # real: dot(w, e); imag: cross(e, w)
        along = we.real
        hit_end |= (along > 0.0) & (along < o.cap_e2) & (np.abs(we.imag) < o.cap_re)
        x = w[:k] * np.conj(d)[:, None]  # real: -dot(a - p, d); imag: -cross(d, a - p)
        along = x.real
        length = np.abs(d)[:, None]
        hit = (along < 0.0) & (along > -(length * length)) & (np.abs(x.imag) < o.cap_r * length)
        hit |= hit_end[:k]
        hit |= hit_end[k:]
        side = x.imag
        sides = we.imag
        hit |= ((side * side[:, o.cap_nxt]) < 0.0) & ((sides[:k] * sides[k:]) < 0.0)
        return hit @ o.cap_weight

    # ---------------------------------------------------------------- incremental moves

    def greedy_moves(self, colony: Scored, rows: np.ndarray, dims: np.ndarray, partners: np.ndarray,
                     phi: np.ndarray, trials: np.ndarray, feasibility_first: bool = False) -> int:
        """ABC's Eq. (5) moves with greedy selection, bee after bee, in place (see abc.py); one
        compiled call for a whole phase. Returns how many moves improved their source."""
        o = self.obstacles
        return _greedy_kernel(colony.z, colony.seg_length, colony.seg_penalty, colony.length,
                              colony.penalty, colony.cost, rows, dims, partners, phi, trials,
                              feasibility_first, self._zlo,
                              self._zhi, o.raster, o.raster_origin, o.inv_cell, o.raster_ny, self._t,
                              o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt, o.cap_weight,
                              o.cap_box, o.cap_end, o.cap_grid)

    def abc_cycle(self, colony: Scored, trials: np.ndarray, rng: np.random.Generator,
                  feasibility_first: bool = False, keep_best: bool = False) -> tuple[int, int]:
        """ABC's employed and onlooker phases (abc.py) in place, in one compiled call. Its random
        numbers are one draw of 7 x sources uniforms: the Generator makes each from one 64-bit
        word, so they are the numbers, in the order, that the phases drawing their own blocks
        (3 x sn, sn, 3 x sn) would get. Returns (cheapest source, source with most trials, with
        ``keep_best`` the cheapest excepted) for the best-so-far and the scout."""
        o = self.obstacles
        u = rng.random(7 * colony.cost.shape[0])
        best, most = _abc_cycle_kernel(u, self.dimension, colony.z, colony.seg_length, colony.seg_penalty,
                                       colony.length, colony.penalty, colony.cost, trials, feasibility_first,
                                       keep_best, self._zlo, self._zhi, o.raster, o.raster_origin, o.inv_cell,
                                       o.raster_ny, self._t, o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r,
                                       o.cap_re, o.cap_nxt, o.cap_weight, o.cap_box, o.cap_end, o.cap_grid)
        return int(best), int(most)

    def abc_cycles(self, colony: Scored, trials: np.ndarray, rng: np.random.Generator, feasibility_first: bool,
                   keep_best: bool, limit: int, refine_share: float, best: np.ndarray, best_cost: float,
                   history: np.ndarray, scout_vias: int = 0) -> tuple[int, float, int, bool, bool, int]:
        """Several abc_cycle calls in one compiled call, until a cycle needs Python (see
        _abc_cycles_kernel; ``refine_share`` < 0: no refinement test, as for plain ABC; ``scout_vias``
        > 0: the scouts done there, as spread sources through up to that many via points): the
        same numbers from ``rng`` in the same order, so the same colony, without a Python round
        trip per cycle. ``best`` (the best decision vector) is updated in place. Returns (cycles
        run, best cost, source with most trials, scout due, refinement due, scouts done)."""
        o = self.obstacles
        ends = np.array([self.start, self.goal])
        box = np.array([self.lower[:2], self.upper[:2]])
        ran, best_cost, most, scout, refine, scouts = _abc_cycles_kernel(
            rng, refine_share, limit, scout_vias, ends, box, best.view(np.complex128), best_cost, history,
            self.dimension, colony.z, colony.seg_length, colony.seg_penalty, colony.length, colony.penalty,
            colony.cost, trials, feasibility_first, keep_best, self._zlo, self._zhi, o.raster, o.raster_origin,
            o.inv_cell, o.raster_ny, self._t, o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt,
            o.cap_weight, o.cap_box, o.cap_end, o.cap_grid)
        return int(ran), float(best_cost), int(most), bool(scout), bool(refine), int(scouts)

    def habc_cycles(self, colony: Scored, trials: np.ndarray, rng: np.random.Generator, feasibility_first: bool,
                    keep_best: bool, limit: int, scout_vias: int, refine_share: float, lahc_history: int,
                    refine_iterations: int, neighbours: int, pull_share: float, step_min_m: float,
                    step_max_m: float, patience: int, best: np.ndarray, best_cost: float,
                    history: np.ndarray) -> tuple[float, int, int]:
        """HABC's cycles with compiled scouts (``scout_vias`` > 0) and per-move LAHC refinements,
        all of ``history``'s in one compiled call (_habc_kernel): what abc_cycles and
        late_acceptance_drawn called in turn from Python give, without ~0.2 ms of Python and
        dispatch per refinement. ``best`` is updated in place; returns (best cost, evaluations,
        refinements)."""
        o = self.obstacles
        ends = np.array([self.start, self.goal])
        box = np.array([self.lower[:2], self.upper[:2]])
        best_cost, evaluations, refinements = _habc_kernel(
            rng, refine_share, limit, scout_vias, ends, box, best.view(np.complex128), best_cost, history,
            self.dimension, colony.z, colony.seg_length, colony.seg_penalty, colony.length, colony.penalty,
            colony.cost, trials, feasibility_first, keep_best, self._zlo, self._zhi, lahc_history,
            refine_iterations, neighbours, pull_share, math.log(step_min_m), math.log(step_max_m), patience,
            o.raster, o.raster_origin, o.inv_cell, o.raster_ny, self._t, o.cap_a, o.cap_conj_e, o.cap_e2,
            o.cap_r, o.cap_re, o.cap_nxt, o.cap_weight, o.cap_box, o.cap_end, o.cap_grid)
        return float(best_cost), int(evaluations), int(refinements)

    def late_acceptance(self, current: Scored, history: np.ndarray, iteration: int, u: np.ndarray,
                        pull_share: float, fraction: np.ndarray, scale: np.ndarray, normal: np.ndarray,
                        best: Scored, patience: int, since: int = 0) -> tuple[float, int, int, int]:
        """Run LAHC iterations (see lahc.py) on the one-row ``current`` in place, with the random
        numbers drawn by the caller (``u`` (3, iterations, neighbours) uniforms, ``fraction`` and
        ``scale`` per move, ``normal`` (2, iterations, neighbours)), stopping early after
        ``patience`` iterations without a new best (``since`` of them already before this call),
        X* kept in the one-row ``best`` (in place); returns (best cost, iteration counter,
        iterations run, iterations without a new best)."""
        o = self.obstacles
        return _lahc_kernel(current.z, current.seg_length, current.seg_penalty, current.length,
                            current.penalty, current.cost, history, iteration, u, pull_share, fraction,
                            scale, normal, self._zlo, self._zhi, best.z[0], best.seg_length[0], best.seg_penalty[0],
                            best.length, best.penalty, best.cost, float(best.cost[0]), patience, since, o.raster,
                            o.raster_origin, o.inv_cell,
                            o.raster_ny, self._t, o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt,
                            o.cap_weight, o.cap_box, o.cap_end, o.cap_grid)

    def late_acceptance_drawn(self, current: Scored, history: np.ndarray, iteration: int,
                              rng: np.random.Generator, iterations: int, neighbours: int, pull_share: float,
                              step_min_m: float, step_max_m: float, best: Scored, patience: int,
                              since: int = 0) -> tuple[float, int, int, int]:
        """late_acceptance with the moves drawn from ``rng`` inside the compiled loop, each when it is
        made (_lahc_drawing_kernel); the same returns."""
        o = self.obstacles
        return _lahc_drawing_kernel(
            rng, iterations, neighbours, pull_share, math.log(step_min_m), math.log(step_max_m), current.z,
            current.seg_length, current.seg_penalty, current.length, current.penalty, current.cost, history,
            iteration, self._zlo, self._zhi, best.z[0], best.seg_length[0], best.seg_penalty[0], best.length,
            best.penalty, best.cost,
            float(best.cost[0]), patience, since, o.raster, o.raster_origin, o.inv_cell, o.raster_ny, self._t,
            o.cap_a, o.cap_conj_e, o.cap_e2, o.cap_r, o.cap_re, o.cap_nxt, o.cap_weight, o.cap_box, o.cap_end,
            o.cap_grid)

    # ---------------------------------------------------------------- initial colonies

    def uniform_colony(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Eq. (4): x_j = min_j + rand(0, 1) * (max_j - min_j), independently per coordinate."""
        return self.lower + rng.random((count, self.dimension)) * (self.upper - self.lower)

    def spread_colony(self, count: int, rng: np.random.Generator, vias: int = 1) -> np.ndarray:
        """Well-spread smooth paths: the waypoints evenly spaced (by length) along
        start -> v_1 -> ... -> v_k -> goal, k drawn from 1..``vias`` per path and the via points
        uniformly in the bounds, plus a small jitter. Different via points reach the different ways
        around the obstacles, and no path zig-zags as under Eq. (4)."""
        u = rng.random((count, vias, 2))
        used = 1 + (rng.random(count) * vias).astype(np.intp) if vias > 1 else np.ones(count, np.intp)
        normal = rng.standard_normal((count, self.waypoints, 2))
        return _spread_kernel(self.start, self.goal, u, used, normal, self.lower[:2],
                              self.upper[:2]).reshape(count, self.dimension)
