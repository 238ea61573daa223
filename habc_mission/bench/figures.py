"""The bench's figures (matplotlib, Agg backend, PNG), numbered as the paper's:
Fig. 3 the environment with every case, Fig. 4 mean convergence of ABC vs HABC with the spread,
Fig. 5 the SD of the best length per case, Fig. 6 the best path of each algorithm per case.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.ticker import FuncFormatter, MaxNLocator, NullFormatter

from ..scenario import Scenario

COLOURS = {"abc": "tab:orange", "habc": "tab:blue", "lahc": "tab:green", "exact": "black",
           "rrtstar": "tab:purple", "informed_rrtstar": "tab:brown", "bitstar": "tab:pink"}
DPI = 80
TITLE_Y = 1.0  # axes titles placed at the top explicitly: placed automatically, matplotlib measures every
# tick label of the axes for each title (a third of Fig. 6's time), though no tick stands above it


def load_pyplot() -> None:
    """Import pyplot (Agg) now; the figures import it anyway, and a process pool forked after this
    inherits it instead of importing it in every worker."""
    _pyplot()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(n: int, columns: int = 4, share: bool = False):
    plt = _pyplot()
    rows = math.ceil(n / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.0 * rows), squeeze=False,
                             sharex=share, sharey=share)
    # Fixed margins (in inches, so any row count gets the same): a constrained layout measures
    # every tick label of every panel and took most of the bench's figure time.
    height = 3.0 * rows
    fig.subplots_adjust(left=0.6 / (3.2 * columns), right=1 - 0.15 / (3.2 * columns), bottom=0.45 / height,
                        top=1 - 0.55 / height, wspace=0.3, hspace=0.45)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes.flat[:n]:  # each tick is four artists: a few per axis keep the panels cheap to draw
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(4))
    return plt, fig, list(axes.flat[:n])


def draw_map(ax, scenario: Scenario, margin_m: float = 0.0) -> None:
    # The obstacles as one collection: a patch per obstacle (ax.fill) cost ~3 ms each, per panel.
    outlines = [np.asarray(o.geometry.exterior.coords) for o in scenario.obstacles]
    ax.add_collection(PolyCollection(outlines, facecolors="0.55", edgecolors="0.55", zorder=1))
    if margin_m > 0:
        grown = [o.inflated(margin_m) for o in scenario.obstacles]
        rings = [np.asarray(p.exterior.coords) for g in grown for p in getattr(g, "geoms", [g])]
        ax.add_collection(LineCollection(rings, colors="0.35", linewidths=0.6, linestyles="--", zorder=1))
    (x0, y0), (x1, y1) = scenario.bounds_min, scenario.bounds_max
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def environment(scenario: Scenario, cases: list[str], margin_m: float, path: Path) -> Path:
    """Fig. 3: the map, its obstacles (dashed: inflated by the margin) and every case."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.09, top=0.94)
    draw_map(ax, scenario, margin_m)
    for obstacle in scenario.obstacles:
        c = obstacle.geometry.centroid
        ax.annotate(obstacle.name, (c.x, c.y), ha="center", va="center", fontsize=7, color="white")
    colours = plt.cm.tab20(np.linspace(0, 1, max(len(cases), 2)))
    for colour, case_id in zip(colours, cases):
        case = scenario.case(case_id)
        label = case_id.removeprefix("case")
        ax.plot(*zip(case.start, case.goal), color=colour, linewidth=0.6, linestyle=":")
        ax.plot(*case.start, "o", color=colour, markersize=6)
        ax.plot(*case.goal, "*", color=colour, markersize=10)
        ax.annotate(f"S{label}", case.start, textcoords="offset points", xytext=(4, 4), fontsize=7)
        ax.annotate(f"G{label}", case.goal, textcoords="offset points", xytext=(4, -9), fontsize=7)
    ax.set_title(f"{scenario.name}: obstacles and cases (o start, * goal)", fontsize=9, y=TITLE_Y)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    return _save(plt, fig, path)


