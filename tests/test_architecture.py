"""The package structure stays true: layers import only downward, no import cycles, small
modules. The layer table below is the one declaration of the layering (docs/architecture.md
explains it); imports inside functions count like top-level imports."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parent.parent / "decm_mj"

#: Layer of every first-level name under decm_mj; a module may import modules of its own
#: layer or lower. decm_mj/__init__.py (the public facade, lazy) is exempt.
LAYERS = {
    "params": 0, "types": 0, "fileio": 0, "geometry": 0, "version": 0, "plugins": 0,
    "task_files": 0,
    "dynamics": 1,
    "ccm": 2, "learning": 2,
    "geodesic": 3, "estimation": 3,
    "controllers": 4, "planning": 4,
    "simulation": 5,
    "recording": 6,
    "experiments": 7, "suite": 7,
    "commands": 8,
    "cli": 9,
}
MAX_LINES = 600
MAX_TOP_LEVEL_MODULES = 12


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def _imports(name: str, path: Path) -> set[str]:
    """Every decm_mj module that ``name`` imports, anywhere in its body."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [module] + [f"{module}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            if target in MODULES:
                found.add(target)
    found.discard(name)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> int | None:
    parts = name.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_every_first_level_name_has_a_layer():
    first = {name.split(".")[1] for name in MODULES if "." in name}
    assert first - set(LAYERS) == set(), "declare the layer of new modules and packages"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n != "decm_mj"))
def test_imports_point_downward(name):
    upward = {t: _layer(t) for t in GRAPH[name]
              if t != "decm_mj" and _layer(t) is not None and _layer(t) > _layer(name)}
    assert upward == {}, f"{name} (layer {_layer(name)}) imports higher layers: {upward}"
    assert "decm_mj" not in GRAPH[name], f"{name} imports the package facade decm_mj"


def test_no_import_cycle():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt):], nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name)


def test_the_checker_sees_a_cycle_and_an_upward_import(tmp_path, monkeypatch):
    a, b = "decm_mj.dynamics.fake_a", "decm_mj.ccm.fake_b"
    monkeypatch.setitem(GRAPH, a, {b})
    monkeypatch.setitem(GRAPH, b, {a})
    monkeypatch.setitem(MODULES, a, Path("a.py"))
    monkeypatch.setitem(MODULES, b, Path("b.py"))
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycle()
    with pytest.raises(AssertionError, match="imports higher layers"):
        test_imports_point_downward(a)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name):
    lines = MODULES[name].read_text().count("\n")
    assert lines <= MAX_LINES, f"{name} has {lines} lines (at most {MAX_LINES})"


def test_few_modules_at_the_top_level():
    top = [p.name for p in PACKAGE_DIR.glob("*.py") if p.name != "__init__.py"]
    assert len(top) <= MAX_TOP_LEVEL_MODULES, sorted(top)
