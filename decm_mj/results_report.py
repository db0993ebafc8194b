"""Figures, tables and ``README.md`` of a ``decm-mj paper`` results directory.

:func:`write_report` turns the run records (``index.json``) and the claim verdicts into:

* ``figures/*.png``: one counterpart per figure of the paper's section V and appendix,
  plus the studies beyond the paper (:data:`FIGURES` lists them), drawn from the rollouts;
* ``tables/*.csv`` and the same tables in markdown inside ``README.md``;
* ``claims.json`` and ``README.md`` (claims with verdicts and numbers, figures, tables,
  runs that failed or were skipped, and the index of every run directory).

A figure whose runs are all missing is skipped and listed as such; nothing here raises for
a missing or failed run.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .claims import FAILURE_CLASSES, ClaimResult, diagnosis, failure_class, select, status_text
from .experiments import TRANSIENT_S, RunRecord
from .figures import (
    Panel,
    PathPanel,
    PathSeries,
    Series,
    bar_chart,
    paths_figure,
    time_series_figure,
)

LEARNING = ("none", "poor", "moderate", "good")
TASKS = ("task1", "task2", "task3")
_LEARNING_COLORS = {"none": "tab:red", "poor": "tab:orange", "moderate": "tab:blue",
                    "good": "tab:green"}
_CONTROLLER_COLORS = {"de-ccm": "tab:blue", "ccm": "tab:red", "rccm": "tab:purple",
                      "ad-ccm": "tab:orange"}
_TASK_COLORS = {"task1": "tab:blue", "task2": "tab:orange", "task3": "tab:purple"}


# ------------------------------------------------------------------ data access
class RolloutStore:
    """Loads (and caches) the rollouts of usable records below ``results_dir``."""

    def __init__(self, results_dir: str | os.PathLike) -> None:
        self.root = Path(results_dir)
        self._cache: dict[str, object] = {}

    def get(self, record: RunRecord | None):
        """The record's Rollout, or None if it has none (skipped, error, file absent)."""
        from .rollout import Rollout

        if record is None or record.status not in ("ok", "failed"):
            return None
        if record.name not in self._cache:
            path = self.root / record.directory / "rollout.npz"
            self._cache[record.name] = Rollout.load(path) if path.exists() else None
        return self._cache[record.name]


def _one(records, group, **kw) -> RunRecord | None:
    found = [r for r in select(records, group, **kw) if r.status in ("ok", "failed")]
    return found[0] if found else None


def _t(ro) -> np.ndarray:
    return ro.t - ro.t[0]


def _failed_at(r: RunRecord) -> float | None:
    return r.value("failure_time_s") if r.status == "failed" else None


def _mj(**kw) -> dict:
    return {"backend": "mujoco", "delay_ms": 0.0, "start_noise": 0.0, "margin": "body", **kw}


# ------------------------------------------------------------------ figures
def _fig_tracking_tasks(out, records, store, rate):
    panels = []
    for lc in LEARNING:
        paths = []
        for task in TASKS:
            r = _one(records, "tracking", **_mj(task=task, controller="de-ccm", learning=lc))
            ro = store.get(r)
            if ro is None:
                continue
            c = _TASK_COLORS[task]
            paths.append(PathSeries(f"{task} planned", ro.x_ref[:, :2], True, c))
            paths.append(PathSeries(f"{task} actual", ro.x[:, :2], False, c,
                                    r.status == "failed"))
        if paths:
            panels.append(PathPanel(f"DE-CCM, {lc} learning", tuple(paths)))
    if not panels:
        return None
    return paths_figure(out, panels, ncols=4, title="Planned (dashed) and executed paths, "
                        "DE-CCM (fig:results-diff-learning, top)")


def _fig_tracking_controllers(out, records, store, rate):
    panels = []
    for lc in LEARNING:
        paths = []
        for ctrl in ("de-ccm", "ad-ccm", "rccm", "ccm"):
            r = _one(records, "tracking", **_mj(task="task1", controller=ctrl, learning=lc))
            ro = store.get(r)
            if ro is None:
                continue
            if not paths:
                paths.append(PathSeries("planned", ro.x_ref[:, :2], True, "k"))
            paths.append(PathSeries(ctrl, ro.x[:, :2], False, _CONTROLLER_COLORS[ctrl],
                                    r.status == "failed"))
        if paths:
            panels.append(PathPanel(f"task 1, {lc} learning", tuple(paths)))
    if not panels:
        return None
    return paths_figure(out, panels, ncols=4, title="Task 1 with DE-CCM, Ad-CCM, RCCM, CCM "
                        "(fig:results-diff-learning, bottom); x = run failed")