def convergence(traces: list[dict], variant: str, cases: list[str], optima: dict[str, float | None],
                path: Path, algorithms=("abc", "habc")) -> Path | None:
    """Fig. 4: mean best cost per cycle over the runs, band from the 10th to the 90th percentile,
    as a ratio to the case's exact optimum when known (the cost is the path length once clear)."""
    curves: dict[tuple[str, str], list] = defaultdict(list)
    for trace in traces:
        if trace["variant"] == variant and trace["algorithm"] in algorithms and trace["convergence"]:
            curves[(trace["case"], trace["algorithm"])].append(trace["convergence"])
    shown = [c for c in cases if any((c, a) in curves for a in algorithms)]
    if not shown:
        return None
    plt, fig, axes = _grid(len(shown))
    for ax, case in zip(axes, shown):
        for algorithm in algorithms:
            runs = curves.get((case, algorithm))
            if not runs:
                continue
            length = min(len(r) for r in runs)
            data = np.array([[v for _, v in r[:length]] for r in runs]) / (optima.get(case) or 1.0)
            cycles = [c for c, _ in runs[0][:length]]
            colour = COLOURS.get(algorithm)
            ax.plot(cycles, data.mean(axis=0), color=colour, label=algorithm.upper(), linewidth=1.2)
            low, high = np.percentile(data, [10, 90], axis=0)
            ax.fill_between(cycles, low, high, color=colour, alpha=0.2, linewidth=0)
        if optima.get(case):
            ax.axhline(1.0, color="black", linewidth=0.6, linestyle="--")
            ax.set_ylim(0.99, 1.5)
            ax.set_ylabel("best cost / exact optimum", fontsize=7)
        else:
            ax.set_yscale("log")
            ax.set_ylabel("best cost", fontsize=7)
        ax.set_title(case, fontsize=9, y=TITLE_Y)
        ax.set_xlabel("cycle", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Mean convergence over runs, band 10-90 % ({variant})", fontsize=10)
    return _save(plt, fig, path)


def sd_per_case(summary_block: dict, paper: dict | None, path: Path) -> Path | None:
    """Fig. 5: SD of the best length per case, ABC vs HABC (ours as bars, the paper's as markers)."""
    cases = [c for c, e in summary_block["cases"].items()
             if "abc" in e["algorithms"] or "habc" in e["algorithms"]]
    if not cases:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    fig.subplots_adjust(left=0.125, right=0.98, bottom=0.14, top=0.91)
    x = np.arange(len(cases))
    for offset, algorithm, marker in ((-0.2, "abc", "D"), (0.2, "habc", "s")):
        sd = [summary_block["cases"][c]["algorithms"].get(algorithm, {}).get("sd_m", np.nan) for c in cases]
        ax.bar(x + offset, np.maximum(sd, 1e-4), width=0.4, color=COLOURS[algorithm],
               label=f"{algorithm.upper()} (ours)")
        if paper:
            theirs = [paper.get(c, {}).get(algorithm, {}).get("sd_m", np.nan) for c in cases]
            ax.plot(x + offset, theirs, marker, linestyle="none", markerfacecolor="none", markeredgecolor="black",
                    markersize=5, label=f"{algorithm.upper()} (paper)")
    ax.set_xticks(x, [c.removeprefix("case") for c in cases])
    ax.set_xlabel("case")
    ax.set_ylabel("SD of best length (m)\n(bars floored at 0.1 mm)", fontsize=8)
    ax.set_yscale("log")
    # Plain tick labels ("0.001"): the log scale's default "10^-3" is mathtext, whose parser took
    # about half of this figure's time.
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"Standard deviation per case ({summary_block['label']})", fontsize=9, y=TITLE_Y)
    return _save(plt, fig, path)


def best_paths(scenario: Scenario, rows: list[dict], traces: list[dict], variant: str,
               exact_variant: str, cases: list[str], algorithms: list[str], margin_m: float,
               path: Path) -> Path | None:
    """Fig. 6: per case, the shortest feasible path each algorithm found (exact: the optimum)."""
    waypoints = {(t["case"], t["algorithm"], t["variant"], t["run"]): t["waypoints"] for t in traces}
    best: dict[tuple[str, str], dict] = {}
    for row in rows:
        wanted = exact_variant if row["algorithm"] == "exact" else variant
        if row["variant"] != wanted or not row["feasible"]:
            continue
        key = (row["case"], row["algorithm"])
        if key not in best or row["length_m"] < best[key]["length_m"]:
            best[key] = row
    shown = [c for c in cases if any((c, a) in best for a in algorithms)]
    if not shown:
        return None
    plt, fig, axes = _grid(len(shown), share=True)
    lengths: dict[str, list[str]] = {}
    for ax, case in zip(axes, shown):
        draw_map(ax, scenario, margin_m)
        for algorithm in algorithms:
            row = best.get((case, algorithm))
            if row is None:
                continue
            points = waypoints.get((case, algorithm, row["variant"], row["run"]))
            if not points:
                continue
            xy = np.asarray(points)
            style = "--" if algorithm == "exact" else "-"
            ax.plot(xy[:, 0], xy[:, 1], style, color=COLOURS.get(algorithm), linewidth=1.1,
                    label=algorithm)
            lengths.setdefault(case, []).append(f"{algorithm} {row['length_m']:.3f}")
        start, goal = scenario.case(case).start, scenario.case(case).goal
        ax.plot(*start, "o", color="black", markersize=4)
        ax.plot(*goal, "*", color="black", markersize=7)
        ax.set_title(case, fontsize=9, y=TITLE_Y)
        ax.text(0.02, 0.02, "\n".join(lengths.get(case, [])), transform=ax.transAxes, fontsize=6,
                va="bottom")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=8)
    fig.suptitle(f"Best path per algorithm, length in m ({variant})", fontsize=10)
    return _save(plt, fig, path)


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
