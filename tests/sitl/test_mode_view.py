"""The flight modes see the vehicle through two narrow protocols (sitl/modes.py): the guidance
pieces a ``Body``, the modes a ``ModeContext``. The vehicle must satisfy both, and the modes may
use nothing else of it; what differs between autopilots is read from the personality, never
decided by comparing its name."""
from __future__ import annotations

import ast
import inspect
from dataclasses import fields
from pathlib import Path

import pytest

from sitl import modes, personality
from sitl.modes import Body, ModeContext
from sitl.vehicle import Vehicle

SITL = Path(modes.__file__).parent
PIECES = ("Hold", "Fly", "Takeoff", "Land", "ReturnToLaunch", "_Velocity", "_speed_towards")


def _members(protocol: type) -> set[str]:
    names: set[str] = set()
    for cls in protocol.__mro__:
        if cls in (object,) or cls.__module__ == "typing":
            continue
        names |= set(getattr(cls, "__annotations__", {}))
        names |= {n for n in vars(cls) if not n.startswith("_")}
    return names


def _vehicle_uses(node: ast.AST) -> list[tuple[str, int]]:
    """(member, line) for every ``v.X`` and ``self.v.X`` inside ``node``."""
    used = []
    for sub in ast.walk(node):
        if not isinstance(sub, ast.Attribute):
            continue
        base = sub.value
        if (isinstance(base, ast.Name) and base.id == "v") or (
                isinstance(base, ast.Attribute) and base.attr == "v"
                and isinstance(base.value, ast.Name) and base.value.id == "self"):
            used.append((sub.attr, sub.lineno))
    return used


def _personality_uses(node: ast.AST) -> list[tuple[str, int]]:
    return [(sub.attr, sub.lineno) for sub in ast.walk(node)
            if isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Attribute)
            and sub.value.attr == "personality"]


def _definitions() -> dict[str, ast.AST]:
    tree = ast.parse((SITL / "modes.py").read_text())
    return {n.name: n for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}


@pytest.mark.parametrize("autopilot", sorted(personality.PERSONALITIES))
def test_the_vehicle_satisfies_both_views(autopilot):
    v = Vehicle(personality.get(autopilot), now=lambda: 0.0, home=(47.0, 8.0, 500.0, 0.0))
    assert isinstance(v, Body) and isinstance(v, ModeContext)
    assert _members(Body) <= _members(ModeContext)
    assert len(_members(ModeContext)) < 30  # narrow: the vehicle has several times as many


def test_guidance_pieces_use_only_the_body():
    allowed = _members(Body)
    defs = _definitions()
    for name in PIECES:
        extra = [(m, line) for m, line in _vehicle_uses(defs[name]) if m not in allowed]
        assert not extra, f"{name} uses vehicle members outside Body: {extra}"


def test_modes_use_only_the_mode_context():
    allowed = _members(ModeContext)
    mode_classes = [n for n, cls in inspect.getmembers(modes, inspect.isclass)
                    if issubclass(cls, modes.Mode) and cls.__module__ == modes.__name__]
    assert {"AutoMode", "HoldMode", "RtlMode", "LandMode", "TakeoffMode"} <= set(mode_classes)
    defs = _definitions()
    for name in mode_classes:
        extra = [(m, line) for m, line in _vehicle_uses(defs[name]) if m not in allowed]
        assert not extra, f"{name} uses vehicle members outside ModeContext: {extra}"


def test_modes_do_not_import_the_vehicle():
    tree = ast.parse((SITL / "modes.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "sitl.vehicle" not in imported


def test_personality_fields_read_by_the_flight_code_exist():
    known = {f.name for f in fields(personality.Personality)} | {"limits", "mode_name", "mission_first_seq", "physics_gains"}
    for module in ("modes.py", "vehicle.py", "commands.py", "telemetry.py", "fuzz.py"):
        tree = ast.parse((SITL / module).read_text())
        unknown = [(m, line) for m, line in _personality_uses(tree) if m not in known]
        assert not unknown, f"{module} reads personality fields that do not exist: {unknown}"


def test_no_code_in_sitl_branches_on_the_autopilot_name():
    """``personality.name == "px4"`` hides a difference; a named field says what it is."""
    for path in sorted(SITL.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.Compare):
                continue
            sides = [node.left, *node.comparators]
            if any(isinstance(s, ast.Attribute) and s.attr == "name"
                   and isinstance(s.value, ast.Attribute) and s.value.attr in ("personality", "behaviour")
                   for s in sides):
                pytest.fail(f"{path.name}:{node.lineno} compares the personality's name")
