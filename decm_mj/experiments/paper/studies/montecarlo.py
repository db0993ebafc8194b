"""Monte-Carlo starts (beyond the paper, claim T4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.paper.evidence import TASK_NAMES, MissingRuns, fmt, has_collided, select
from decm_mj.experiments.paper.figures import CONTROLLER_COLORS, FigureSpec, legend_once
from decm_mj.experiments.paper.records import FLOWN
from decm_mj.experiments.paper.study import PROPOSED, Claim, Evidence, Study
from decm_mj.experiments.paper.tables import Table, cell, mm
from decm_mj.experiments.settings import RunSettings
from decm_mj.recording.figures import PathPanel, PathSeries, paths_figure


@dataclass(frozen=True)
class MonteCarloParams:
    """``runs`` maps a controller to its number of seeds per task (seeds 0..N-1); starts
    perturbed uniformly by +-``start_noise`` m; ``duration`` in s (None: the plan's)."""

    tasks: tuple[str, ...] = TASK_NAMES
    runs: tuple[tuple[str, int], ...] = tuple(
        (c, 20 if c == PROPOSED else 10) for c in CONTRACTION_CONTROLLERS)
    start_noise: float = 0.5
    duration: float | None = None

    def __post_init__(self) -> None:
        for ctrl, n in self.runs:
            if not (isinstance(n, int) and n >= 0):
                raise ValueError(f"Monte-Carlo run count for {ctrl!r} must be an integer "
                                 f">= 0, got {n!r}")
        if not (math.isfinite(self.start_noise) and self.start_noise >= 0):
            raise ValueError(f"start_noise must be >= 0 m, got {self.start_noise!r}")



def montecarlo_flights(p: MonteCarloParams, earlier=()):
    for ctrl, n in p.runs:
        for task in p.tasks:
            for seed in range(n):
                yield (f"montecarlo/{task}-{ctrl}-seed{seed}",
                       RunSettings(task=task, controller=ctrl, seed=seed,
                                   start_noise=p.start_noise, duration=p.duration))



def _t4(records):
    runs = [r for r in select(records, "montecarlo", controller="de-ccm") if r.status in FLOWN]
    if not runs:
        raise MissingRuns("no DE-CCM Monte-Carlo runs")
    checks, parts = [], []
    for task in TASK_NAMES:
        rs = [r for r in runs if r.settings["task"] == task]
        if not rs:
            continue
        n_coll = sum(has_collided(r) for r in rs)
        n_fail = sum(r.status != "ok" for r in rs)
        checks.append(n_coll == 0 and n_fail == 0)
        finals = [r.value("final_position_error_m") for r in rs
                  if r.value("final_position_error_m") is not None]
        parts.append(f"{task}: {len(rs)} starts, {n_fail} failed, {n_coll} collided, "
                     f"max final error {fmt(max(finals) if finals else None, 'mm')}")
    return Evidence(checks, "; ".join(parts), [r.name for r in runs])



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
                                        CONTROLLER_COLORS[ctrl], r.status == "failed"))
            if paths:
                panels.append(PathPanel(f"{task}, {ctrl}, {len(paths) - 1} starts",
                                        (paths[0], *(legend_once(p, i) for i, p in
                                                     enumerate(paths[1:])))))
    if not panels:
        return None
    return paths_figure(out, panels, ncols=4, title="Monte-Carlo starts (red: collided, "
                        "x: failed)")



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
                         mm(stat("final_position_error_m", np.median, ok)),
                         mm(stat("final_position_error_m", max, ok)),
                         cell(stat("energy_bound_ratio_max", np.median)),
                         cell(stat("energy_bound_ratio_max", max)),
                         mm(stat("min_clearance_m", min))))
    noise = sorted({r.settings.get("start_noise") for r in select(records, "montecarlo")
                    if r.settings.get("start_noise") is not None})
    spread = ", ".join(f"+-{n:g} m" for n in noise) or "none run"
    return Table("montecarlo", f"Monte-Carlo starts (uniform {spread} on the start position, "
                 "no learning)", ("task", "controller", "N", "ok", "failed", "collided",
                                  "median final err [mm]", "max final err [mm] (ok runs)",
                                  "median energy ratio", "max energy ratio",
                                  "min clearance [mm]"), tuple(rows))



STUDY = Study(
    "montecarlo", "Monte-Carlo starts", montecarlo_flights,
    full=MonteCarloParams(), quick=MonteCarloParams(tasks=("task1",), runs=(("de-ccm", 2),)),
    tags=("beyond-paper",),
    # DE-CCM is collision-free from perturbed starts (the testbed's claim T4)
    quick_statuses=(("montecarlo/task1-de-ccm-seed0", "ok"),
                    ("montecarlo/task1-de-ccm-seed1", "ok")),
    claims=(
        Claim("T4", "monte-carlo-collision-free",
              "DE-CCM is collision-free from perturbed starts (Monte Carlo)", "beyond the paper",
              "no DE-CCM Monte-Carlo run fails or collides, per task", _t4,
              quick_outcome="reproduced"),
    ),
    figures=(FigureSpec("montecarlo.png", "Monte-Carlo starts per task and controller",
                        "beyond the paper", fig_montecarlo),),
    tables=(mc_table,),
)
