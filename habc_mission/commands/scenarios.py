"""``habc-mission scenarios``: list the bundled scenarios and their cases."""
from __future__ import annotations

import json

from ..scenario import PAPER_SCENARIO, bundled_scenarios, load_scenario


def register(subparsers) -> None:
    parser = subparsers.add_parser("scenarios", help="list the bundled scenarios and their cases",
                                   description=__doc__.splitlines()[0].strip("`"))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args) -> int:
    scenarios = [load_scenario(path) for path in bundled_scenarios().values()]
    if args.json:
        print(json.dumps({s.name: {
            "description": s.description, "file": s.source, "margin_m": s.margin_m,
            "bounds": [list(s.bounds_min), list(s.bounds_max)],
            "obstacles": [o.name for o in s.obstacles],
            "cases": {c.id: {"start": list(c.start), "goal": list(c.goal)} for c in s.cases},
        } for s in scenarios}, indent=2))
        return 0
    for s in scenarios:
        print(f"{s.name}: {s.description}")
        print(f"  {len(s.obstacles)} obstacles, bounds {list(s.bounds_min)}..{list(s.bounds_max)} m, "
              f"margin {s.margin_m:g} m  ({s.source})")
        for c in s.cases:
            print(f"  {c.id:<20} start ({c.start[0]:g}, {c.start[1]:g})  goal ({c.goal[0]:g}, {c.goal[1]:g})")
    print(f"Use: habc-mission plan --scenario NAME --case ID  (cases of {PAPER_SCENARIO!r} also as "
          f"--scenario case1)")
    return 0
