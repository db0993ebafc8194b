"""``README.md`` and ``claims.json`` of a ``decm-mj paper`` results directory.

:func:`write_report` turns the run records (``index.json``) and the claims' outcomes into:

* ``figures/*.png`` (each study's figures, drawn by
  :func:`decm_mj.experiments.paper.figures.draw_figures`);
* ``tables/*.csv`` and the same tables in markdown inside ``README.md`` (each study's
  tables, then those over all studies, :mod:`decm_mj.experiments.paper.tables`);
* ``claims.json`` and ``README.md`` (claims with outcomes and numbers, figures, tables,
  runs that failed or were skipped, and the index of every run directory).

Every number in the generated text is computed from the records and the suite's meta data;
investigations of the findings live in ``docs/findings.md`` and are only pointed to.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

from decm_mj.experiments.paper.figures import draw_figures
from decm_mj.experiments.paper.records import STATUSES, TRANSIENT_S, RunRecord
from decm_mj.experiments.paper.studies import STUDIES
from decm_mj.experiments.paper.study import ClaimResult, StudyRegistry
from decm_mj.experiments.paper.tables import (
    PRESENTATION_ORDER,
    Table,
    cell,
    general_tables,
    md_cell,
)
from decm_mj.fileio import atomic_write
from decm_mj.simulation.summary import ENERGY_FLOOR

#: The figures of every study of the suite, in presentation order.
FIGURES = STUDIES.figures()


def make_figures(results_dir: str | os.PathLike, records: Sequence[RunRecord], rate: float,
                 studies: StudyRegistry = STUDIES) -> dict[str, str | None]:
    """Draw every study's figures into ``results_dir/figures`` (see
    :func:`~decm_mj.experiments.paper.figures.draw_figures`)."""
    return draw_figures(results_dir, records, rate, studies.figures())


def build_tables(records: Sequence[RunRecord], studies: StudyRegistry = STUDIES
                 ) -> list[Table]:
    """Every study's tables, then the tables over all studies."""
    return [*studies.tables(records), *general_tables(records)]


# ------------------------------------------------------------------ README
def _claims_markdown(claims: Sequence[ClaimResult]) -> str:
    lines = ["| id | claim | source | criterion | outcome | numbers |",
             "|---|---|---|---|---|---|"]
    for c in claims:
        cells = [c.claim_id, c.text, c.source, c.criterion, f"**{c.outcome_text}**", c.numbers]
        lines.append("| " + " | ".join(md_cell(x) for x in cells) + " |")
    return "\n".join(lines) + "\n"


#: Where the claims that are not (fully) reproduced are investigated. The outcomes above
#: are computed from this suite's records; the investigations are a maintained page, so the
#: generated text points to it instead of repeating any of its measurements.
FINDINGS_PAGE = "docs/findings.md"
_INVESTIGATIONS = (
    f"Investigations of the claims that are not (fully) reproduced, with the measurements "
    f"behind them, are in the project's `{FINDINGS_PAGE}`. The per-run diagnosis of this "
    "suite's failed runs is in the problems table below.\n")


def _suite_notes(meta: dict) -> list[str]:
    """Caveats that follow from the suite's configuration (e.g. the quick horizons): the
    studies whose parameters set a duration."""
    cfg = meta.get("config") or {}
    short = {}
    for name, params in cfg.get("studies") or ():
        duration = params.get("duration") if isinstance(params, dict) else None
        if duration is not None:
            short.setdefault(float(duration), []).append(name)
    return [f"Note: in this suite the {', '.join(names)} runs last {d:g} s (the full suite "
            "flies the plan's whole horizon), so outcomes on them can differ from the full "
            "suite's.\n" for d, names in short.items()]


def _artifact_notes(records) -> list[str]:
    """The learned-model artifacts the runs used (sha256 prefixes), flagging a learning case
    whose runs saw different files (a model retrained while the suite ran)."""
    hashes: dict[str, set[str]] = {}
    for r in records:
        prov = (r.summary or {}).get("provenance") or {}
        if r.settings.get("learning") != "none" and prov.get("learned_model_sha256"):
            hashes.setdefault(r.settings["learning"], set()).add(prov["learned_model_sha256"])
    if not hashes:
        return []
    parts = []
    for case in sorted(hashes, key=lambda c: PRESENTATION_ORDER.get(c, 99)):
        hs = sorted(h[:12] for h in hashes[case])
        parts.append(f"{case} {', '.join(hs)}" + (" (**inconsistent: the model changed "
                                                  "during the suite**)" if len(hs) > 1 else ""))
    return ["Learned models used (sha256): " + "; ".join(parts) + ".\n"]


