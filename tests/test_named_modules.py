"""Every ``decm_mj.x.y`` that a docstring, a message or a documentation page names exists:
a module of the package, or an attribute of one (a function, a class, a constant). A module
that moves or a name that is renamed shows here, not in a user's traceback."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "decm_mj"
#: A dotted name of the package (``decm_mj.x``, ``decm_mj.x.y``, ...), not a path.
NAME = re.compile(r"(?<![\w/.])decm_mj(?:\.[A-Za-z_]\w*)+")


def _strings(path: Path):
    """(line, text) of every string constant of a module: docstrings, messages, help."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


def _named() -> dict[str, list[str]]:
    """{dotted name: [where it is named]} over the package's strings and the docs."""
    found: dict[str, list[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        for line, text in _strings(path):
            for name in NAME.findall(text):
                found.setdefault(name, []).append(f"{path.relative_to(ROOT)}:{line}")
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for i, line in enumerate(path.read_text().splitlines(), 1):
            for name in NAME.findall(line):
                found.setdefault(name, []).append(f"{path.relative_to(ROOT)}:{i}")
    return found


def resolves(name: str) -> bool:
    """Whether ``name`` is a module of the package, an attribute reached from one, or a
    plugin entry-point group (:data:`decm_mj.plugins.ENTRY_POINT_GROUPS`)."""
    from decm_mj.plugins import ENTRY_POINT_GROUPS

    if name in ENTRY_POINT_GROUPS.values():
        return True
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_the_pattern_finds_dotted_names_only():
    assert NAME.findall("see decm_mj.a.b_c() and `decm_mj.x`, not decm_mj/data/x.npz") == [
        "decm_mj.a.b_c", "decm_mj.x"]
    assert resolves("decm_mj.experiments.resolve.resolve")
    assert resolves("decm_mj.tasks")  # the task plugins' entry-point group
    for old in ("decm_mj.trajectory", "decm_mj.callback", "decm_mj.rollout", "decm_mj.delay"):
        assert not resolves(old), old  # the flat layout of old


def test_every_named_module_and_attribute_exists():
    missing = {name: where for name, where in _named().items() if not resolves(name)}
    assert not missing, "\n".join(f"{n}: {', '.join(w[:3])}" for n, w in sorted(missing.items()))
