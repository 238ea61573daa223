"""``habc-mission show FILE [--out PNG]``: what a mission file would put on a vehicle, before it does.

Prints the expanded item list (complex items as the items they fly, DO_JUMP targets as seqs), the
fence zones and the rally points as tables; ``--out`` writes a PNG of the mission over its zones.
Reads every format ``upload`` reads. Exit 0, or 2 for a bad file."""
from __future__ import annotations

import math

from ..formats import read_mission_file
from ..missionfiles.common import GLOBAL_FRAMES
from ..missionfiles.qgc_plan import command_name, item_sources
from ..missionfiles.zones import fence_zones
from ..viz import save_mission_figure


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "show", help="print a mission file's items, fence and rally points (and draw them)",
        description="Read a mission file (.plan, .waypoints, .fen, .poly, .rally, .kml, .kmz) and print the "
                    "mission items it expands to, its fence zones and rally points, as they would be uploaded. "
                    "Exit codes: 0 shown, 2 bad input.")
    parser.add_argument("file", metavar="FILE", help="the mission file")
    parser.add_argument("--out", metavar="PNG", help="also draw the mission over its zones into PNG")
    parser.set_defaults(func=run)


def _number(value: float) -> str:
    return "NaN" if math.isnan(value) else f"{value:g}"


def _position(item) -> tuple[str, str]:
    if item.frame in GLOBAL_FRAMES:
        return f"{item.x / 1e7:.7f}", f"{item.y / 1e7:.7f}"
    return str(item.x), str(item.y)


def item_rows(mission) -> list[list[str]]:
    """One row per MISSION item: seq, command, frame, param1-4, lat/x, lon/y, alt/z, source."""
    sources = item_sources(mission)
    rows = []
    for n, it in enumerate(mission.items):
        lat, lon = _position(it)
        rows.append([str(it.seq), command_name(it.command), str(it.frame)]
                    + [_number(p) for p in (it.param1, it.param2, it.param3, it.param4)]
                    + [lat, lon, _number(it.z), sources[n] if n < len(sources) else ""])
    return rows


def zone_rows(mission) -> list[list[str]]:
    """One row per fence zone: kind, inclusion, vertices or radius, first vertex or centre."""
    rows = []
    for n, zone in enumerate(fence_zones(mission.fence_items)):
        if zone.kind == "polygon":
            where, size = zone.vertices_deg[0], f"{len(zone.vertices_deg)} vertices"
        elif zone.kind == "circle":
            where, size = zone.center_deg, f"radius {zone.radius_m:g} m"
        else:
            where, size = zone.center_deg, f"alt {zone.alt_m:g} m"
        use = "return point" if zone.kind == "return" else "inclusion" if zone.inclusion else "exclusion"
        rows.append([str(n), zone.kind, use, size, f"{where[0]:.7f}", f"{where[1]:.7f}"])
    return rows


def rally_rows(mission) -> list[list[str]]:
    return [[str(it.seq), f"{it.x / 1e7:.7f}", f"{it.y / 1e7:.7f}", _number(it.z)] for it in mission.rally_items]


def table(header: list[str], rows: list[list[str]]) -> str:
    """Columns padded to their widest cell; a column of numbers right-aligned, header included."""
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    right = [bool(rows) and all(_numeric(r[i]) for r in rows) for i in range(len(header))]

    def line(cells):
        return "  ".join(c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells, widths, right)).rstrip()

    return "\n".join([line(header)] + [line(r) for r in rows])


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def describe(mission, source: str) -> str:
    """The whole listing of one mission file."""
    counts = (f"{len(mission.items)} mission items, {len(fence_zones(mission.fence_items))} fence zones "
              f"({len(mission.fence_items)} items), {len(mission.rally_items)} rally points")
    parts = [f"{source}: {counts}"]
    if mission.items:
        parts.append(table(["seq", "command", "frame", "param1", "param2", "param3", "param4", "lat/x", "lon/y",
                            "alt/z", "from"], item_rows(mission)))
    if mission.fence_items:
        parts.append("fence\n" + table(["zone", "kind", "use", "size", "lat", "lon"], zone_rows(mission)))
    if mission.rally_items:
        parts.append("rally\n" + table(["seq", "lat", "lon", "alt"], rally_rows(mission)))
    return "\n".join(parts)


def run(args) -> int:
    mission = read_mission_file(args.file)
    print(describe(mission, args.file))
    if args.out:
        print(f"wrote {save_mission_figure(mission, args.out, title=args.file)}")
    return 0
