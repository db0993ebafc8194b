"""What the paper's tables share: :class:`Table` (CSV and README markdown), the cell
formats, the columns of a run (:data:`RUN_COLUMNS`) and the presentation order; each study
module holds its own table functions (records -> Table). :func:`general_tables` are the
tables over all studies (the certificate per controller, the failure classes, the runs that
did not complete, the index of every run).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.paper.evidence import (
    FAILURE_CLASSES,
    certificate_held,
    diagnosis,
    failure_class,
    status_text,
)
from decm_mj.experiments.paper.records import TRANSIENT_S, RunRecord
from decm_mj.learning import LEARNING_CASES


def md_cell(text: str) -> str:
    """A markdown table cell: pipes escaped, newlines removed."""
    return str(text).replace("|", "\\|").replace("\n", " ")



@dataclass(frozen=True)
class Table:
    """A titled table of rows (lists of already formatted cells)."""

    name: str
    title: str
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""

    def markdown(self) -> str:
        if not self.rows:
            return f"_{self.title}: no runs._\n"
        lines = ["| " + " | ".join(md_cell(h) for h in self.headers) + " |",
                 "|" + "|".join("---" for _ in self.headers) + "|"]
        lines += ["| " + " | ".join(md_cell(c) for c in row) + " |" for row in self.rows]
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(self.headers)
        w.writerows(self.rows)
        return buf.getvalue()



def cell(value, fmt: str = "{:.4g}") -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return fmt.format(value)
    return str(value)



def mm(value) -> str:
    return "" if value is None else f"{1e3 * float(value):.1f}"



def value_of(key: str) -> Callable[[RunRecord], object]:
    return lambda r: r.value(key)



def setting_of(key: str) -> Callable[[RunRecord], object]:
    return lambda r: r.settings.get(key)



def make_table(name, title, records, columns: Sequence[tuple[str, Callable, Callable | None]],
           note: str = "") -> Table:
    headers = tuple(h for h, _, _ in columns)
    rows = tuple(tuple((fmt or cell)(get(r)) for _, get, fmt in columns) for r in records)
    return Table(name, title, headers, rows, note)



RUN_COLUMNS = [
    ("status", status_text, None),
    ("cost J", value_of("cost_J"), lambda v: cell(v, "{:.1f}")),
    ("final err [mm]", value_of("final_position_error_m"), mm),
    ("max err after 1 s [mm]", lambda r: r.value("max_position_error_after_1s_m")
     if (r.value("simulated_s") or 0.0) >= 1.0 else None, mm),
    (f"max err after {TRANSIENT_S:g} s [mm]", value_of("position_error_after_transient_max_m"),
     mm),
    ("min clearance [mm]", value_of("min_clearance_m"), mm),
    ("collided", value_of("collided"), None),
    ("energy ratio", value_of("energy_bound_ratio_max"), None),
    ("saturated", value_of("saturated_samples"), None),
    ("EEB viol.", value_of("eeb_violations"), None),
    ("outside X [s]", value_of("certificate.hypotheses.H_X.time_outside_s"),
     lambda v: cell(v, "{:.2f}")),
    ("certificate", lambda r: {True: "held", False: "violated", None: "n/a"}[
        certificate_held(r)], None),
]



#: Rank of the known learning cases and controllers in tables (others sort after them).
PRESENTATION_ORDER = {**{c: i for i, c in enumerate(LEARNING_CASES)},
                      **{c: i for i, c in enumerate(CONTRACTION_CONTROLLERS)}}



def sort_key(value) -> tuple[int, float, str]:
    """Known names in presentation order, then other strings, numbers, None last."""
    if value is None:
        return (2, 0.0, "")
    if isinstance(value, str):
        return (0, float(PRESENTATION_ORDER.get(value, 99)), value)
    return (1, float(value), "")



def sorted_by(records, *keys):
    return sorted(records, key=lambda r: tuple(sort_key(r.settings.get(k)) for k in keys))



def certificate_table(records) -> Table:
    """On how many flights of each controller Theorem 1's promise held, was violated or could
    not be checked, with the median share of samples where its hypotheses held and the
    median time of the first violation."""
    rows = []
    flown = [r for r in records if r.status in ("ok", "failed")]
    for ctrl in sorted({r.settings.get("controller") for r in flown},
                       key=lambda c: PRESENTATION_ORDER.get(c, 99)):
        rs = [r for r in flown if r.settings.get("controller") == ctrl]
        held = [certificate_held(r) for r in rs]
        applicable = [v for v in (r.value("certificate.applicable_fraction") for r in rs)
                      if v is not None]
        first = [v for v in (r.value("certificate.conclusion.first_violation_s") for r in rs)
                 if v is not None]
        rows.append((str(ctrl), str(len(rs)), str(sum(h is True for h in held)),
                     str(sum(h is False for h in held)), str(sum(h is None for h in held)),
                     cell(float(np.median(applicable)) if applicable else None, "{:.3f}"),
                     cell(float(np.median(first)) if first else None, "{:.2f}")))
    return Table("certificate", "Theorem 1's promise (the certificate block) per controller",
                 ("controller", "flights", "held", "violated", "n/a",
                  "hypotheses held (median share)", "first violation (median, s)"),
                 tuple(rows),
                 "held: on every span of samples where the input was not saturated, the robust "
                 "Riemann energy condition and the estimation error bound held and the "
                 "geodesic converged, the energy decayed at the certified rate within the "
                 "floor and tolerance (docs/run-contract.md); n/a: no contraction rate, or "
                 "the hypotheses held on too few samples to check.")



def failure_summary(records) -> Table:
    """Failed runs per verdict, with their earliest and latest end times."""
    rows = []
    for cls in FAILURE_CLASSES:
        rs = [r for r in records if failure_class(r) == cls]
        if not rs:
            continue
        times = [r.value("end_time_s") for r in rs if r.value("end_time_s") is not None]
        rows.append((cls, str(len(rs)), cell(min(times) if times else None),
                     cell(max(times) if times else None),
                     ", ".join(sorted({r.groups[0] for r in rs})),
                     "; ".join(r.name for r in rs[:6]) + (" ..." if len(rs) > 6 else "")))
    return Table("failure_classes", "Why runs failed", ("class", "runs", "earliest [s]",
                                                        "latest [s]", "studies", "examples"),
                 tuple(rows), "the verdicts of docs/run-contract.md (How a flight ends): "
                 "crashed (an obstacle or the arena), flipped (|phi| >= pi/2), diverged, "
                 "controller_failed, error; the per-run diagnosis is in the problems table.")



def problem_table(records):
    rs = [r for r in records if r.status != "ok"]
    return make_table("problems", "Runs that failed, were skipped or raised", rs, [
        ("run", lambda r: r.name, None), ("status", lambda r: r.status, None),
        ("reason", lambda r: (r.reason or "").splitlines()[0] if r.reason else "", None),
        ("diagnosis", diagnosis, None)])



def index_table(records):
    return make_table("runs", "Every run (directory below this README)", records, [
        ("run", lambda r: f"[{r.name}]({r.directory})", None),
        ("studies", lambda r: ", ".join(r.groups), None), ("status", status_text, None),
        ("recording", lambda r: "yes" if (r.summary or {}).get("recording") else "no", None),
        ("wall [s]", lambda r: r.wall_time_s, lambda v: cell(v, "{:.1f}"))])



def general_tables(records: Sequence[RunRecord]) -> list[Table]:
    """The tables over all studies: the certificate per controller, the failure classes,
    the runs that did not complete and the index of every run directory."""
    return [certificate_table(records), failure_summary(records), problem_table(records),
            index_table(records)]


__all__ = ["PRESENTATION_ORDER", "RUN_COLUMNS", "Table", "cell", "certificate_table",
           "failure_summary", "general_tables", "index_table", "make_table", "md_cell", "mm",
           "problem_table", "setting_of", "sort_key", "sorted_by", "value_of"]
