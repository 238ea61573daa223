"""Seeded hard maps for the bench: corridor mazes, slaloms, cluttered fields and city grids.

Each generator takes a ``numpy.random.Generator`` and returns a validated Scenario whose cases all
have a clear path (start and goal are drawn from the largest piece of free space), so the bench's
exact reference (the visibility graph) gives each case its optimum. The same seed gives the same
map. ``habc-mission bench --maps generated`` runs the experiment on one map of each kind and
reports, per map and algorithm, the mean and worst ratio of the length to the optimum, the share
of feasible runs and of runs that needed a restart, and the median plan time.

Sizes are kept to what the exact reference solves in about a second per map (its visibility graph
grows with the square of the obstacles' corners): clutter has CLUTTER_OBSTACLES obstacles.
"""
from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from ..scenario import Scenario, scenario_from_dict

MARGIN_M = 0.2
CASES = 4
CLUTTER_OBSTACLES = 50
ORIGIN = {"lat": -35.363261, "lon": 149.165230, "alt": 584.0}  # the SITL default home


def corridor_maze(rng: np.random.Generator, columns: int = 6, rows: int = 4, cell_m: float = 4.0) -> Scenario:
    """A perfect maze (a random spanning tree of the cell grid, by depth-first search): a wall on
    every cell border the tree does not cross, so exactly one corridor joins any two cells."""
    open_borders = set()
    seen, stack = {(0, 0)}, [(0, 0)]
    while stack:
        x, y = stack[-1]
        nxt = [(x + dx, y + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
               if 0 <= x + dx < columns and 0 <= y + dy < rows and (x + dx, y + dy) not in seen]
        if not nxt:
            stack.pop()
            continue
        cell = nxt[int(rng.integers(len(nxt)))]
        open_borders.add(frozenset(((x, y), cell)))
        seen.add(cell)
        stack.append(cell)
    half = 0.15  # wall half thickness
    walls = []
    for x in range(columns):
        for y in range(rows):
            if x + 1 < columns and frozenset(((x, y), (x + 1, y))) not in open_borders:
                walls.append(box((x + 1) * cell_m - half, y * cell_m - half, (x + 1) * cell_m + half,
                                 (y + 1) * cell_m + half))
            if y + 1 < rows and frozenset(((x, y), (x, y + 1))) not in open_borders:
                walls.append(box(x * cell_m - half, (y + 1) * cell_m - half, (x + 1) * cell_m + half,
                                 (y + 1) * cell_m + half))
    return _scenario("maze", "corridor maze", walls, (columns * cell_m, rows * cell_m), rng)


def slalom(rng: np.random.Generator, walls: int = 6, length_m: float = 36.0, height_m: float = 10.0) -> Scenario:
    """Walls across a strip, each open at the top or the bottom (alternating) by a 1.5-3 m gap."""
    shapes = []
    for k in range(walls):
        x = length_m * (k + 1) / (walls + 1) + rng.uniform(-1.0, 1.0)
        gap = rng.uniform(1.5, 3.0)
        y0, y1 = (gap, height_m) if k % 2 == 0 else (0.0, height_m - gap)
        shapes.append(box(x - 0.2, y0, x + 0.2, y1))
    return _scenario("slalom", "random slalom", shapes, (length_m, height_m), rng)


def cluttered_field(rng: np.random.Generator, count: int = CLUTTER_OBSTACLES, size_m: tuple = (40.0, 30.0)) -> Scenario:
    """``count`` obstacles at uniform places: convex polygons (the hull of random points) and
    concave L and U shapes, 0.4-1.6 m across, randomly turned."""
    shapes = []
    for _ in range(count):
        centre = rng.uniform((1.0, 1.0), (size_m[0] - 1.0, size_m[1] - 1.0))
        scale = rng.uniform(0.4, 1.6)
        kind = rng.random()
        if kind < 0.6:
            points = rng.normal(size=(7, 2)) * 0.35 * scale
            shape = shapely.convex_hull(shapely.multipoints(points))
        elif kind < 0.8:
            shape = Polygon([(0, 0), (1, 0), (1, 0.3), (0.3, 0.3), (0.3, 1), (0, 1)])  # an L
        else:
            shape = Polygon([(0, 0), (1, 0), (1, 1), (0.7, 1), (0.7, 0.3), (0.3, 0.3), (0.3, 1), (0, 1)])  # a U
        if kind >= 0.6:
            shape = shapely.affinity.scale(shape, scale, scale, origin=(0.5, 0.5))
        shape = shapely.affinity.rotate(shape, rng.uniform(0, 360), origin="centroid")
        shapes.append(shapely.affinity.translate(shape, *(centre - np.asarray(shape.centroid.coords[0]))))
    return _scenario("clutter", f"cluttered field, {count} obstacles", shapes, size_m, rng)


def city_grid(rng: np.random.Generator, columns: int = 5, rows: int = 4, block_m: float = 6.0,
              street_m: float = 2.5) -> Scenario:
    """Blocks on a street grid; some are L-shaped (concave), some missing (squares)."""
    shapes = []
    pitch = block_m + street_m
    for i in range(columns):
        for j in range(rows):
            if rng.random() < 0.1:
                continue
            x0, y0 = street_m + i * pitch, street_m + j * pitch
            w, h = block_m * rng.uniform(0.7, 1.0), block_m * rng.uniform(0.7, 1.0)
            block = box(x0, y0, x0 + w, y0 + h)
            if rng.random() < 0.3:  # cut a corner courtyard: an L-shaped block
                block = block.difference(box(x0 + 0.5 * w, y0 + 0.5 * h, x0 + w + 1, y0 + h + 1))
            shapes.append(block)
    size = (street_m + columns * pitch, street_m + rows * pitch)
    return _scenario("city", "city grid", shapes, size, rng)


GENERATORS = {"maze": corridor_maze, "slalom": slalom, "clutter": cluttered_field, "city": city_grid}


def generated_maps(seed: int = 0) -> list[Scenario]:
    """One map of each kind, each from its own seed spawned from ``seed``."""
    streams = np.random.SeedSequence(seed).spawn(len(GENERATORS))
    return [make(np.random.default_rng(s)) for make, s in zip(GENERATORS.values(), streams)]


def _scenario(kind: str, description: str, shapes: list, size_m: tuple, rng: np.random.Generator) -> Scenario:
    """Validate the shapes as a scenario with CASES start/goal pairs far apart in one free piece."""
    bounds = box(0.0, 0.0, *size_m)
    shapes = [s for s in shapes if s.is_valid and not s.is_empty and s.geom_type == "Polygon"]
    blocked = shapely.union_all([s.buffer(2.5 * MARGIN_M) for s in shapes])
    pieces = sorted(shapely.get_parts(bounds.buffer(-2.5 * MARGIN_M).difference(blocked)), key=lambda g: -g.area)
    free = pieces[0]
    shapely.prepare(free)
    diagonal = math.hypot(*size_m)
    cases = []
    while len(cases) < CASES:
        a, b = (_point_in(free, rng, size_m) for _ in range(2))
        if math.dist(a, b) >= 0.5 * diagonal:
            cases.append({"id": f"case{len(cases) + 1}", "start": a, "goal": b})
    document = {
        "name": f"generated-{kind}", "description": f"{description} (habc_mission.bench.generated)",
        "origin": ORIGIN, "bounds": {"min": [0.0, 0.0], "max": [float(size_m[0]), float(size_m[1])]},
        "flight": {"margin": MARGIN_M},
        "obstacles": [{"name": f"{kind}-{k}", "polygon": [list(map(float, p)) for p in s.exterior.coords[:-1]]}
                      for k, s in enumerate(shapes)],
        "cases": cases,
    }
    return scenario_from_dict(document, source=f"generated:{kind}")


def _point_in(piece, rng: np.random.Generator, size_m: tuple) -> list[float]:
    while True:
        x, y = rng.uniform((0.0, 0.0), size_m)
        if shapely.contains_xy(piece, x, y):
            return [round(float(x), 3), round(float(y), 3)]


def ratio_table(rows: list[dict], scenario: str) -> list[dict]:
    """Per algorithm and variant of one map's bench rows: mean and worst ratio of length to the
    exact optimum (runs of each case against that case's optimum), feasible share, share of runs
    that needed a restart, median plan time."""
    optimum = {(r["case"], r["variant"]): r["length_m"] for r in rows if r["algorithm"] == "exact"}
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if row["algorithm"] != "exact":
            groups.setdefault((row["algorithm"], row["variant"]), []).append(row)
    table = []
    for (algorithm, variant), mine in sorted(groups.items()):
        ok = [r for r in mine if r["feasible"]]
        ratios = [r["length_m"] / optimum[(r["case"], r["variant"])] for r in ok]
        per_case = {}
        for r, ratio in zip(ok, ratios):
            per_case.setdefault(r["case"], []).append(ratio)
        table.append({"map": scenario, "algorithm": algorithm, "variant": variant, "runs": len(mine),
                      "mean_ratio": float(np.mean(ratios)) if ratios else math.nan,
                      "worst_case_mean_ratio": max((float(np.mean(v)) for v in per_case.values()), default=math.nan),
                      "worst_ratio": max(ratios, default=math.nan),
                      "feasible": len(ok) / len(mine),
                      "restarted": sum(1 for r in mine if r["restarts"]) / len(mine),
                      "median_runtime_s": float(np.median([r["runtime_s"] for r in mine]))})
    return table


def render_table(table: list[dict]) -> str:
    """The ratio table as Markdown."""
    lines = ["| map | algorithm | variant | runs | mean / exact | worst case mean | worst run | feasible | "
             "restarted | median time |", "|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        lines.append(f"| {t['map']} | {t['algorithm']} | {t['variant']} | {t['runs']} | {t['mean_ratio']:.4f} | "
                     f"{t['worst_case_mean_ratio']:.4f} | {t['worst_ratio']:.4f} | {100 * t['feasible']:.0f} % | "
                     f"{100 * t['restarted']:.1f} % | {1e3 * t['median_runtime_s']:.0f} ms |")
    return "\n".join(lines) + "\n"