def _fig_disturbance(out, records, store, rate):
    panels = []
    for lc in ("none", "good"):
        r = _one(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning=lc))
        ro = store.get(r)
        if ro is None:
            continue
        t = _t(ro)
        panels.append(Panel(f"task 1, {lc} learning", "d_1 [N]", (
            Series("d_1 (true)", t, ro.d_true[:, 0], {"color": "k"}),
            Series("hat d_1 (learned)", t, ro.d_learned[:, 0], {"color": "tab:green",
                                                                 "ls": "--"}),
            Series("check d_1 (estimated)", t, ro.d_est[:, 0], {"color": "tab:red",
                                                                "lw": 0.8}))))
    if not panels:
        return None
    return time_series_figure(out, panels, ncols=2, title="True, learned and estimated "
                              "disturbance (fig:disturbance)")


def _fig_energy(out, records, store, rate):
    energy, u1 = [], []
    for lc in ("none", "poor", "good"):
        r = _one(records, "energy", **_mj(task="task1", controller="de-ccm", learning=lc))
        ro = store.get(r)
        if ro is None:
            continue
        t, c = _t(ro), _LEARNING_COLORS[lc]
        energy.append(Series(f"E, {lc}", t, ro.energy, {"color": c}, _failed_at(r)))
        energy.append(Series(f"E(0) e^(-2 lambda t), {lc}", t,
                             ro.energy[0] * np.exp(-2.0 * rate * t),
                             {"color": c, "ls": ":", "lw": 0.9}))
        u1.append(Series(f"u_1, {lc}", t, ro.u[:, 0], {"color": c, "lw": 0.8}, _failed_at(r)))
    if not energy:
        return None
    return time_series_figure(out, [
        Panel("Riemann energy, task 1, DE-CCM", "E", tuple(energy), logy=True),
        Panel("first input, task 1, DE-CCM", "u_1 [N]", tuple(u1))], ncols=2,
        title=f"Energy and u_1 (fig:energy); dotted: the bound, lambda = {rate:g}")


def _fig_cost(out, records, store, rate):
    groups: dict[str, list] = {}
    for lc in LEARNING:
        vals = []
        for task in TASKS:
            r = _one(records, "cost", **_mj(task=task, controller="de-ccm", learning=lc))
            vals.append(None if r is None else r.value("cost_J"))
        if any(v is not None for v in vals):
            groups[lc] = vals
    if not groups:
        return None
    return bar_chart(out, TASKS, groups, ylabel="J = int ||u||^2 dt + 5 T",
                     title="Cost of the executed trajectories, DE-CCM (fig:cost_diff_learning)")


def _zoom_ylim(series: Sequence[Series], t_from: float) -> tuple[float, float] | None:
    vals = np.concatenate([s.y[(s.t >= t_from) & np.isfinite(s.y)] for s in series]
                          or [np.array([])])
    if vals.size == 0:
        return None
    lo, hi = float(np.min(vals)), float(np.max(vals))
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1e-6) * 0.05
    return lo - pad, hi + pad


def _zoom_panel(title: str, ylabel: str, series: list[Series], t_end: float) -> Panel:
    """The part t >= TRANSIENT_S of the series, y-limits fitted to it (a note in the title
    when no run got that far)."""
    zoom = _zoom_ylim(series, TRANSIENT_S)
    if zoom is None:
        return Panel(f"{title}: no run reached t = {TRANSIENT_S:g} s", ylabel, ())
    return Panel(f"{title}, zoom t >= {TRANSIENT_S:g} s", ylabel, tuple(series),
                 xlim=(TRANSIENT_S, max(t_end, TRANSIENT_S + 1e-3)), ylim=zoom)


def _energy_panels(title: str, series: list[Series], t_end: float) -> list[Panel]:
    return [Panel(title, "E", tuple(series)), _zoom_panel(title, "E", series, t_end)]


