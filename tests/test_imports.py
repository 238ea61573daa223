"""The import graph of habc_mission/, sitl/ and mavwire/, read with ast (nothing is imported): no
cycles, no library module importing the CLI's habc_mission.commands, sitl/ independent of
habc_mission, and mavwire/ (what both sides share) importing neither."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("habc_mission", "sitl", "mavwire")
PENDING_CYCLES: list[list[str]] = []  # cycles known and being removed elsewhere (none now)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(path): path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def imported(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports when it runs (top level or inside functions; not under
    ``if TYPE_CHECKING:``): ``from .x import y`` counts as x.y when that is a module, else as x."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in _runtime_nodes(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:  # a name inside a module: the module
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _runtime_nodes(tree: ast.AST):
    """Every node but those under ``if TYPE_CHECKING:`` (imports for annotations only, never run)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def graph() -> dict[str, set[str]]:
    found = modules()
    known = set(found)
    return {name: imported(name, path, known) for name, path in found.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Each strongly connected component of more than one module (Tarjan), as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in edges.get(node, ()):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def _is_package_init(name: str, edges) -> bool:
    return any(other.startswith(name + ".") for other in edges)


def test_the_checker_finds_a_cycle_and_skips_type_checking_imports():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    tree = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import x\nelse:\n    import y\n")
    names = {alias.name for node in _runtime_nodes(tree) if isinstance(node, ast.Import) for alias in node.names}
    assert names == {"y"}


def test_no_import_cycles_in_habc_mission_or_sitl():
    edges = graph()
    # A package's __init__ re-exporting its modules is no cycle of the modules themselves:
    # count only module -> module edges, and __init__ -> its own submodules not at all.
    plain = {name: {t for t in targets if not (_is_package_init(t, edges) and name.startswith(t + "."))}
             for name, targets in edges.items()}
    assert [c for c in cycles(plain) if c not in PENDING_CYCLES] == []


def test_library_modules_do_not_import_the_command_line():
    cli = "habc_mission.commands"
    offenders = {name: sorted(t for t in targets if t == cli or t.startswith(cli + "."))
                 for name, targets in graph().items()
                 if name.startswith("habc_mission") and not name.startswith("habc_mission.commands")
                 and name != "habc_mission.cli"}
    assert {name: t for name, t in offenders.items() if t} == {}


def test_sitl_imports_nothing_from_habc_mission():
    offenders = {name: sorted(t for t in targets if t.split(".")[0] == "habc_mission")
                 for name, targets in graph().items() if name.split(".")[0] == "sitl"}
    assert {name: t for name, t in offenders.items() if t} == {}


def test_mavwire_imports_neither_side():
    offenders = {name: sorted(t for t in targets if t.split(".")[0] in ("habc_mission", "sitl"))
                 for name, targets in graph().items() if name.split(".")[0] == "mavwire"}
    assert {name: t for name, t in offenders.items() if t} == {}
