"""docs/architecture.md stays true to the package: its table of subpackages lists exactly the
modules each subpackage has (with the layer the layer test declares), and its table of heavy
libraries names exactly the modules that import each library."""

from __future__ import annotations

import ast
import fnmatch
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("layer_test",
                                              ROOT / "tests" / "test_architecture.py")
_layer_test = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_layer_test)
LAYERS = _layer_test.LAYERS
DOC = (ROOT / "docs" / "architecture.md").read_text()
PACKAGE = ROOT / "decm_mj"
HEAVY = ("mujoco", "dm_control", "rerun", "gymnasium", "duckdb", "cvxpy", "torch", "casadi",
         "numba", "matplotlib", "ray", "pyarrow")


def _table(heading: str) -> list[list[str]]:
    """The rows (cells) of the first table after a '## heading' line."""
    section = DOC.split(f"## {heading}", 1)[1]
    rows = []
    for line in section.splitlines()[1:]:
        if line.startswith("## "):
            break
        if line.startswith("|") and not set(line) <= set("|-: "):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows[1:]  # without the header


def _names(cell: str) -> list[str]:
    """Module names of a cell: `a`, `b/` (`c`, `d`) -> a, b/c, b/d; `report*` stays a
    pattern; text in parentheses that is not such a group is ignored."""
    names = []
    for prefix, group in re.findall(r"`([\w/]+/)` \(([^)]*)\)", cell):
        names += [prefix + n for n in re.findall(r"`([\w*]+)`", group)]
    rest = re.sub(r"`[\w/]+/` \([^)]*\)", "", cell)
    rest = re.sub(r"\((?:[^()]|`[^`]*`)*\)", "", rest)  # other remarks in parentheses
    names += re.findall(r"`([\w/*]+)`", rest)
    return names


def _modules(subpackage: str) -> set[str]:
    base = PACKAGE / subpackage
    return {p.relative_to(base).with_suffix("").as_posix() for p in base.rglob("*.py")
            if p.name != "__init__.py"}


SUBPACKAGES = sorted(k for k in LAYERS if (PACKAGE / k).is_dir())


def test_the_subpackage_table_lists_every_module_with_its_layer():
    rows = {r[0].strip("`").rstrip("/"): r for r in _table("What each subpackage holds")}
    assert set(SUBPACKAGES) <= set(rows), sorted(set(SUBPACKAGES) - set(rows))
    for sub in SUBPACKAGES:
        _, layer, modules, _ = rows[sub]
        assert int(layer) == LAYERS[sub], sub
        listed = _names(modules)
        actual = _modules(sub)
        covered = {m for m in actual if any(fnmatch.fnmatch(m, p) for p in listed)}
        assert covered == actual, f"{sub}/: not in docs/architecture.md: {sorted(actual - covered)}"
        unknown = [p for p in listed if not any(fnmatch.fnmatch(m, p) for m in actual)]
        assert not unknown, f"{sub}/: docs/architecture.md names missing modules {unknown}"


def test_the_top_level_row_lists_the_top_level_modules():
    rows = {r[0]: r for r in _table("What each subpackage holds")}
    listed = set(_names(rows["top level"][2]))
    actual = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__", "cli"}
    assert listed == actual


def _importers(library: str) -> set[str]:
    found = set()
    for path in [*PACKAGE.rglob("*.py"), *(ROOT / "tasks").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            if any(n == library or n.startswith(library + ".") for n in names):
                rel = path.relative_to(PACKAGE if PACKAGE in path.parents else ROOT)
                found.add(rel.with_suffix("").as_posix())
                break
    return found


@pytest.mark.parametrize("library", HEAVY)
def test_the_heavy_library_table_names_exactly_its_importers(library):
    rows = {r[0]: r for r in _table("Where the heavy libraries are imported")}
    assert library in rows, f"docs/architecture.md has no row for {library}"
    listed = {n for n in _names(rows[library][1]) if "/" in n}
    assert listed == _importers(library), library


def test_the_name_parser_expands_groups():
    assert _names("`simulation/` (`loop`, `mjcf`), `suite/quad2d` (inside `f`)") == [
        "simulation/loop", "simulation/mjcf", "suite/quad2d"]