def _fig_delays(out, records, store, rate):
    panels = []
    for delay in (10.0, 30.0):
        series, t_end = [], 0.0
        for lc in LEARNING:
            for ctrl, ls in (("de-ccm", "-"), ("rccm", "--")):
                r = _one(records, "delay", task="task1", controller=ctrl, learning=lc,
                         delay_ms=delay)
                ro = store.get(r)
                if ro is None:
                    continue
                t = _t(ro)
                t_end = max(t_end, float(t[-1]))
                series.append(Series(f"{ctrl}, {lc}", t, ro.energy,
                                     {"color": _LEARNING_COLORS[lc], "ls": ls}, _failed_at(r)))
        if series:
            panels += _energy_panels(f"{delay:g} ms input delay (k_f = 30)", series, t_end)
    if not panels:
        return None
    return time_series_figure(out, panels, ncols=2, title="Riemann energy, DE-CCM (solid) "
                              "vs RCCM (dashed) under input delay (fig:delays)")


def _kf_label(kf) -> str:
    return "no filter" if kf is None else f"k_f = {kf:g}"


def _fig_filters(out, records, store, rate, delay_ms: float = 10.0, group: str = "filter"):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms) if r.status in ("ok", "failed")]
    runs.sort(key=lambda r: math.inf if r.settings["filter_kf"] is None
              else r.settings["filter_kf"])
    energy, u1, t_end = [], [], 0.0
    cmap = _colors(len(runs))
    for r, c in zip(runs, cmap, strict=True):
        ro = store.get(r)
        if ro is None:
            continue
        t = _t(ro)
        t_end = max(t_end, float(t[-1]))
        label = _kf_label(r.settings["filter_kf"])
        energy.append(Series(label, t, ro.energy, {"color": c}, _failed_at(r)))
        u1.append(Series(label, t, ro.u_cmd[:, 0], {"color": c, "lw": 0.7}, _failed_at(r)))
    if not energy:
        return None
    panels = [
        *_energy_panels(f"Riemann energy, {delay_ms:g} ms delay", energy, t_end),
        Panel("commanded u_1", "u_1 [N]", tuple(u1)),
        _zoom_panel("commanded u_1", "u_1 [N]", u1, t_end)]
    return time_series_figure(out, panels, ncols=2, title=f"DE-CCM with filters, "
                              f"{delay_ms:g} ms delay, no learning (fig:filters); x = failed")


def _fig_filters_nodelay(out, records, store, rate):
    return _fig_filters(out, records, store, rate, delay_ms=0.0, group="filter-nodelay")


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(i / max(1, n - 1) * 0.9) for i in range(n)]


def _fig_safe_explore(out, records, store, rate):
    paths = []
    for i, r in enumerate(sorted(select(records, "exploration"), key=lambda r: r.name)):
        ro = store.get(r)
        if ro is None:
            continue
        c = _colors(9)[i % 9]
        paths.append(PathSeries(f"{r.settings['task']} planned", ro.x_ref[:, :2], True, c))
        paths.append(PathSeries(f"{r.settings['task']}", ro.x[:, :2], False, c,
                                r.status == "failed"))
    if not paths:
        return None
    return paths_figure(out, [PathPanel("nine exploration flights, DE-CCM, no learning",
                                        tuple(paths))],
                        title="Safe exploration (fig:safe_explore)")


def _fig_montecarlo(out, records, store, rate):
    panels = []
    for task in TASKS:
        for ctrl in ("de-ccm", "ccm", "rccm", "ad-ccm"):
            runs = select(records, "montecarlo", task=task, controller=ctrl)
            paths = []
            for r in runs:
                ro = store.get(r)
                if ro is None:
                    continue
                if not paths:
                    paths.append(PathSeries("planned", ro.x_ref[:, :2], True, "k"))
                paths.append(PathSeries("", ro.x[:, :2], False,
                                        "tab:red" if r.value("collided") else
                                        _CONTROLLER_COLORS[ctrl], r.status == "failed"))
            if paths:
                panels.append(PathPanel(f"{task}, {ctrl}, {len(paths) - 1} starts",
                                        (paths[0], *(_legend_once(p, i) for i, p in
                                                     enumerate(paths[1:])))))
    if not panels:
        return None
    return paths_figure(out, panels, ncols=4, title="Monte-Carlo starts (red: collided, "
                        "x: failed)")


def _legend_once(p: PathSeries, i: int) -> PathSeries:
    """The path labelled "starts" if it is the first (i = 0), else hidden from the legend."""
    return PathSeries("starts" if i == 0 else "_nolegend_", p.xy, p.planned, p.color, p.failed)


