"""From result rows to the bench's figures of merit (the content of ``summary.json``).

Lengths are summarised over the *feasible* runs of a group (an infeasible path cuts through an
obstacle and would look short); the share of feasible runs is reported beside them. SD is the
sample standard deviation (ddof = 1) of the best length over runs, the usual reading of the
paper's "standard deviation" (its Eq. 11, |Ava. PL - PL|, is a per-run deviation).
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from functools import lru_cache
from importlib import resources

import numpy as np

WITHIN_OPTIMUM = 0.02  # the claim checked: HABC's mean length within 2 % of the exact optimum
SD_OF_OPTIMUM = 0.01  # ... with an SD under 1 % of the optimum


@lru_cache(maxsize=1)
def paper_results() -> dict:
    """The paper's Table 1 and Table 2 with their citation (habc_mission/data/paper_results.json)."""
    text = resources.files("habc_mission.data").joinpath("paper_results.json").read_text()
    return json.loads(text)


def group_stats(rows: list[dict], optimum_m: float | None) -> dict:
    lengths = np.array([r["length_m"] for r in rows if r["feasible"]], dtype=float)
    runtimes = np.array([r["runtime_s"] for r in rows], dtype=float)
    converge = [r["cycles_to_converge"] for r in rows if r["cycles_to_converge"] is not None]
    n = len(rows)
    stats = {
        "runs": n,
        "feasible": int(lengths.size),
        "share_feasible": lengths.size / n if n else math.nan,
        "min_m": float(lengths.min()) if lengths.size else math.nan,
        "mean_m": float(lengths.mean()) if lengths.size else math.nan,
        "sd_m": float(lengths.std(ddof=1)) if lengths.size > 1 else (0.0 if lengths.size else math.nan),
        "median_runtime_s": float(np.median(runtimes)) if n else math.nan,
        "median_cycles_to_converge": float(np.median(converge)) if converge else None,
        "share_restarted": sum(1 for r in rows if r.get("restarts")) / n if n else math.nan,
    }
    unshortened = [r["unshortened_length_m"] for r in rows if r["feasible"]]
    stats["mean_unshortened_m"] = float(np.mean(unshortened)) if unshortened else math.nan
    if optimum_m:
        stats["mean_over_optimum"] = stats["mean_m"] / optimum_m
        stats["sd_over_optimum"] = stats["sd_m"] / optimum_m
    else:
        stats["mean_over_optimum"] = stats["sd_over_optimum"] = math.nan
    return stats


def summarise(rows: list[dict], *, cases: list[str], variants: list, algorithms: list[str],
              paper_map: bool = True) -> dict:
    """Statistics per variant, case and algorithm, the exact optimum of each case, the checks of
    the paper's claims, and (on the paper's map) the comparison with the paper's tables."""
    by_group: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        by_group[(row["variant"], row["case"], row["algorithm"])].append(row)
    optimum = {}
    for row in rows:
        if row["algorithm"] == "exact" and row["feasible"]:
            optimum[(row["margin_m"], row["case"])] = row["length_m"]

    out_variants = []
    for variant in variants:
        block = {"label": variant.label, "margin_m": variant.margin_m, "shortcut": variant.shortcut,
                 "overrides": dict(variant.overrides), "cases": {}}
        exact_label = variant.base.label
        for case in cases:
            opt = optimum.get((variant.margin_m, case))
            entry = {"optimum_m": opt, "algorithms": {}}
            for algorithm in algorithms:
                label = exact_label if algorithm == "exact" else variant.label
                group = by_group.get((label, case, algorithm))
                if group:
                    entry["algorithms"][algorithm] = group_stats(group, opt)
            block["cases"][case] = entry
        block["checks"] = claim_checks(block)
        block["overall"] = overall(block, algorithms)
        out_variants.append(block)
    return {"variants": out_variants,
            "paper_comparison": paper_comparison(out_variants, cases) if paper_map else None}


def claim_checks(block: dict) -> dict:
    """Per case: is HABC within 2 % of the optimum with SD < 1 %, and better than ABC in mean and SD?"""
    checks = {}
    for case, entry in block["cases"].items():
        habc, abc = entry["algorithms"].get("habc"), entry["algorithms"].get("abc")
        if not habc:
            continue
        check = {
            "habc_within_2pct": bool(habc["mean_over_optimum"] <= 1 + WITHIN_OPTIMUM),
            "habc_sd_under_1pct": bool(habc["sd_over_optimum"] < SD_OF_OPTIMUM),
        }
        if abc:
            check["habc_mean_below_abc"] = bool(habc["mean_m"] < abc["mean_m"])
            check["habc_sd_below_abc"] = bool(habc["sd_m"] < abc["sd_m"])
        checks[case] = check
    return checks


