"""Seeded hard maps for the bench: corridor mazes, slaloms, cluttered fields and city grids.

Each generator takes a ``numpy.random.Generator`` and returns a validated Scenario whose cases all
have a clear path (start and goal are drawn from the largest piece of free space), so the bench's
exact reference (the visibility graph) gives each case its optimum. The same seed gives the same
map. ``habc-mission bench --maps generated`` runs the experiment on one map of each kind and
reports, per map and algorithm, the mean and worst ratio of the length to the optimum, the share
of feasible runs and of runs that needed a restart, and the median plan time.

Every family has ``MAPS_PER_FAMILY`` maps by default (4 cases each: 112 cases), each map from its
own seed; the cluttered fields grow from CLUTTER_OBSTACLES[0] to CLUTTER_OBSTACLES[1] obstacles
over the family (their area with the count, so the density stays that of the 50-obstacle field).
The exact reference scales to them (planning/exact.py). ``building_blocks`` makes the scaling
benchmark's maps of 10 to 5,000 buildings (tools/bench_planner.py --scale).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from ..scenario import Scenario, scenario_from_dict

MARGIN_M = 0.2
CASES = 4
CLUTTER_OBSTACLES = (50, 500)  # the smallest and the largest cluttered field of the family
CLUTTER_AREA_M = (40.0, 30.0)  # of the 50-obstacle field
MAPS_PER_FAMILY = 7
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


def cluttered_field(rng: np.random.Generator, count: int = CLUTTER_OBSTACLES[0], size_m: tuple | None = None) -> Scenario:
    """``count`` obstacles at uniform places: convex polygons (the hull of random points) and
    concave L and U shapes, 0.4-1.6 m across, randomly turned; the field (default) as dense as
    CLUTTER_AREA_M holding CLUTTER_OBSTACLES[0]."""
    if size_m is None:
        grow = math.sqrt(count / CLUTTER_OBSTACLES[0])
        size_m = (CLUTTER_AREA_M[0] * grow, CLUTTER_AREA_M[1] * grow)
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


def building_blocks(rng: np.random.Generator, count: int, pitch_m: float = 60.0, margin_m: float = 3.0) -> Scenario:
    """``count`` buildings, one per cell of a square grid of ``pitch_m`` cells (a random choice of
    cells when the square has more): rectangles, L-shaped blocks and round towers (64-gons), 12 to
    42 m across and turned at random, at least 12 m apart, so streets stay open at the margin.
    One case corner to corner and one across the middle; the scaling benchmark's maps (issue 13:
    real maps have hundreds to thousands of buildings)."""
    side = int(math.ceil(math.sqrt(count)))
    cells = rng.permutation(side * side)[:count]
    shapes = []
    for cell in sorted(cells.tolist()):
        cx, cy = pitch_m * (cell % side + 0.5), pitch_m * (cell // side + 0.5)
        w, h = rng.uniform(12.0, 42.0, 2)
        kind = rng.random()
        if kind < 0.15:
            shape = shapely.Point(cx, cy).buffer(0.5 * min(w, h), quad_segs=16)
        else:
            shape = box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
            if kind < 0.45:  # an L: one quarter cut away
                shape = shape.difference(box(cx, cy, cx + w, cy + h))
        shape = shapely.affinity.rotate(shape, rng.uniform(0.0, 90.0), origin="centroid")
        # shrink into the cell, leaving half a street on each side
        reach = max(np.ptp(np.asarray(shape.exterior.coords), axis=0)) / 2
        limit = pitch_m / 2 - 6.0
        if reach > limit:
            shape = shapely.affinity.scale(shape, limit / reach, limit / reach, origin=(cx, cy))
        shapes.append(shape)
    size = side * pitch_m
    document = {
        "name": f"generated-blocks{count}", "description": f"{count} buildings (habc_mission.bench.generated)",
        "origin": ORIGIN, "bounds": {"min": [0.0, 0.0], "max": [size, size]}, "flight": {"margin": margin_m},
        "obstacles": [{"name": f"b{k}", "polygon": [list(map(float, p)) for p in s.exterior.coords[:-1]]}
                      for k, s in enumerate(shapes)],
        "cases": [{"id": "diagonal", "start": [1.0, 1.0], "goal": [size - 1.0, size - 1.0]},
                  {"id": "across", "start": [1.0, pitch_m * (side // 2)], "goal": [size - 1.0, pitch_m * (side // 2)]}],
    }
    return scenario_from_dict(document, source=f"generated:blocks{count}")


GENERATORS = {"maze": corridor_maze, "slalom": slalom, "clutter": cluttered_field, "city": city_grid}


def generated_maps(seed: int = 0, per_family: int = MAPS_PER_FAMILY) -> list[Scenario]:
    """``per_family`` maps of each kind, each from its own seed spawned from ``seed``; the
    cluttered fields evenly from CLUTTER_OBSTACLES[0] to [1] obstacles. Map k of a family is named
    generated-<kind>-<k>."""
    streams = np.random.SeedSequence(seed).spawn(len(GENERATORS) * per_family)
    counts = np.linspace(*CLUTTER_OBSTACLES, per_family).round().astype(int).tolist() if per_family > 1 \
        else [CLUTTER_OBSTACLES[0]]
    maps = []
    for f, (kind, make) in enumerate(GENERATORS.items()):
        for k in range(per_family):
            rng = np.random.default_rng(streams[f * per_family + k])
            scenario = make(rng, count=counts[k]) if kind == "clutter" else make(rng)
            maps.append(replace(scenario, name=f"generated-{kind}-{k + 1}"))
    return maps


def family(map_name: str) -> str:
    """The family of a generated map's name (generated-clutter-3 -> clutter)."""
    return map_name.split("-")[1]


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


