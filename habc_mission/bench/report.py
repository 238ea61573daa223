"""``report.md``: the paper's Table 1 and Table 2 redone, with the columns the paper lacks, the
paper's own figures beside ours, the checks of its claims, sweeps, and the figures."""
from __future__ import annotations

import math

from ..scenario import PAPER_SCENARIO
from .stats import paper_results, sweep_table

NAMES = {"abc": "ABC", "habc": "HABC", "lahc": "LAHC", "exact": "exact", "rrtstar": "RRT*",
         "informed_rrtstar": "Informed RRT*", "bitstar": "BIT*"}


def _f(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}"


def _pct(value, digits: int = 0) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value * 100:.{digits}f} %"


def _table(header: list[str], lines: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return out


def _point(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def render(summary: dict, *, meta: dict, figures: dict[str, str], scenario) -> str:
    citation = paper_results()["citation"]
    lines = [f"# Bench: {meta['scenario']}", ""]
    if meta["command"]:
        lines += [f"Command: `{meta['command']}`", ""]
    lines += [
        f"{meta['runs']} runs per case and algorithm, {meta['bees']} bees, {meta['cycles']} cycles, "
        f"base seed {meta['seed']}; executor {meta['executor']} with {meta['slots']} parallel slot(s); "
        f"{meta['executed']} runs executed in this invocation, {meta['total_runs']} in the results; "
        f"wall time of the runs {meta['wall_time_s']:.1f} s on {meta['machine']}.",
        "",
        "Lengths are over the feasible runs (share feasible beside them); SD is the sample standard "
        "deviation over runs; 'exact' is the visibility-graph optimum among the obstacles inflated "
        "by the margin; ratio = mean length / exact optimum; time = median wall time per plan.",
        "",
    ]
    if meta["scenario"] == PAPER_SCENARIO:
        lines += [
            f"Paper: *{citation['title']}*, {', '.join(citation['authors'])}"
            + (f", {citation['journal']}" if citation.get("journal") else "") + ". "
            "**Our map is a reconstruction**: the paper prints no obstacle coordinates; its Fig. 3 "
            "map was recovered from the public code it was evidently built on (see the scenario "
            "file), so absolute lengths can differ from the paper's.",
            "",
        ]
    if "environment" in figures:
        lines += [f"![Fig. 3: environment]({figures['environment']})", ""]
    if meta["scenario"] == PAPER_SCENARIO:
        lines += _paper_section(summary, figures)
    for block in summary["variants"]:
        if block["overrides"]:
            continue
        lines += _variant_section(block, scenario, figures, bool(summary.get("paper_comparison")))
    sweep = sweep_table(summary)
    if sweep:
        lines += ["## Parameter sweep", "",
                  "Per combination and algorithm, over all cases: mean and worst ratio of the mean "
                  "length to the exact optimum, mean SD / optimum, share feasible, median time.", ""]
        lines += _table(["variant", "algorithm", "mean ratio", "worst ratio", "SD / opt",
                         "feasible", "time (s)"],
                        [[s["variant"], NAMES.get(s["algorithm"], s["algorithm"]),
                          _f(s["mean_over_optimum"], 4), _f(s["worst_over_optimum"], 4),
                          _pct(s["mean_sd_over_optimum"], 2), _pct(s["share_feasible"]),
                          _f(s["median_runtime_s"], 4)] for s in sweep])
        lines.append("")
    for note in meta.get("notes", []):
        lines += [f"> {note}", ""]
    return "\n".join(lines) + "\n"


def _paper_section(summary: dict, figures: dict[str, str]) -> list[str]:
    comparison = summary.get("paper_comparison")
    if not comparison or not comparison["cases"]:
        return ["## The paper beside us", "", "No margin-0 variant was run (`--margin 0`), so there "
                "is no like-for-like comparison with the paper.", ""]
    lines = ["## The paper beside us", "",
             f"Our runs at `{comparison['variant']}` (the paper's setting: no safety margin, no "
             "shortcut pass) against the paper's Table 1. Reduction = (ABC - HABC) / ABC.", ""]
    rows = []
    for case, item in comparison["cases"].items():
        p, o = item["paper"], item.get("ours", {})
        rows.append([case, _f(p["abc_mean_m"]), _f(p["habc_mean_m"]), _f(p["abc_sd_m"]),
                     _f(p["habc_sd_m"]), _f(p["mean_reduction_pct"], 1), _f(p["sd_reduction_pct"], 1),
                     _f(o.get("abc_mean_m")), _f(o.get("habc_mean_m")), _f(o.get("abc_sd_m")),
                     _f(o.get("habc_sd_m")), _f(o.get("mean_reduction_pct"), 1),
                     _f(o.get("sd_reduction_pct"), 1), _f(p["habc_min_m"]), _f(item["optimum_m"])])
    lines += _table(["case", "paper ABC avg", "paper HABC avg", "paper ABC SD", "paper HABC SD",
                     "paper avg red. %", "paper SD red. %", "our ABC avg", "our HABC avg",
                     "our ABC SD", "our HABC SD", "our avg red. %", "our SD red. %",
                     "paper HABC min", "our exact"], rows)
    lines += ["", "A paper minimum below our exact optimum would be shorter than physically "
              "possible on our map: a sign of the reconstruction (or of a path cutting a corner "
              "between the paper's sample points).", ""]
    return lines


def _variant_section(block: dict, scenario, figures: dict[str, str], paper_map: bool) -> list[str]:
    label = block["label"]
    cases = block["cases"]
    present = sorted({a for e in cases.values() for a in e["algorithms"]},
                     key=lambda a: list(NAMES).index(a) if a in NAMES else 99)
    lines = [f"## {label}", ""]
    # Table 1: ABC and HABC.
    if any("abc" in e["algorithms"] or "habc" in e["algorithms"] for e in cases.values()):
        rows = []
        for case, e in cases.items():
            c = scenario.case(case)
            a, h = e["algorithms"].get("abc", {}), e["algorithms"].get("habc", {})
            rows.append([case, _point(c.start), _point(c.goal),
                         _f(a.get("min_m")), _f(a.get("mean_m")), _f(a.get("sd_m")),
                         _f(h.get("min_m")), _f(h.get("mean_m")), _f(h.get("sd_m")),
                         _f(e["optimum_m"]), _f(a.get("mean_over_optimum"), 4),
                         _f(h.get("mean_over_optimum"), 4),
                         f"{_pct(a.get('share_feasible'))} / {_pct(h.get('share_feasible'))}",
                         f"{_f(a.get('median_runtime_s'), 4)} / {_f(h.get('median_runtime_s'), 4)}"])
        lines += [f"### Table 1 ({label}): ABC and HABC", ""]
        lines += _table(["case", "start", "goal", "ABC min", "ABC avg", "ABC SD", "HABC min",
                         "HABC avg", "HABC SD", "exact", "ABC ratio", "HABC ratio",
                         "feasible ABC / HABC", "time ABC / HABC (s)"], rows)
        lines.append("")
    # Table 2: every algorithm.
    others = [a for a in present if a != "exact"]
    paper2 = paper_results()["table2"]["cases"] if paper_map else {}
    rows = []
    for case, e in cases.items():
        line = [case]
        for algorithm in others:
            s = e["algorithms"].get(algorithm)
            line.append("–" if not s else f"{_f(s['min_m'])} / {_f(s['mean_over_optimum'], 4)} / "
                        f"{_pct(s['share_feasible'])} / {_f(s['median_runtime_s'], 4)}")
        line.append(_f(e["optimum_m"]))
        if paper_map:
            p = paper2.get(case, {})
            line.append(" / ".join(_f(p.get(a)) for a in ("abc", "habc", "lahc")) if p else "–")
        rows.append(line)
    lines += [f"### Table 2 ({label}): every algorithm", "",
              "Each cell: min length (m) / mean ratio to the optimum / share feasible / median time "
              "per plan (s)." + (" Last column: the paper's Table 2 (ABC / HABC / LAHC; lengths)."
                                 if paper_map else ""), ""]
    lines += _table(["case", *[NAMES.get(a, a) for a in others], "exact",
                     *(["paper ABC / HABC / LAHC"] if paper_map else [])], rows)
    lines.append("")
    # Without the shortcut pass, from the same runs when this variant has it on.
    if block["shortcut"]:
        rows = [[case] + [_f(e["algorithms"][a]["mean_unshortened_m"]) if a in e["algorithms"] else "–"
                          for a in others] for case, e in cases.items()]
        lines += [f"Mean length before the shortcut pass ({label}, the same runs):", ""]
        lines += _table(["case", *[NAMES.get(a, a) for a in others]], rows)
        lines.append("")
    overall = block["overall"]
    if overall:
        lines += [f"Over all cases ({label}):", ""]
        lines += _table(["algorithm", "mean ratio", "worst ratio", "mean SD / opt", "feasible",
                         "restarted", "median time (s)"],
                        [[NAMES.get(a, a), _f(o["mean_over_optimum"], 4), _f(o["worst_over_optimum"], 4),
                          _pct(o["mean_sd_over_optimum"], 2), _pct(o["share_feasible"]),
                          _pct(o["share_restarted"]), _f(o["median_runtime_s"], 4)]
                         for a, o in overall.items()])
        lines += ["", "Restarted: share of runs whose first optimiser run ended on a path that was "
                  "not clear, so plan() ran it again from a spawned seed (`--restarts N`, 0 = the "
                  "bare algorithm)."]
        lines.append("")
    checks = block["checks"]
    if checks:
        names = {"habc_within_2pct": "HABC mean ≤ 1.02 × opt", "habc_sd_under_1pct": "HABC SD < 1 % opt",
                 "habc_mean_below_abc": "HABC mean < ABC", "habc_sd_below_abc": "HABC SD < ABC"}
        keys = [k for k in names if any(k in c for c in checks.values())]
        rows = [[case] + [("yes" if c[k] else "**no**") if k in c else "–" for k in keys]
                for case, c in checks.items()]
        lines += [f"Claims checked ({label}):", ""]
        lines += _table(["case", *[names[k] for k in keys]], rows)
        lines.append("")
    for name, caption in (("convergence", "Fig. 4: mean convergence"), ("sd", "Fig. 5: SD per case"),
                          ("paths", "Fig. 6: best paths")):
        key = f"{name}:{label}"
        if key in figures:
            lines += [f"![{caption} ({label})]({figures[key]})", ""]
    return lines
