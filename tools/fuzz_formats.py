"""Fuzz the mission-file readers: mutated .plan and .waypoints texts into habc_mission.formats.

    python tools/fuzz_formats.py --count 100000 [--seed 1]     pure-Python mutation mode (no extra)
    python tools/fuzz_formats.py --atheris -runs=200000        coverage-guided (pip install -e .[fuzz])

Seeds: the missions of the paper's cases as habc-mission writes them (.plan for ArduPilot and PX4,
with geofence and rally points, and .waypoints). Mutations, one to three per input: a number
token replaced by a hostile one (NaN, null, Infinity, 1e309, 3.5e38, 2**31, -1, "x", true, [],
unicode digits), a JSON field set to a hostile value or removed, a list repeated past 65535
entries, nesting ten thousand deep, lines repeated, characters flipped, spans cut or repeated,
the text truncated. After each input the invariants of ``check`` hold: the reader returns a
Mission or raises one single-line InputError naming the source, nothing else escapes; an accepted
mission passes ``validate.mission_items``, every item packs as MISSION_ITEM_INT, and written and
read back it is the same mission. Prints the counts; exit 1 if any invariant broke.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import sys
import time
import traceback
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from habc_mission import formats, validate  # noqa: E402
from habc_mission.errors import InputError  # noqa: E402
from habc_mission.link.items import RALLY, MissionItem  # noqa: E402
from habc_mission.link.mission_protocol import compare_items  # noqa: E402

HOSTILE_JSON = ["NaN", "Infinity", "-Infinity", "null", "1e309", "-1e309", "3.5e38", "1e-320", "-0.0",
                "2147483648", "-2147483649", "65536", "-1", "0", "1e6", "99999999999999999999999999",
                '"x"', '""', "true", "false", "[]", "{}", '"\\u202e12"', '"\\uff11\\uff12"', "[[[[1]]]]"]
HOSTILE_TEXT = ["nan", "-nan", "inf", "-inf", "1e999", "3.5e38", "1e-320", "2147483648", "65536", "-1", "0",
                "x", "0x10", "1_0", "\u0663", "\uff11\uff12", "\u202e1", "", "1e", "--1", "+.", "NaN" * 20]
HOSTILE_VALUES = [None, float("nan"), float("inf"), -float("inf"), 1e309, 3.5e38, 2 ** 31, -1, 0, 10 ** 30,
                  "x", "", True, [], {}, [None] * 7, "\u202e", 1e-320]
_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


class InvariantBroken(AssertionError):
    """A reader did something a hostile file must never make it do."""


@dataclass
class Stats:
    inputs: int = 0
    accepted: int = 0
    refused: int = 0
    crashes: int = 0
    first_crash: str = ""
    kinds: dict = field(default_factory=dict)


def seed_corpus() -> list[tuple[str, str]]:
    """(format, text) of the missions habc-mission writes for a few paper cases."""
    from habc_mission import api
    from habc_mission.mission.items import plan_to_mission

    scenario = api.load("paper")
    corpus = []
    for case, autopilot, end in (("case1", "ardupilot", "land"), ("case4", "px4", "rtl"),
                                 ("case7", "ardupilot", "loiter")):
        plan = api.plan_case(scenario, case, algorithm="exact")
        mission = plan_to_mission(plan, scenario, autopilot=autopilot, end=end, fence=True)
        mission.rally_items = [MissionItem(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                   command=mavlink2.MAV_CMD_NAV_RALLY_POINT,
                                                   x=mission.items[-1].x, y=mission.items[-1].y, z=5.0,
                                                   mission_type=RALLY)]
        corpus.append(("plan", json.dumps(formats.mission_to_plan_json(mission), indent=4)))
        corpus.append(("waypoints", formats.mission_to_waypoints_text(mission)))
    return corpus


# --------------------------------------------------------------------------- mutations

def _hostile_token(rng: random.Random, kind: str) -> str:
    return rng.choice(HOSTILE_JSON if kind == "plan" else HOSTILE_TEXT)


def mutate_number(rng, kind, text):
    found = _NUMBER.search(text, rng.randrange(len(text) + 1)) or _NUMBER.search(text)
    if not found:
        return text
    a, b = found.span()
    return text[:a] + _hostile_token(rng, kind) + text[b:]


def mutate_json_field(rng, kind, text):
    try:
        document = json.loads(text)
    except (ValueError, RecursionError):
        return text
    containers = []

    def walk(node):
        if isinstance(node, (dict, list)) and len(containers) < 2000:
            containers.append(node)
            for child in (node.values() if isinstance(node, dict) else node):
                walk(child)
    walk(document)
    target = rng.choice(containers)
    keys = list(target) if isinstance(target, dict) else list(range(len(target)))
    if not keys:
        return text
    key = rng.choice(keys)
    roll = rng.random()
    if roll < 0.15 and isinstance(target, dict):
        del target[key]
    elif roll < 0.2 and isinstance(target[key], list) and target[key]:
        target[key] = target[key] * 2
    elif roll < 0.202 and isinstance(target[key], list) and target[key]:
        target[key] = target[key] * (70_000 // len(target[key]) + 1)  # past 65535 entries (rare: slow)
    else:
        target[key] = rng.choice(HOSTILE_VALUES)
    return json.dumps(document)


def mutate_nesting(rng, kind, text):
    depth = rng.choice((50, 1000, 10_000))
    return "[" * depth + text + "]" * rng.choice((0, depth))


def mutate_lines(rng, kind, text):
    lines = text.splitlines()
    if len(lines) < 2:
        return text
    i = rng.randrange(1, len(lines))
    roll = rng.random()
    if roll < 0.3:
        lines.insert(i, lines[i])  # a repeated line (its seq is out of order)
    elif roll < 0.5:
        del lines[i]
    elif roll < 0.505:
        lines = lines[:1] + lines[1:] * (70_000 // len(lines) + 1)  # past 65535 items
    else:
        fields = lines[i].split("\t")
        fields[rng.randrange(len(fields))] = _hostile_token(rng, kind)
        lines[i] = "\t".join(fields)
    return "\n".join(lines) + "\n"


def mutate_chars(rng, kind, text):
    if not text:
        return text
    roll = rng.random()
    i = rng.randrange(len(text))
    if roll < 0.4:
        return text[:i] + chr(rng.choice((0, 9, 10, 34, 44, 45, 46, 91, 93, 123, 125, 0x202E, 0xFFFD, 0x10FFFF)))\
            + text[i + 1:]
    if roll < 0.6:
        j = min(len(text), i + rng.randrange(1, 200))
        return text[:i] + text[j:]
    if roll < 0.8:
        j = min(len(text), i + rng.randrange(1, 200))
        return text[:j] + text[i:j] * rng.randrange(1, 5) + text[j:]
    return text[:i]


MUTATIONS = (mutate_number, mutate_number, mutate_json_field, mutate_json_field, mutate_nesting,
             mutate_lines, mutate_lines, mutate_chars)


def generate(rng: random.Random, corpus) -> tuple[str, str, str]:
    """(format, mutation names, text) of one hostile input."""
    kind, text = rng.choice(corpus)
    names = []
    for _ in range(rng.choice((1, 1, 2, 3))):
        mutation = rng.choice(MUTATIONS)
        if mutation in (mutate_json_field, mutate_nesting) and kind != "plan":
            mutation = mutate_lines
        text = mutation(rng, kind, text)
        names.append(mutation.__name__[len("mutate_"):])
    return kind, "+".join(names), text


# --------------------------------------------------------------------------- invariants

def read(kind: str, text: str):
    if kind == "plan":
        return formats.plan_text_to_mission(text, "fuzz.plan")
    return formats.waypoint_items_to_mission(formats.waypoint_items_from_text(text, "fuzz.waypoints"))


def check(kind: str, text: str) -> bool:
    """True if the reader accepted the input, False if it refused it with one InputError line;
    InvariantBroken for anything else."""
    try:
        mission = read(kind, text)
    except InputError as error:
        message = str(error)
        if "\n" in message or not message.startswith(f"fuzz.{kind}"):
            raise InvariantBroken(f"refusal is not one line naming the source: {message[:200]!r}") from None
        return False
    except Exception as error:  # the invariant: nothing but InputError escapes a reader
        raise InvariantBroken(f"{type(error).__name__}: {error}".splitlines()[0][:300]) from error
    lists = (mission.items, mission.fence_items, mission.rally_items)
    for items in lists:
        try:
            validate.mission_items(items)
        except InputError as error:
            raise InvariantBroken(f"accepted a mission the uploader refuses: {error}") from None
        for item in items:
            _pack(item)
    _round_trip(kind, mission)
    return True


_MAV = mavlink2.MAVLink(None)


def _pack(item) -> None:
    msg = _MAV.mission_item_int_encode(1, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
                                       item.param1, item.param2, item.param3, item.param4, item.x, item.y,
                                       item.z, item.mission_type)
    try:
        msg.pack(_MAV)
    except Exception as error:
        raise InvariantBroken(f"accepted item {item} does not pack: {error}") from None


def _round_trip(kind: str, mission) -> None:
    if kind == "plan":
        again = formats.plan_json_to_mission(json.loads(json.dumps(formats.mission_to_plan_json(mission))), "again")
        pairs = ((mission.items, again.items), (mission.fence_items, again.fence_items),
                 (mission.rally_items, again.rally_items))
    else:
        again = formats.waypoint_items_from_text(formats.mission_to_waypoints_text(mission), "again")
        pairs = ((mission.items, again),)
    for before, after in pairs:
        problems = compare_items(list(before), list(after))
        if problems:
            raise InvariantBroken(f"written and read back, the mission differs: {problems[:2]}")


# --------------------------------------------------------------------------- drivers

def run(count: int, seed: int) -> Stats:
    rng = random.Random(seed)
    corpus = seed_corpus()
    stats = Stats()
    for _ in range(count):
        kind, names, text = generate(rng, corpus)
        stats.inputs += 1
        stats.kinds[names] = stats.kinds.get(names, 0) + 1
        try:
            accepted = check(kind, text)
        except InvariantBroken as broken:
            stats.crashes += 1
            if not stats.first_crash:
                stats.first_crash = f"{kind} {names}: {broken}"
            continue
        stats.accepted += accepted
        stats.refused += not accepted
    return stats


def _atheris(argv: list[str]) -> None:
    try:
        import atheris
    except ImportError:
        sys.exit("atheris is not installed: pip install -e .[fuzz]  (or pip install atheris)")

    def test_one_input(data: bytes) -> None:
        if not data:
            return
        check("plan" if data[0] & 1 else "waypoints", data[1:].decode("utf-8", errors="replace"))

    atheris.instrument_all()
    atheris.Setup(argv, test_one_input)
    atheris.Fuzz()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--atheris" in argv:
        argv.remove("--atheris")
        _atheris([sys.argv[0]] + argv)
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=100_000, help="inputs (default 100000)")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    start = time.monotonic()
    try:
        stats = run(args.count, args.seed)
    except Exception:  # pragma: no cover - a bug of the harness itself
        traceback.print_exc()
        return 1
    top = ", ".join(f"{k} {v}" for k, v in sorted(stats.kinds.items(), key=lambda kv: -kv[1])[:8])
    print(f"inputs {stats.inputs}, accepted {stats.accepted}, refused with one line {stats.refused}, "
          f"crashes {stats.crashes}, {time.monotonic() - start:.1f} s; most frequent mutations: {top}")
    if stats.first_crash:
        print(f"  first crash: {stats.first_crash}")
    return 1 if stats.crashes else 0


if __name__ == "__main__":
    sys.exit(main())