def ratio_table(rows: list[dict], label: str) -> list[dict]:
    """Per algorithm and variant of bench rows (of one map, or of several tagged with "map"): mean
    and worst ratio of length to the exact optimum (runs of each case against that case's
    optimum), the worst case's mean, feasible share, share of runs that needed a restart, median
    plan time; ``label`` names the rows (a map or a family)."""
    def case_of(r):
        return r.get("map", ""), r["case"], r["variant"]

    optimum = {case_of(r): r["length_m"] for r in rows if r["algorithm"] == "exact"}
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if row["algorithm"] != "exact":
            groups.setdefault((row["algorithm"], row["variant"]), []).append(row)
    table = []
    for (algorithm, variant), mine in sorted(groups.items()):
        ok = [r for r in mine if r["feasible"]]
        ratios = [r["length_m"] / optimum[case_of(r)] for r in ok]
        per_case = {}
        for r, ratio in zip(ok, ratios):
            per_case.setdefault(case_of(r), []).append(ratio)
        table.append({"map": label, "algorithm": algorithm, "variant": variant, "runs": len(mine),
                      "cases": len({case_of(r) for r in mine}),
                      "mean_ratio": float(np.mean(ratios)) if ratios else math.nan,
                      "worst_case_mean_ratio": max((float(np.mean(v)) for v in per_case.values()), default=math.nan),
                      "worst_ratio": max(ratios, default=math.nan),
                      "feasible": len(ok) / len(mine),
                      "restarted": sum(1 for r in mine if r["restarts"]) / len(mine),
                      "median_runtime_s": float(np.median([r["runtime_s"] for r in mine]))})
    return table


def family_tables(rows_by_map: dict[str, list[dict]]) -> list[dict]:
    """ratio_table per family of generated maps, then over every map ("all")."""
    tagged = {name: [{**r, "map": name} for r in rows] for name, rows in rows_by_map.items()}
    families: dict[str, list[dict]] = {}
    for name, rows in tagged.items():
        families.setdefault(family(name), []).extend(rows)
    table = [t for kind, rows in families.items() for t in ratio_table(rows, kind)]
    return table + ratio_table([r for rows in tagged.values() for r in rows], "all")


def render_table(table: list[dict]) -> str:
    """The ratio table as Markdown."""
    lines = ["| maps | algorithm | variant | cases | runs | mean / exact | worst case mean | worst run | feasible | "
             "restarted | median time |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        lines.append(f"| {t['map']} | {t['algorithm']} | {t['variant']} | {t.get('cases', '')} | {t['runs']} | "
                     f"{t['mean_ratio']:.4f} | {t['worst_case_mean_ratio']:.4f} | {t['worst_ratio']:.4f} | "
                     f"{100 * t['feasible']:.0f} % | {100 * t['restarted']:.1f} % | "
                     f"{1e3 * t['median_runtime_s']:.0f} ms |")
    return "\n".join(lines) + "\n"