def _fig_control_dt(out, records, store, rate):
    runs = sorted((r for r in select(records, "control-dt") if r.status in ("ok", "failed")),
                  key=lambda r: (r.settings["control_dt"], r.settings["estimator_dt"]))
    energy, err = [], []
    for r, c in zip(runs, _colors(len(runs)), strict=True):
        ro = store.get(r)
        if ro is None:
            continue
        t = _t(ro)
        label = (f"control_dt {r.settings['control_dt'] * 1e3:g} ms, T_s "
                 f"{r.settings['estimator_dt'] * 1e3:g} ms")
        energy.append(Series(label, t, ro.energy, {"color": c}, _failed_at(r)))
        err.append(Series(label, t, np.linalg.norm(ro.x[:, :2] - ro.x_ref[:, :2], axis=1),
                          {"color": c}, _failed_at(r)))
    if not energy:
        return None
    return time_series_figure(out, [Panel("Riemann energy", "E", tuple(energy), logy=True),
                                    Panel("position error", "||p - p*|| [m]", tuple(err),
                                          logy=True)], ncols=2,
                              title="control_dt study, task 1, DE-CCM, no learning")


def _fig_ode(out, records, store, rate):
    series = []
    for r in select(records, "ode", task="task1", learning="none"):
        mj = _one(records, "tracking", **_mj(task="task1", controller=r.settings["controller"],
                                             learning="none"))
        c = _CONTROLLER_COLORS.get(r.settings["controller"], "k")
        for rec, ls, backend in ((mj, "-", "mujoco"), (r, ":", "ode")):
            ro = store.get(rec)
            if ro is not None:
                series.append(Series(f"{r.settings['controller']}, {backend}", _t(ro),
                                     ro.energy, {"color": c, "ls": ls}, _failed_at(rec)))
    if not series:
        return None
    return time_series_figure(out, [Panel("task 1, no learning: MuJoCo (solid) vs ODE "
                                          "(dotted)", "E", tuple(series), logy=True)],
                              title="Physics backends")


def _fig_robustness(out, records, store, rate):
    base = _one(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="none"))
    cases = [("nominal", base)] + [(r.name.rsplit("/", 1)[-1], r)
                                   for r in select(records, "robustness")]
    energy, dest = [], []
    for (label, r), c in zip(cases, _colors(len(cases)), strict=True):
        ro = store.get(r)
        if ro is None:
            continue
        energy.append(Series(label, _t(ro), ro.energy, {"color": c}, _failed_at(r)))
        dest.append(Series(label, _t(ro), np.abs(ro.d_est - ro.d_true).max(axis=1),
                           {"color": c, "lw": 0.7}, _failed_at(r)))
    if len(energy) < 2:
        return None
    return time_series_figure(out, [Panel("Riemann energy", "E", tuple(energy), logy=True),
                                    Panel("estimation error", "max_i |d_est - d| [N]",
                                          tuple(dest), logy=True)], ncols=2,
                              title="Measurement noise and 10 % mass mismatch, task 1")


def _fig_margin(out, records, store, rate):
    series = []
    for r in select(records, "margin-paper"):
        body = _one(records, "tracking", **_mj(task=r.settings["task"], controller="de-ccm",
                                               learning="none"))
        c = _TASK_COLORS.get(r.settings["task"], "k")
        for rec, ls, label in ((body, "-", "body"), (r, "--", "paper 0.2 m")):
            ro = store.get(rec)
            if ro is not None:
                series.append(Series(f"{r.settings['task']}, margin {label}", _t(ro),
                                     ro.clearance, {"color": c, "ls": ls}, _failed_at(rec)))
    if not series:
        return None
    return time_series_figure(out, [Panel("clearance to the obstacles", "clearance [m]",
                                          tuple(series), ylim=(-0.05, 1.0))],
                              title="Planner margin: body (solid) vs the authors' 0.2 m")


