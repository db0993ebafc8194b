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
    "task_files": 0, "user_cache": 0, "numba_cache": 0,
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


MAX_FUNCTION_LINES = 100
#: Compiled numba kernels allowed to be longer, each with the measured cost of splitting it.
#: None today: solve_geodesic_kernel (149 lines) and energy_and_derivatives (109) were split
#: into @njit(inline="always") helpers at no measurable cost (warm-started D=12/N=15 solves in
#: one compiled loop, best of 7 x 4 alternating processes: 12.59 us per solve before and
#: after at 0.2 ms steps, 18.40 vs 18.45 us at 2 ms).
LONG_KERNELS: dict[str, str] = {}
#: Long functions waiting for a split (an entry that is no longer long fails the test below).
PENDING: set[str] = set()


def _function_lengths() -> dict[str, int]:
    """Lines (from ``def`` to the last line of the body) of every function and method in
    decm_mj, by qualified name (module.Class.function; nested functions count on their
    own)."""
    lengths: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}.{child.name}"
                if not isinstance(child, ast.ClassDef):
                    lengths[name] = child.end_lineno - child.lineno + 1
                visit(child, name)
            else:
                visit(child, prefix)

    for module, path in MODULES.items():
        visit(ast.parse(path.read_text(), str(path)), module)
    return lengths


FUNCTION_LINES = _function_lengths()


def test_no_function_over_100_lines():
    long = {name: n for name, n in FUNCTION_LINES.items() if n > MAX_FUNCTION_LINES}
    unexpected = {name: n for name, n in long.items()
                  if name not in LONG_KERNELS and name not in PENDING}
    assert unexpected == {}, f"functions over {MAX_FUNCTION_LINES} lines: {unexpected}"


def test_the_exceptions_are_still_needed():
    stale = sorted(name for name in (*LONG_KERNELS, *PENDING)
                   if FUNCTION_LINES.get(name, 0) <= MAX_FUNCTION_LINES)
    assert stale == [], f"no longer over {MAX_FUNCTION_LINES} lines (remove them): {stale}"


def test_the_long_kernels_are_compiled():
    for name in LONG_KERNELS:
        module, _, function = name.rpartition(".")
        source = MODULES[module].read_text()
        tree = ast.parse(source)
        node = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == function)
        decorators = [ast.unparse(d) for d in node.decorator_list]
        assert any(d.startswith(("numba.njit", "njit")) for d in decorators), (name, decorators)


def test_the_length_rule_sees_a_long_function(monkeypatch):
    monkeypatch.setitem(FUNCTION_LINES, "decm_mj.fake.too_long", MAX_FUNCTION_LINES + 1)
    with pytest.raises(AssertionError, match="too_long"):
        test_no_function_over_100_lines()