def _header(meta: dict, records, claims, total_wall: float) -> list[str]:
    """The README's opening: how it was made, the counts, the claims' table."""
    counts = {s: sum(r.status == s for r in records) for s in STATUSES}
    outcomes: dict[str, int] = {}
    for c in claims:
        outcomes[c.outcome] = outcomes.get(c.outcome, 0) + 1
    cmd = "decm-mj paper --out <dir>" + (" --quick" if meta.get("suite") == "quick" else "")
    return [
        "# decm-mj: the paper's experiments\n",
        f"Produced by `{cmd}` (suite **{meta.get('suite')}**), started "
        f"{meta.get('started')}, {meta.get('jobs')} worker process(es) on "
        f"{meta.get('cpu_count')} cores.\n",
        f"**Total wall time: {total_wall:.1f} s ({total_wall / 60:.1f} min)** (flights and "
        f"plans {meta.get('runs_wall_time_s', float('nan')):.1f} s, of which plans "
        f"{meta.get('plans_wall_time_s', float('nan')):.1f} s; the rest figures and "
        "tables).\n",
        f"Runs: {len(records)} ({counts['ok']} ok, {counts['failed']} failed, "
        f"{counts['skipped']} skipped, {counts['error']} raised). Claims: " +
        ", ".join(f"{n} {v}" for v, n in outcomes.items()) + ".\n",
        "Every run directory below `runs/` holds `summary.json`, `rollout.npz` and (where "
        "recorded) `recording.rrd` (open with `rerun by-name/<name>/recording.rrd`). "
        "`index.json` holds every record (settings, summary, derived metrics); "
        "`claims.json` the claims' outcomes; `tables/` the CSV tables; `figures/` the PNGs.\n",
        *_suite_notes(meta),
        *_artifact_notes(records),
        "## Claims of the paper and of this testbed\n",
        "Outcomes are computed from the summaries by each study's claims "
        "(`decm_mj.experiments.paper.studies`; criteria in the table). A failed run is a "
        "result; \"undecided (n of m cases flew)\" means the criterion held on the cases that "
        "flew but some were not in this suite or were skipped; \"not checked\" that none flew "
        "(the reasons are given).\n",
        _claims_markdown(claims),
        _INVESTIGATIONS,
    ]


def _figures_and_tables(meta: dict, figures: dict, tables: list[Table], specs) -> list[str]:
    """The README's figures (a note for one not drawn), tables and the plans used."""
    out = ["## Figures\n"]
    for spec in specs:
        rel = figures.get(spec.file)
        if rel is None:
            out.append(f"- {spec.caption} ({spec.paper}): not drawn (its runs are missing).")
        elif rel.startswith("error"):
            out.append(f"- {spec.caption} ({spec.paper}): {rel}")
        else:
            out.append(f"- [{spec.caption}]({rel}) ({spec.paper})\n\n  ![{spec.file}]({rel})")
    out.append("\n## Tables\n")
    for t in tables:
        out.append(f"### {t.title}\n")
        if t.note:
            out.append(t.note + "\n")
        out.append(t.markdown())
        out.append(f"CSV: [tables/{t.name}.csv](tables/{t.name}.csv)\n")
    plans = meta.get("plans") or []
    if plans:
        out.append("### Plans used\n")
        out.append(Table("plans", "Plans", ("task", "learning", "margin", "status",
                                            "from cache", "wall [s]", "reason"),
                         tuple((p["task"], p["learning"], str(p["margin"]), p["status"],
                                cell(p.get("hit")), cell(p.get("wall_time_s"), "{:.1f}"),
                                p.get("reason") or "") for p in plans)).markdown())
    return out


#: The README's definitions of its columns.
_DEFINITIONS = (
    "## Definitions\n\n"
    "- *final err*: ||p - p*|| at the end of the run; *max err after 1 s* is "
    "summary.json's max_position_error_after_1s_m; "
    f"*after {TRANSIENT_S:g} s* is computed from "
    "rollout.npz.\n"
    "- *energy ratio*: max over control samples of E(t) / (E(0)(e^{-2 lambda t} + "
    f"{ENERGY_FLOOR:g})), excluding saturated samples and non-converged geodesics "
    "(docs/run-contract.md); <= 1 means the energy bound held.\n"
    f"- *mean / peak after {TRANSIENT_S:g} s*: Riemann energy statistics on the logged "
    f"samples with t - t0 >= {TRANSIENT_S:g} s (the start offsets make the first seconds "
    "a transient).\n"
    "- *crashed / flipped / diverged / controller_failed at t*: the flight's status "
    "(docs/run-contract.md, How a flight ends); the run ended early at t, reason in the "
    "problems table.\n")


def _readme(meta: dict, records, claims, figures: dict, tables: list[Table],
            total_wall: float, specs=FIGURES) -> str:
    out = [*_header(meta, records, claims, total_wall),
           *_figures_and_tables(meta, figures, tables, specs), _DEFINITIONS]
    return "\n".join(out) + "\n"


def write_report(results_dir: str | os.PathLike, records: Sequence[RunRecord],
                 claims: Sequence[ClaimResult], meta: dict, *, rate: float,
                 started_at: float | None = None, total_wall_s: float | None = None,
                 studies: StudyRegistry = STUDIES) -> float:
    """Write figures, tables (CSV), claims.json and README.md; returns the total wall time
    in s: since ``started_at`` (a time.perf_counter() value) if given, else
    ``total_wall_s`` (a rebuilt report keeps the original run's time), else 0."""
    root = Path(results_dir)
    figures = make_figures(root, records, rate, studies)
    tables = build_tables(records, studies)
    (root / "tables").mkdir(parents=True, exist_ok=True)
    for t in tables:
        atomic_write(root / "tables" / f"{t.name}.csv", t.csv())
    atomic_write(root / "claims.json", json.dumps([c.to_dict() for c in claims], indent=1))
    if started_at is not None:
        total = time.perf_counter() - started_at
    else:
        total = float(total_wall_s or 0.0)
    atomic_write(root / "README.md", _readme(meta, records, claims, figures, tables, total,
                                             studies.figures()))
    return total


__all__ = ["FIGURES", "FINDINGS_PAGE", "Table", "build_tables", "make_figures", "write_report"]
