"""README.md is a quick start a newcomer reads in minutes: at most 150 lines, the two set-up
commands, and every table of measured numbers with the date it was measured and the command
that made it (in the paragraph just above the table)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")


def _tables(text: str) -> list[tuple[str, list[str]]]:
    """(the paragraph above, the rows) of every markdown table."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        if lines[i].startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            k = i - 1
            while k >= 0 and not lines[k].strip():
                k -= 1
            start = k
            while start >= 0 and lines[start].strip():
                start -= 1
            blocks.append((" ".join(lines[start + 1:k + 1]), lines[i + 2:j]))
            i = j
        else:
            i += 1
    return blocks


def _measured(rows: list[str]) -> bool:
    """A table of measured numbers: a cell with a decimal number (a value, not a name)."""
    return any(re.search(r"\|[^|]*\d+\.\d+[^|]*\|", row) for row in rows)


def test_the_readme_is_short_and_names_the_two_commands():
    assert len(README.splitlines()) <= 150
    assert "make demo" in README and "make test" in README


def test_every_measured_table_states_its_date_and_command():
    tables = [(above, rows) for above, rows in _tables(README) if _measured(rows)]
    assert tables, "the headline results table"
    for above, _ in tables:
        assert DATE.search(above), above
        assert re.search(r"`[^`]*(decm-mj|python|benchmarks/)[^`]*`", above), above


def test_the_headline_numbers_are_the_reference_flights():
    """The README's min-norm rows are the reference flights' recorded cost and final error."""
    import json

    reference = json.loads((ROOT / "tests" / "data" / "reference_flights.json").read_text())
    rows = {r.split("|")[1].strip() + "/" + r.split("|")[2].strip(): r
            for _, table in _tables(README) for r in table}
    for task in ("task1", "task2", "task3"):
        for law, name in (("min-norm", f"de-ccm-{task}"), ("cancel", f"cancel-{task}")):
            row = rows[f"{task}/{law}"]
            summary = reference[name]["summary"]
            assert f"{summary['cost_J']:.2f}" in row, (row, summary)
            final_mm = summary["final_position_error_m"] * 1e3
            cell = row.split("|")[5]
            assert abs(float(cell.split()[0]) - final_mm) <= 0.05 + 0.01 * final_mm, (row, final_mm)