@dataclass(frozen=True)
class FigureSpec:
    file: str
    caption: str
    paper: str
    make: Callable


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("tracking_tasks.png", "Planned and executed paths of tasks 1-3 with DE-CCM "
               "per learning case", "fig:results-diff-learning (top)", _fig_tracking_tasks),
    FigureSpec("tracking_controllers.png", "Task 1 with DE-CCM, Ad-CCM, RCCM and CCM per "
               "learning case", "fig:results-diff-learning (bottom)", _fig_tracking_controllers),
    FigureSpec("safe_explore.png", "The nine exploration flights", "fig:safe_explore",
               _fig_safe_explore),
    FigureSpec("disturbance.png", "True, learned and estimated d_1, task 1, none and good",
               "fig:disturbance", _fig_disturbance),
    FigureSpec("energy.png", "Riemann energy with the bound E(0)e^(-2 lambda t) and u_1, "
               "task 1, none / poor / good", "fig:energy", _fig_energy),
    FigureSpec("cost.png", "Cost J of the executed trajectories per task and learning case",
               "fig:cost_diff_learning", _fig_cost),
    FigureSpec("delays.png", "Riemann energy of DE-CCM vs RCCM with 10 and 30 ms input delay",
               "fig:delays", _fig_delays),
    FigureSpec("filters.png", "Energy and u_1 of DE-CCM per filter bandwidth, 10 ms delay",
               "fig:filters (appendix)", _fig_filters),
    FigureSpec("filters_nodelay.png", "The filter sweep without input delay",
               "appendix (text)", _fig_filters_nodelay),
    FigureSpec("montecarlo.png", "Monte-Carlo starts per task and controller",
               "beyond the paper", _fig_montecarlo),
    FigureSpec("control_dt.png", "control_dt study", "beyond the paper", _fig_control_dt),
    FigureSpec("backends.png", "MuJoCo vs ODE backend, task 1", "beyond the paper", _fig_ode),
    FigureSpec("robustness.png", "Measurement noise and mass mismatch", "beyond the paper",
               _fig_robustness),
    FigureSpec("margin.png", "Clearance with the body margin and the authors' 0.2 m margin",
               "beyond the paper", _fig_margin),
)


def make_figures(results_dir: str | os.PathLike, records: Sequence[RunRecord], rate: float
                 ) -> dict[str, str | None]:
    """Draw every figure of :data:`FIGURES` into ``results_dir/figures``; {file: path
    relative to results_dir, or None when its runs are missing, or "error: ..."}."""
    root = Path(results_dir)
    store = RolloutStore(root)
    out: dict[str, str | None] = {}
    for spec in FIGURES:
        try:
            path = spec.make(root / "figures" / spec.file, records, store, rate)
            out[spec.file] = None if path is None else str(Path(path).relative_to(root))
        except Exception as exc:  # a figure bug must not lose the tables and claims
            out[spec.file] = f"error: {type(exc).__name__}: {exc}"
    return out


# ------------------------------------------------------------------ tables
def _md_cell(text: str) -> str:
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
        lines = ["| " + " | ".join(_md_cell(h) for h in self.headers) + " |",
                 "|" + "|".join("---" for _ in self.headers) + "|"]
        lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in self.rows]
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(self.headers)
        w.writerows(self.rows)
        return buf.getvalue()


def _cell(value, fmt: str = "{:.4g}") -> str:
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
    rows = tuple(tuple((fmt or _cell)(get(r)) for _, get, fmt in columns) for r in records)
    return Table(name, title, headers, rows, note)


_RUN_COLUMNS = [
    ("status", status_text, None),
    ("cost J", _value("cost_J"), lambda v: _cell(v, "{:.1f}")),
    ("final err [mm]", _value("final_position_error_m"), _mm),
    ("max err after 1 s [mm]", lambda r: r.value("max_position_error_m")
     if (r.value("simulated_s") or 0.0) >= 1.0 else None, _mm),
    (f"max err after {TRANSIENT_S:g} s [mm]", _value("position_error_after_transient_max_m"),
     _mm),
    ("min clearance [mm]", _value("min_clearance_m"), _mm),
    ("collided", _value("collided"), None),
    ("energy ratio", _value("energy_bound_ratio_max"), None),
    ("saturated", _value("saturated_samples"), None),
    ("EEB viol.", _value("eeb_violations"), None),
    ("outside X [s]", _value("time_outside_X_s"), lambda v: _cell(v, "{:.2f}")),
]


_ORDER = {"none": 0, "poor": 1, "moderate": 2, "good": 3, "de-ccm": 0, "ccm": 1, "rccm": 2,
          "ad-ccm": 3}


def _sort_key(value) -> tuple[int, float, str]:
    """Known names in presentation order, then other strings, numbers, None last."""
    if value is None:
        return (2, 0.0, "")
    if isinstance(value, str):
        return (0, float(_ORDER.get(value, 99)), value)
    return (1, float(value), "")


def _sorted(records, *keys):
    return sorted(records, key=lambda r: tuple(_sort_key(r.settings.get(k)) for k in keys))


def _tracking_table(records):
    rs = _sorted(select(records, "tracking", include_skipped=True), "controller", "task",
                 "learning")
    return _table("tracking", "Tracking, MuJoCo (fig:results-diff-learning)", rs, [
        ("task", _setting("task"), None), ("controller", _setting("controller"), None),
        ("learning", _setting("learning"), None), *_RUN_COLUMNS])


