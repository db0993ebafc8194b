"""The tables of a ``decm-mj paper`` results directory (CSV files and README markdown).

:class:`Table` and the table functions (records -> Table) of the studies (``studies_*.py``
name theirs); :func:`general_tables` are the tables over all studies (the certificate per
controller, the failure classes, the runs that did not complete, the index of every run).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.claim_helpers import (
    FAILURE_CLASSES,
    TASK_NAMES,
    certificate_held,
    diagnosis,
    failure_class,
    select,
    status_text,
)
from decm_mj.experiments.claim_helpers import first_flown as _one
from decm_mj.experiments.claim_helpers import mujoco_case as _mj
from decm_mj.experiments.records import TRANSIENT_S, RunRecord
from decm_mj.learning import LEARNING_CASES


# ------------------------------------------------------------------ tables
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


def _mm(value) -> str:
    return "" if value is None else f"{1e3 * float(value):.1f}"


def _value(key: str) -> Callable[[RunRecord], object]:
    return lambda r: r.value(key)


def _setting(key: str) -> Callable[[RunRecord], object]:
    return lambda r: r.settings.get(key)


def _table(name, title, records, columns: Sequence[tuple[str, Callable, Callable | None]],
           note: str = "") -> Table:
    headers = tuple(h for h, _, _ in columns)
    rows = tuple(tuple((fmt or cell)(get(r)) for _, get, fmt in columns) for r in records)
    return Table(name, title, headers, rows, note)


_RUN_COLUMNS = [
    ("status", status_text, None),
    ("cost J", _value("cost_J"), lambda v: cell(v, "{:.1f}")),
    ("final err [mm]", _value("final_position_error_m"), _mm),
    ("max err after 1 s [mm]", lambda r: r.value("max_position_error_after_1s_m")
     if (r.value("simulated_s") or 0.0) >= 1.0 else None, _mm),
    (f"max err after {TRANSIENT_S:g} s [mm]", _value("position_error_after_transient_max_m"),
     _mm),
    ("min clearance [mm]", _value("min_clearance_m"), _mm),
    ("collided", _value("collided"), None),
    ("energy ratio", _value("energy_bound_ratio_max"), None),
    ("saturated", _value("saturated_samples"), None),
    ("EEB viol.", _value("eeb_violations"), None),
    ("outside X [s]", _value("certificate.hypotheses.H_X.time_outside_s"),
     lambda v: cell(v, "{:.2f}")),
    ("certificate", lambda r: {True: "held", False: "violated", None: "n/a"}[
        certificate_held(r)], None),
]


#: Rank of the known learning cases and controllers in tables (others sort after them).
PRESENTATION_ORDER = {**{c: i for i, c in enumerate(LEARNING_CASES)},
                      **{c: i for i, c in enumerate(CONTRACTION_CONTROLLERS)}}


def _sort_key(value) -> tuple[int, float, str]:
    """Known names in presentation order, then other strings, numbers, None last."""
    if value is None:
        return (2, 0.0, "")
    if isinstance(value, str):
        return (0, float(PRESENTATION_ORDER.get(value, 99)), value)
    return (1, float(value), "")


def _sorted(records, *keys):
    return sorted(records, key=lambda r: tuple(_sort_key(r.settings.get(k)) for k in keys))


def tracking_table(records):
    rs = _sorted(select(records, "tracking", include_skipped=True), "controller", "task",
                 "learning")
    return _table("tracking", "Tracking, MuJoCo (fig:results-diff-learning)", rs, [
        ("task", _setting("task"), None), ("controller", _setting("controller"), None),
        ("learning", _setting("learning"), None), *_RUN_COLUMNS])


def cost_table(records):
    rows = []
    for task in TASK_NAMES:
        row = [task]
        for lc in LEARNING_CASES:
            r = _one(records, "cost", **_mj(task=task, controller="de-ccm", learning=lc))
            row.append("" if r is None else cell(r.value("cost_J"), "{:.2f}"))
        if any(row[1:]):
            rows.append(tuple(row))
    return Table("cost", "Cost J of the executed trajectories, DE-CCM "
                 "(fig:cost_diff_learning)", ("task", *LEARNING_CASES), tuple(rows),
                 "J = sum ||u||^2 dt + 5 T over the executed run; empty = not run.")


def delay_table(records):
    rs = _sorted(select(records, "delay", include_skipped=True), "delay_ms", "learning",
                 "controller")
    return _table("delay", "Input delay, task 1, k_f = 30 (fig:delays)", rs, [
        ("delay [ms]", _setting("delay_ms"), None), ("controller", _setting("controller"), None),
        ("learning", _setting("learning"), None), ("status", status_text, None),
        ("energy peak", _value("energy_peak"), None), ("energy mean", _value("energy_mean"), None),
        (f"peak after {TRANSIENT_S:g} s", _value("energy_after_transient_peak"), None),
        (f"mean after {TRANSIENT_S:g} s", _value("energy_after_transient_mean"), None),
        (f"std(u1 - u2) after {TRANSIENT_S:g} s [N]", _value("u_diff_std_after_transient_N"),
         None),
        ("final err [mm]", _value("final_position_error_m"), _mm),
        ("collided", _value("collided"), None)],
        "RCCM has no estimator: k_f does not affect it.")


def filter_table(records, group, title):
    rs = sorted(select(records, group, task="task1", controller="de-ccm", learning="none"),
                key=lambda r: (r.settings["delay_ms"], math.inf if r.settings["filter_kf"] is None
                               else r.settings["filter_kf"]))
    return _table(group, title, rs, [
        ("delay [ms]", _setting("delay_ms"), None),
        ("k_f [rad/s]", lambda r: r.settings["filter_kf"] or "none", None),
        ("status", status_text, None), ("energy peak", _value("energy_peak"), None),
        ("energy mean", _value("energy_mean"), None),
        (f"mean after {TRANSIENT_S:g} s", _value("energy_after_transient_mean"), None),
        (f"std(u1 - u2) after {TRANSIENT_S:g} s [N]", _value("u_diff_std_after_transient_N"),
         None),
        ("cost J", _value("cost_J"), lambda v: cell(v, "{:.1f}")),
        ("final err [mm]", _value("final_position_error_m"), _mm),
        ("collided", _value("collided"), None)])


def exploration_table(records):
    rs = sorted(select(records, "exploration"), key=lambda r: r.name)
    return _table("exploration", "Safe exploration flights (fig:safe_explore)", rs, [
        ("task", _setting("task"), None), *_RUN_COLUMNS])


def mc_table(records):
    rows = []
    for task in TASK_NAMES:
        for ctrl in CONTRACTION_CONTROLLERS:
            rs = [r for r in select(records, "montecarlo", task=task, controller=ctrl)]
            if not rs:
                continue
            ok = [r for r in rs if r.status == "ok"]

            def stat(key, fn, pool=rs):
                v = [float(r.value(key)) for r in pool if r.value(key) is not None]
                return fn(v) if v else None
            rows.append((task, ctrl, str(len(rs)), str(len(ok)), str(len(rs) - len(ok)),
                         str(sum(bool(r.value("collided")) for r in rs)),
                         _mm(stat("final_position_error_m", np.median, ok)),
                         _mm(stat("final_position_error_m", max, ok)),
                         cell(stat("energy_bound_ratio_max", np.median)),
                         cell(stat("energy_bound_ratio_max", max)),
                         _mm(stat("min_clearance_m", min))))
    noise = sorted({r.settings.get("start_noise") for r in select(records, "montecarlo")
                    if r.settings.get("start_noise") is not None})
    spread = ", ".join(f"+-{n:g} m" for n in noise) or "none run"
    return Table("montecarlo", f"Monte-Carlo starts (uniform {spread} on the start position, "
                 "no learning)", ("task", "controller", "N", "ok", "failed", "collided",
                                  "median final err [mm]", "max final err [mm] (ok runs)",
                                  "median energy ratio", "max energy ratio",
                                  "min clearance [mm]"), tuple(rows))


def ode_table(records):
    rows = []
    for r in _sorted(select(records, "ode", include_skipped=True), "controller", "task",
                     "learning"):
        mj = _one(records, "tracking", **_mj(task=r.settings["task"],
                                             controller=r.settings["controller"],
                                             learning=r.settings["learning"]))
        def pair(key, fmt=cell, mj=mj, r=r):
            return f"{fmt(None if mj is None else mj.value(key))} / {fmt(r.value(key))}"
        rows.append((r.settings["task"], r.settings["controller"], r.settings["learning"],
                     f"{'' if mj is None else status_text(mj)} / {status_text(r)}",
                     pair("cost_J", lambda v: cell(v, "{:.2f}")),
                     pair("final_position_error_m", _mm),
                     pair("max_position_error_after_1s_m", _mm),
                     pair("energy_bound_ratio_max"), pair("collided")))
    return Table("ode", "Tracking on MuJoCo / ODE (RK4 on the analytic model)",
                 ("task", "controller", "learning", "status", "cost J", "final err [mm]",
                  "max err after 1 s [mm]", "energy ratio", "collided"), tuple(rows))


def control_dt_table(records):
    rs = sorted(select(records, "control-dt"), key=lambda r: (r.settings["control_dt"],
                                                             r.settings["estimator_dt"]))
    return _table("control_dt", "control_dt study (task 1, DE-CCM, no learning)", rs, [
        ("control_dt [ms]", lambda r: r.settings["control_dt"] * 1e3, None),
        ("T_s [ms]", lambda r: r.settings["estimator_dt"] * 1e3, None),
        ("sim_dt [ms]", lambda r: r.settings["sim_dt"] * 1e3, None), *_RUN_COLUMNS,
        ("realtime factor", _value("realtime_factor"), None)],
        "sim_dt differs from the default physics step where control_dt is not a whole "
        "multiple of it (see the sim_dt column).")


def robustness_table(records):
    base = _one(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="none"))
    rs = ([base] if base is not None else []) + sorted(select(records, "robustness"),
                                                       key=lambda r: r.name)
    return _table("robustness", "Measurement noise and mass mismatch (task 1, DE-CCM, none)",
                  rs, [("case", lambda r: r.name.rsplit("/", 1)[-1], None),
                       ("measurement noise std", _setting("measurement_noise"), None),
                       ("mismatch", lambda r: (r.settings.get("mismatch") or {}).get("mass"),
                        None), *_RUN_COLUMNS,
                       ("max |d_est - d| [N]", _value("d_est_error_max_N"), None)])


def margin_table(records):
    rs = []
    for r in sorted(select(records, "margin-paper"), key=lambda r: r.name):
        body = _one(records, "tracking", **_mj(task=r.settings["task"], controller="de-ccm",
                                               learning="none"))
        rs += [x for x in (body, r) if x is not None]
    return _table("margin", "Planner margin: body vs the authors' 0.2 m (DE-CCM, none)", rs, [
        ("task", _setting("task"), None), ("margin", _setting("margin"), None),
        ("plan margin [m]", _value("plan_margin_m"), None), *_RUN_COLUMNS])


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
    return _table("problems", "Runs that failed, were skipped or raised", rs, [
        ("run", lambda r: r.name, None), ("status", lambda r: r.status, None),
        ("reason", lambda r: (r.reason or "").splitlines()[0] if r.reason else "", None),
        ("diagnosis", diagnosis, None)])


def index_table(records):
    return _table("runs", "Every run (directory below this README)", records, [
        ("run", lambda r: f"[{r.name}]({r.directory})", None),
        ("studies", lambda r: ", ".join(r.groups), None), ("status", status_text, None),
        ("recording", lambda r: "yes" if (r.summary or {}).get("recording") else "no", None),
        ("wall [s]", lambda r: r.wall_time_s, lambda v: cell(v, "{:.1f}"))])


def general_tables(records: Sequence[RunRecord]) -> list[Table]:
    """The tables over all studies: the certificate per controller, the failure classes,
    the runs that did not complete and the index of every run directory."""
    return [certificate_table(records), failure_summary(records), problem_table(records),
            index_table(records)]


__all__ = ["PRESENTATION_ORDER", "Table", "cell", "control_dt_table", "cost_table",
           "delay_table", "exploration_table", "filter_table", "general_tables",
           "margin_table", "mc_table", "md_cell", "ode_table", "robustness_table",
           "tracking_table"]
