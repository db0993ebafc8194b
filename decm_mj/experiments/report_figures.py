"""The figures of a ``decm-mj paper`` results directory, drawn from the rollouts.

:class:`FigureSpec` names a figure of a study (the studies, ``studies_*.py``, hold one
counterpart per figure of the paper's section V and appendix, plus their own);
:func:`draw_figures` draws them into ``figures/``. A
figure whose runs are all missing is skipped; nothing here raises for a missing or failed
run.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.claim_helpers import TASK_NAMES, kf_text, select
from decm_mj.experiments.claim_helpers import first_flown as _one
from decm_mj.experiments.claim_helpers import mujoco_case as _mj
from decm_mj.experiments.records import FLOWN, TRANSIENT_S, RunRecord
from decm_mj.learning import LEARNING_CASES
from decm_mj.recording.figures import (
    Panel,
    PathPanel,
    PathSeries,
    Series,
    bar_chart,
    paths_figure,
    time_series_figure,
)
from decm_mj.simulation.rollout import Rollout

_LEARNING_COLORS = dict(zip(LEARNING_CASES, ("tab:red", "tab:orange", "tab:blue", "tab:green"),
                            strict=True))
_CONTROLLER_COLORS = dict(zip(CONTRACTION_CONTROLLERS,
                              ("tab:blue", "tab:red", "tab:purple", "tab:orange"), strict=True))
_TASK_COLORS = dict(zip(TASK_NAMES, ("tab:blue", "tab:orange", "tab:purple"), strict=True))


# ------------------------------------------------------------------ data access
class RolloutStore:
    """Loads (and caches) the rollouts of usable records below ``results_dir``."""

    def __init__(self, results_dir: str | os.PathLike) -> None:
        self.root = Path(results_dir)
        self._cache: dict[str, object] = {}

    def get(self, record: RunRecord | None):
        """The record's Rollout, or None if it has none (skipped, error, file absent)."""
        if record is None or record.status not in ("ok", "failed"):
            return None
        if record.name not in self._cache:
            path = self.root / record.directory / "rollout.npz"
            self._cache[record.name] = Rollout.load(path) if path.exists() else None
        return self._cache[record.name]



def _t(ro) -> np.ndarray:
    return ro.t - ro.t[0]


def _failed_at(r: RunRecord) -> float | None:
    return r.value("end_time_s") if r.status == "failed" else None



# ------------------------------------------------------------------ figures
def fig_tracking_tasks(out, records, store, rate):
    panels = []
    for lc in LEARNING_CASES:
        paths = []
        for task in TASK_NAMES:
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


def fig_tracking_controllers(out, records, store, rate):
    panels = []
    for lc in LEARNING_CASES:
        paths = []
        for ctrl in CONTRACTION_CONTROLLERS:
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


def fig_disturbance(out, records, store, rate):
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


def fig_energy(out, records, store, rate):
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


def fig_cost(out, records, store, rate):
    groups: dict[str, list] = {}
    for lc in LEARNING_CASES:
        vals = []
        for task in TASK_NAMES:
            r = _one(records, "cost", **_mj(task=task, controller="de-ccm", learning=lc))
            vals.append(None if r is None else r.value("cost_J"))
        if any(v is not None for v in vals):
            groups[lc] = vals
    if not groups:
        return None
    return bar_chart(out, TASK_NAMES, groups, ylabel="J = int ||u||^2 dt + 5 T",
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


def fig_delays(out, records, store, rate):
    panels = []
    for delay in (10.0, 30.0):
        series, t_end = [], 0.0
        for lc in LEARNING_CASES:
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


def fig_filters(out, records, store, rate, delay_ms: float = 10.0, group: str = "filter"):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms) if r.status in FLOWN]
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
        label = kf_text(r.settings["filter_kf"])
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


def fig_filters_nodelay(out, records, store, rate):
    return fig_filters(out, records, store, rate, delay_ms=0.0, group="filter-nodelay")


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(i / max(1, n - 1) * 0.9) for i in range(n)]


def fig_safe_explore(out, records, store, rate):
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


def fig_montecarlo(out, records, store, rate):
    panels = []
    for task in TASK_NAMES:
        for ctrl in CONTRACTION_CONTROLLERS:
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


def fig_control_dt(out, records, store, rate):
    runs = sorted((r for r in select(records, "control-dt") if r.status in FLOWN),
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


def fig_ode(out, records, store, rate):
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


def fig_robustness(out, records, store, rate):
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


def fig_margin(out, records, store, rate):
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
    """A figure of a study: its file below ``figures/``, caption, the paper's figure it
    counts for, and ``make(out_path, records, store, rate) -> path | None``."""

    file: str
    caption: str
    paper: str
    make: Callable


def draw_figures(results_dir: str | os.PathLike, records: Sequence[RunRecord], rate: float,
                 figures: Sequence[FigureSpec]) -> dict[str, str | None]:
    """Draw ``figures`` (the studies' FigureSpecs) into ``results_dir/figures``; {file:
    path relative to results_dir, or None when its runs are missing, or "error: ..."}."""
    root = Path(results_dir)
    store = RolloutStore(root)
    out: dict[str, str | None] = {}
    for spec in figures:
        try:
            path = spec.make(root / "figures" / spec.file, records, store, rate)
            out[spec.file] = None if path is None else str(Path(path).relative_to(root))
        except Exception as exc:  # a figure bug must not lose the tables and claims
            out[spec.file] = f"error: {type(exc).__name__}: {exc}"
    return out


__all__ = ["FigureSpec", "RolloutStore", "draw_figures", "fig_control_dt", "fig_cost",
           "fig_delays", "fig_disturbance", "fig_energy", "fig_filters", "fig_filters_nodelay",
           "fig_margin", "fig_montecarlo", "fig_ode", "fig_robustness", "fig_safe_explore",
           "fig_tracking_controllers", "fig_tracking_tasks"]
