"""The rerouted mission written back into its QGroundControl .plan document.

    reroute_plan_document(document, original, result) -> document

The legs' new waypoints go in as SimpleItems before the item objects of their end items (a new
doJumpId each, above every one in use, so the DO_JUMPs' doJumpId targets still name their items),
a moved item gets its new coordinates, the geofence becomes the mission's own fence and the
zones; every other item object is left as it was, so in Qt's layout its text does not change.
"""
from __future__ import annotations

import copy

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..errors import InputError
from ..mission.items import Mission
from ..missionfiles.qgc_plan import fence_json, item_sources, mission_table, simple_item_json
from .reroute import Reroute


def reroute_plan_document(document: dict, original: Mission, result: Reroute) -> dict:
    """The .plan ``document`` with the rerouted legs' waypoints as new SimpleItems before their end
    items (moved items' coordinates changed), every other item object untouched, and the geofence
    holding the mission's own fence and the zones."""
    sources = item_sources(original)
    if not sources:
        raise InputError("the .plan changed on reading; cannot keep its items as they are")
    doc = copy.deepcopy(document)
    table, _ = mission_table(doc)
    raw = table["items"]
    home_offset = 0 if original.autopilot == "ardupilot" else 1
    next_id = _max_jump_id(raw) + 1
    inserts: dict[int, list[dict]] = {}
    for seq, items in result.inserted.items():
        index = _json_index(sources, original, seq)
        new = []
        for item in items:
            new.append(simple_item_json(item, next_id, home_offset))
            next_id += 1
        inserts.setdefault(index, []).extend(new)
    for seq, (lat, lon) in result.moves.items():
        _move(raw, sources[seq], lat, lon)
    table["items"] = [obj for n, item in enumerate(raw) for obj in inserts.get(n, []) + [item]] \
        + inserts.get(len(raw), [])
    doc["geoFence"] = fence_json(result.mission.fence_items)
    return doc


def _json_index(sources: list[str], original: Mission, seq: int | None) -> int:
    """Index in ``mission.items`` before which a leg's new items go (the RTL's for seq None)."""
    if seq is None:
        seq = next(it.seq for it in original.items if it.command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    source = sources[seq]
    index = int(source.split("[", 1)[1].split("]", 1)[0])
    if " " in source:  # one of a complex item's generated items: only its first can get new items before it
        first = sources.index(source)
        if first != seq:
            raise InputError(f"item {seq} is one of the {source.split(' ', 1)[1]} {source.split(' ', 1)[0]}'s generated "
                             "items and its leg crosses a zone: QGroundControl generates those; move the "
                             "survey's area off the zone")
    return index


def _move(raw: list, source: str, lat: float, lon: float) -> None:
    if " " in source:
        raise InputError(f"{source}: a survey's generated item cannot be moved; edit the survey in QGroundControl")
    obj = raw[int(source.split("[", 1)[1].split("]", 1)[0])]
    if "coordinate" in obj:
        obj["coordinate"][0:2] = [lat, lon]
    else:
        obj["params"][4:6] = [lat, lon]


def _max_jump_id(value) -> int:
    """The largest doJumpId anywhere in the items (complex items' generated items included)."""
    if isinstance(value, dict):
        own = value.get("doJumpId") if isinstance(value.get("doJumpId"), int) else 0
        return max([own] + [_max_jump_id(v) for v in value.values()])
    if isinstance(value, list):
        return max([0] + [_max_jump_id(v) for v in value])
    return 0