def _cost_table(records):
    rows = []
    for task in TASKS:
        row = [task]
        for lc in LEARNING:
            r = _one(records, "cost", **_mj(task=task, controller="de-ccm", learning=lc))
            row.append("" if r is None else _cell(r.value("cost_J"), "{:.2f}"))
        if any(row[1:]):
            rows.append(tuple(row))
    return Table("cost", "Cost J of the executed trajectories, DE-CCM "
                 "(fig:cost_diff_learning)", ("task", *LEARNING), tuple(rows),
                 "J = sum ||u||^2 dt + 5 T over the executed run; empty = not run.")


def _delay_table(records):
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


def _filter_table(records, group, title):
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
        ("cost J", _value("cost_J"), lambda v: _cell(v, "{:.1f}")),
        ("final err [mm]", _value("final_position_error_m"), _mm),
        ("collided", _value("collided"), None)])


def _exploration_table(records):
    rs = sorted(select(records, "exploration"), key=lambda r: r.name)
    return _table("exploration", "Safe exploration flights (fig:safe_explore)", rs, [
        ("task", _setting("task"), None), *_RUN_COLUMNS])


def _mc_table(records):
    rows = []
    for task in TASKS:
        for ctrl in ("de-ccm", "ccm", "rccm", "ad-ccm"):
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
                         _cell(stat("energy_bound_ratio_max", np.median)),
                         _cell(stat("energy_bound_ratio_max", max)),
                         _mm(stat("min_clearance_m", min))))
    return Table("montecarlo", "Monte-Carlo starts (uniform +-0.5 m on the start position, "
                 "no learning)", ("task", "controller", "N", "ok", "failed", "collided",
                                  "median final err [mm]", "max final err [mm] (ok runs)",
                                  "median energy ratio", "max energy ratio",
                                  "min clearance [mm]"), tuple(rows))


def _ode_table(records):
    rows = []
    for r in _sorted(select(records, "ode", include_skipped=True), "controller", "task",
                     "learning"):
        mj = _one(records, "tracking", **_mj(task=r.settings["task"],
                                             controller=r.settings["controller"],
                                             learning=r.settings["learning"]))
        def pair(key, fmt=_cell, mj=mj, r=r):
            return f"{fmt(None if mj is None else mj.value(key))} / {fmt(r.value(key))}"
        rows.append((r.settings["task"], r.settings["controller"], r.settings["learning"],
                     f"{'' if mj is None else status_text(mj)} / {status_text(r)}",
                     pair("cost_J", lambda v: _cell(v, "{:.2f}")),
                     pair("final_position_error_m", _mm), pair("max_position_error_m", _mm),
                     pair("energy_bound_ratio_max"), pair("collided")))
    return Table("ode", "Tracking on MuJoCo / ODE (RK4 on the analytic model)",
                 ("task", "controller", "learning", "status", "cost J", "final err [mm]",
                  "max err after 1 s [mm]", "energy ratio", "collided"), tuple(rows))


def _control_dt_table(records):
    rs = sorted(select(records, "control-dt"), key=lambda r: (r.settings["control_dt"],
                                                             r.settings["estimator_dt"]))
    return _table("control_dt", "control_dt study (task 1, DE-CCM, no learning)", rs, [
        ("control_dt [ms]", lambda r: r.settings["control_dt"] * 1e3, None),
        ("T_s [ms]", lambda r: r.settings["estimator_dt"] * 1e3, None),
        ("sim_dt [ms]", lambda r: r.settings["sim_dt"] * 1e3, None), *_RUN_COLUMNS,
        ("realtime factor", _value("realtime_factor"), None)],
        "sim_dt = 0.1 ms where control_dt is not a multiple of 0.2 ms.")


def _robustness_table(records):
    base = _one(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="none"))
    rs = ([base] if base is not None else []) + sorted(select(records, "robustness"),
                                                       key=lambda r: r.name)
    return _table("robustness", "Measurement noise and mass mismatch (task 1, DE-CCM, none)",
                  rs, [("case", lambda r: r.name.rsplit("/", 1)[-1], None),
                       ("measurement noise std", _setting("measurement_noise"), None),
                       ("mismatch", lambda r: (r.settings.get("mismatch") or {}).get("mass"),
                        None), *_RUN_COLUMNS,
                       ("max |d_est - d| [N]", _value("d_est_error_max_N"), None)])


