"""Every relative link in README.md and docs/*.md resolves to a file or folder of the
repository (anchors are not checked; web links are not followed)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
#: [text](target) and ![alt](target); the target up to a space, ')' or '#'
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s#]+)(?:#[^)\s]*)?(?:\s+\"[^\"]*\")?\)")


def _relative_links(page: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # code blocks hold no links
    return [t for t in LINK.findall(text) if not re.match(r"[a-z][a-z0-9+.-]*:", t)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    broken = [t for t in _relative_links(page) if not (page.parent / t).exists()]
    assert broken == [], f"{page.relative_to(ROOT)}: broken links {broken}"


def test_the_link_pattern_finds_links():
    sample = ROOT / "docs" / "api.md"
    assert "run-contract.md" in _relative_links(sample)


def test_the_package_docstring_names_an_existing_api_page():
    import decm_mj

    pages = re.findall(r"docs/[\w.-]+\.md", decm_mj.__doc__)
    assert pages and all((ROOT / p).is_file() for p in pages)


def test_the_api_page_runs(tmp_path, monkeypatch):
    """The Python blocks of docs/api.md run in order (its one output folder in tmp_path)."""
    monkeypatch.setenv("MUJOCO_GL", "egl")
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 5
    namespace: dict = {}
    for block in blocks:
        exec(block.replace('"runs/python"', repr(str(tmp_path / "python"))), namespace)
    assert namespace["run"].summary["status"] == "ok"
    assert (tmp_path / "python" / "summary.json").is_file()
