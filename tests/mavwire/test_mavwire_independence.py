"""mavwire is the neutral ground of the link and the emulator: it imports neither, and both use
its record, so an item the planner builds is the very type the emulator stores."""
from __future__ import annotations

import ast
from pathlib import Path

import mavwire
from habc_mission.link import connection
from habc_mission.link.items import MissionItem as LinkItem
from sitl import signing, transport
from sitl.mission_store import MissionItem as StoredItem

PACKAGE = Path(mavwire.__file__).parent


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_mavwire_imports_neither_side():
    for path in sorted(PACKAGE.glob("*.py")):
        assert not _imported_roots(path) & {"habc_mission", "sitl"}, path.name


def test_sitl_still_imports_nothing_of_habc_mission():
    for path in sorted(Path(transport.__file__).parent.glob("*.py")):
        assert "habc_mission" not in _imported_roots(path), path.name


def test_both_sides_share_one_record_and_one_key_derivation():
    assert LinkItem is StoredItem is mavwire.MissionItem
    assert connection.signing_key_from_passphrase("x") == signing.key_from_passphrase("x")
    assert connection.parse_connection("tcp:127.0.0.1:5760").port == transport.parse_endpoint("tcp:127.0.0.1:5760").port