def _margin_table(records):
    rs = []
    for r in sorted(select(records, "margin-paper"), key=lambda r: r.name):
        body = _one(records, "tracking", **_mj(task=r.settings["task"], controller="de-ccm",
                                               learning="none"))
        rs += [x for x in (body, r) if x is not None]
    return _table("margin", "Planner margin: body vs the authors' 0.2 m (DE-CCM, none)", rs, [
        ("task", _setting("task"), None), ("margin", _setting("margin"), None),
        ("plan margin [m]", _value("plan_margin_m"), None), *_RUN_COLUMNS])


def _failure_summary(records) -> Table:
    """Failed runs per failure class, with the largest excess over the failure bound."""
    rows = []
    for cls in FAILURE_CLASSES:
        rs = [r for r in records if failure_class(r) == cls]
        if not rs:
            continue
        times = [r.value("failure_time_s") for r in rs if r.value("failure_time_s") is not None]
        rows.append((cls, str(len(rs)), _cell(min(times) if times else None),
                     _cell(max(times) if times else None),
                     ", ".join(sorted({r.groups[0] for r in rs})),
                     "; ".join(r.name for r in rs[:6]) + (" ..." if len(rs) > 6 else "")))
    return Table("failure_classes", "Why runs failed", ("class", "runs", "earliest [s]",
                                                        "latest [s]", "studies", "examples"),
                 tuple(rows), "initial transient: left the failure set (DESIGN.md section 3: "
                 "|phi| > pi/2, |v_x| > 4, |v_z| > 3, |phidot| > 2 pi/3) within 0.5 s, "
                 "without a collision; the per-run diagnosis is in the problems table.")


def _problem_table(records):
    rs = [r for r in records if r.status != "ok"]
    return _table("problems", "Runs that failed, were skipped or raised", rs, [
        ("run", lambda r: r.name, None), ("status", lambda r: r.status, None),
        ("reason", lambda r: (r.reason or "").splitlines()[0] if r.reason else "", None),
        ("diagnosis", diagnosis, None)])


def _index_table(records):
    return _table("runs", "Every run (directory below this README)", records, [
        ("run", lambda r: f"[{r.name}]({r.directory})", None),
        ("studies", lambda r: ", ".join(r.groups), None), ("status", status_text, None),
        ("recording", lambda r: "yes" if (r.summary or {}).get("recording") else "no", None),
        ("wall [s]", lambda r: r.wall_time_s, lambda v: _cell(v, "{:.1f}"))])


def build_tables(records: Sequence[RunRecord]) -> list[Table]:
    return [_tracking_table(records), _cost_table(records), _delay_table(records),
            _filter_table(records, "filter", "Filter ablation, 10 ms delay (fig:filters)"),
            _filter_table(records, "filter-nodelay", "Filter sweep without delay"),
            _exploration_table(records), _mc_table(records), _ode_table(records),
            _control_dt_table(records), _robustness_table(records), _margin_table(records),
            _failure_summary(records), _problem_table(records), _index_table(records)]


# ------------------------------------------------------------------ README
def _claims_markdown(claims: Sequence[ClaimResult]) -> str:
    lines = ["| id | claim | source | criterion | verdict | numbers |",
             "|---|---|---|---|---|---|"]
    for c in claims:
        cells = [c.claim_id, c.text, c.source, c.criterion, f"**{c.verdict}**", c.numbers]
        lines.append("| " + " | ".join(_md_cell(x) for x in cells) + " |")
    return "\n".join(lines) + "\n"


#: Where the claims that are not (fully) reproduced were investigated (the project README's
#: sections, with the measurements behind them); the verdicts above are computed, this is not.
_INVESTIGATIONS = (
    "Investigations (the project README, measured with the default settings): why the "
    "phidot failure rule ends the learned runs and RCCM in the first 0.1 s (*Learning*: the "
    "first-period EEB b_d plus the learned plans' initial roll), why the energy ratio "
    "exceeds 1 at control_dt = 0.2 ms (*Energy ratio above 1*: the min-norm law chatters "
    "between the rotors where d is large), why task 1's error after 3 s is 0.155 m (*Error "
    "after 3 s on task 1*: the contraction rate), and what the input-delay runs show "
    "(*not reproduced — input delay*). The per-run diagnosis is in the problems table "
    "below.\n")