def overall(block: dict, algorithms: list[str]) -> dict:
    """Per algorithm over all cases: mean and worst ratio to the optimum, feasible share, time."""
    result = {}
    for algorithm in algorithms:
        groups = [e["algorithms"][algorithm] for e in block["cases"].values()
                  if algorithm in e["algorithms"]]
        if not groups:
            continue
        ratios = [g["mean_over_optimum"] for g in groups if math.isfinite(g["mean_over_optimum"])]
        sds = [g["sd_over_optimum"] for g in groups if math.isfinite(g["sd_over_optimum"])]
        runs = sum(g["runs"] for g in groups)
        result[algorithm] = {
            "cases": len(groups),
            "mean_over_optimum": float(np.mean(ratios)) if ratios else math.nan,
            "worst_over_optimum": float(np.max(ratios)) if ratios else math.nan,
            "mean_sd_over_optimum": float(np.mean(sds)) if sds else math.nan,
            "share_feasible": sum(g["feasible"] for g in groups) / runs if runs else math.nan,
            "share_restarted": sum(g["share_restarted"] * g["runs"] for g in groups) / runs
            if runs else math.nan,
            "median_runtime_s": float(np.median([g["median_runtime_s"] for g in groups])),
        }
    return result


def comparison_variant(variants: list[dict]) -> dict | None:
    """The variant compared with the paper: margin 0 (the paper's own setting), no shortcut pass
    if it was run (the paper has none), no sweep overrides."""
    candidates = [v for v in variants if v["margin_m"] == 0 and not v["overrides"]]
    candidates.sort(key=lambda v: v["shortcut"])
    return candidates[0] if candidates else None


def _reduction_pct(abc: float, habc: float) -> float:
    return (abc - habc) / abc * 100 if abc else math.nan


def paper_comparison(variants: list[dict], cases: list[str]) -> dict | None:
    chosen = comparison_variant(variants)
    if chosen is None:
        return None
    paper = paper_results()["table1"]["cases"]
    table2 = paper_results()["table2"]["cases"]
    out = {"variant": chosen["label"], "cases": {}}
    for case in cases:
        if case not in paper:
            continue
        ours = chosen["cases"][case]["algorithms"]
        theirs = paper[case]
        item = {
            "paper": {
                "abc_mean_m": theirs["abc"]["mean_m"], "habc_mean_m": theirs["habc"]["mean_m"],
                "abc_sd_m": theirs["abc"]["sd_m"], "habc_sd_m": theirs["habc"]["sd_m"],
                "habc_min_m": theirs["habc"]["min_m"], "abc_min_m": theirs["abc"]["min_m"],
                "mean_reduction_pct": _reduction_pct(theirs["abc"]["mean_m"], theirs["habc"]["mean_m"]),
                "sd_reduction_pct": _reduction_pct(theirs["abc"]["sd_m"], theirs["habc"]["sd_m"]),
                "lahc_min_m": table2.get(case, {}).get("lahc"),
            },
            "optimum_m": chosen["cases"][case]["optimum_m"],
        }
        if "abc" in ours and "habc" in ours:
            item["ours"] = {
                "abc_mean_m": ours["abc"]["mean_m"], "habc_mean_m": ours["habc"]["mean_m"],
                "abc_sd_m": ours["abc"]["sd_m"], "habc_sd_m": ours["habc"]["sd_m"],
                "mean_reduction_pct": _reduction_pct(ours["abc"]["mean_m"], ours["habc"]["mean_m"]),
                "sd_reduction_pct": _reduction_pct(ours["abc"]["sd_m"], ours["habc"]["sd_m"]),
            }
        out["cases"][case] = item
    return out


def sweep_table(summary: dict) -> list[dict]:
    """One line per swept combination and algorithm (variants with overrides only)."""
    lines = []
    for block in summary["variants"]:
        if not block["overrides"]:
            continue
        for algorithm, o in block["overall"].items():
            if algorithm == "exact":
                continue
            lines.append({"variant": block["label"], "algorithm": algorithm, **o})
    return lines
