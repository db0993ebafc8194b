"""Every relative link in README.md and docs/*.md resolves to a file or folder of the
repository, and a link's anchor into a Markdown page to one of its headings (web links are
not followed)."""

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


#: [text](page.md#anchor) and [text](#anchor): (page or "", anchor)
ANCHORED = re.compile(r"!?\[[^\]]*\]\(([^)\s#]*)#([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def heading_anchor(heading: str) -> str:
    """The anchor a Markdown renderer (GitHub's rule) gives a heading: link texts kept,
    lower case, every character but letters, digits, '_', '-' and spaces dropped, spaces
    to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def page_anchors(page: Path) -> set[str]:
    """The anchors of a page's headings; a repeated heading's get -1, -2, ... appended."""
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    seen: dict[str, int] = {}
    out = set()
    for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*\s*$", text, flags=re.M):
        anchor = heading_anchor(m.group(1))
        n = seen.get(anchor, 0)
        seen[anchor] = n + 1
        out.add(anchor if n == 0 else f"{anchor}-{n}")
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_anchors_name_a_heading_of_their_page(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    broken = []
    for target, anchor in ANCHORED.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):
            continue
        dest = page if target == "" else page.parent / target
        if dest.suffix == ".md" and dest.is_file() and anchor not in page_anchors(dest):
            broken.append(f"{target}#{anchor}")
    assert broken == [], f"{page.relative_to(ROOT)}: anchors naming no heading {broken}"


def test_heading_anchors_follow_the_renderers_rule(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Runtime assurance (`--supervisor on`)\n\n## Notes\n\n## Notes\n"
                    "```\n# not a heading\n```\n### See [the API](api.md), v2.1\n")
    assert page_anchors(page) == {"runtime-assurance---supervisor-on", "notes", "notes-1",
                                  "see-the-api-v21"}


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