def _suite_notes(meta: dict) -> list[str]:
    """Caveats that follow from the suite's configuration (e.g. the quick horizons)."""
    cfg = meta.get("config") or {}
    notes = []
    if cfg.get("study_duration") is not None:
        notes.append(f"Note: in this suite the delay and filter runs last "
                     f"{cfg['study_duration']:g} s (the full suite flies the plan's whole "
                     "horizon), so verdicts on them can differ from the full suite's.\n")
    if cfg.get("tracking_duration") is not None:
        notes.append(f"Note: tracking runs last {cfg['tracking_duration']:g} s, not the "
                     "plan's horizon.\n")
    return notes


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
    for case in sorted(hashes, key=lambda c: _ORDER.get(c, 99)):
        hs = sorted(h[:12] for h in hashes[case])
        parts.append(f"{case} {', '.join(hs)}" + (" (**inconsistent: the model changed "
                                                  "during the suite**)" if len(hs) > 1 else ""))
    return ["Learned models used (sha256): " + "; ".join(parts) + ".\n"]


def _readme(meta: dict, records, claims, figures: dict, tables: list[Table],
            total_wall: float) -> str:
    counts = {s: sum(r.status == s for r in records) for s in ("ok", "failed", "skipped",
                                                                "error")}
    verdicts = {}
    for c in claims:
        verdicts[c.verdict] = verdicts.get(c.verdict, 0) + 1
    cmd = "decm-mj paper --out <dir>" + (" --quick" if meta.get("suite") == "quick" else "")
    out = [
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
        ", ".join(f"{n} {v}" for v, n in verdicts.items()) + ".\n",
        "Every run directory below `runs/` holds `summary.json`, `rollout.npz` and (where "
        "recorded) `recording.rrd` (open with `rerun runs/<name>/recording.rrd`). "
        "`index.json` holds every record (settings, summary, derived metrics); "
        "`claims.json` the verdicts; `tables/` the CSV tables; `figures/` the PNGs.\n",
        *_suite_notes(meta),
        *_artifact_notes(records),
        "## Claims of the paper and of this testbed\n",
        "Verdicts are computed from the summaries by `decm_mj.claims` (criteria in the "
        "table). A failed run is a result; \"not checked\" means its runs were not in "
        "this suite or were skipped (the reason is given).\n",
        _claims_markdown(claims),
        _INVESTIGATIONS,
        "## Figures\n",
    ]
    for spec in FIGURES:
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
                                _cell(p.get("hit")), _cell(p.get("wall_time_s"), "{:.1f}"),
                                p.get("reason") or "") for p in plans)).markdown())
    out.append("## Definitions\n")
    out.append(
        "- *final err*: ||p - p*|| at the end of the run; *max err after 1 s* is "
        "summary.json's max_position_error_m; *after 3 s* is computed from rollout.npz.\n"
        "- *energy ratio*: max over control samples of E(t) / (E(0)(e^{-2 lambda t} + "
        "1e-4)), excluding saturated samples and non-converged geodesics (DESIGN.md "
        "section 3); <= 1 means the energy bound held.\n"
        "- *mean / peak after 3 s*: Riemann energy statistics on the logged samples with "
        "t - t0 >= 3 s (the start offsets of 2 m make the first seconds a transient).\n"
        "- *failed at t*: the run ended early (summary status \"failed\"), reason in the "
        "problems table.\n")
    return "\n".join(out) + "\n"


def write_report(results_dir: str | os.PathLike, records: Sequence[RunRecord],
                 claims: Sequence[ClaimResult], meta: dict, *, rate: float,
                 started_at: float | None = None, total_wall_s: float | None = None) -> float:
    """Write figures, tables (CSV), claims.json and README.md; returns the total wall time
    in s: since ``started_at`` (a time.perf_counter() value) if given, else
    ``total_wall_s`` (a rebuilt report keeps the original run's time), else 0."""
    root = Path(results_dir)
    figures = make_figures(root, records, rate)
    tables = build_tables(records)
    (root / "tables").mkdir(parents=True, exist_ok=True)
    for t in tables:
        (root / "tables" / f"{t.name}.csv").write_text(t.csv())
    (root / "claims.json").write_text(json.dumps([c.to_dict() for c in claims], indent=1))
    if started_at is not None:
        total = time.perf_counter() - started_at
    else:
        total = float(total_wall_s or 0.0)
    (root / "README.md").write_text(_readme(meta, records, claims, figures, tables, total))
    return total


__all__ = ["FIGURES", "FigureSpec", "RolloutStore", "Table", "build_tables", "make_figures",
           "write_report"]
