"""Measurement noise and mass mismatch (beyond the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decm_mj.experiments.paper.evidence import first_flown, mujoco_case, select
from decm_mj.experiments.paper.figures import FigureSpec, colors, elapsed, failed_at
from decm_mj.experiments.paper.study import Study
from decm_mj.experiments.paper.tables import RUN_COLUMNS, make_table, setting_of, value_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.recording.figures import Panel, Series, time_series_figure
from decm_mj.simulation.mjcf import PlantMismatch


@dataclass(frozen=True)
class RobustnessParams:
    """Task 1 with measurement noise (std, m and rad) and a plant mass factor."""

    measurement_noise: float = 1e-3
    mass_mismatch: float = 1.1
    duration: float | None = None



def robustness_flights(p: RobustnessParams, earlier=()):
    yield ("robustness/task1-measurement-noise",
           RunSettings(task="task1", measurement_noise=p.measurement_noise, duration=p.duration))
    yield ("robustness/task1-mass-mismatch",
           RunSettings(task="task1", mismatch=PlantMismatch(mass=p.mass_mismatch),
                       duration=p.duration))



def fig_robustness(out, records, store, rate):
    base = first_flown(records, "tracking", **mujoco_case(task="task1", controller="de-ccm",
                                                          learning="none"))
    cases = [("nominal", base)] + [(r.name.rsplit("/", 1)[-1], r)
                                   for r in select(records, "robustness")]
    energy, dest = [], []
    for (label, r), c in zip(cases, colors(len(cases)), strict=True):
        ro = store.get(r)
        if ro is None:
            continue
        energy.append(Series(label, elapsed(ro), ro.energy, {"color": c}, failed_at(r)))
        dest.append(Series(label, elapsed(ro), np.abs(ro.d_est - ro.d_true).max(axis=1),
                           {"color": c, "lw": 0.7}, failed_at(r)))
    if len(energy) < 2:
        return None
    return time_series_figure(out, [Panel("Riemann energy", "E", tuple(energy), logy=True),
                                    Panel("estimation error", "max_i |d_est - d| [N]",
                                          tuple(dest), logy=True)], ncols=2,
                              title="Measurement noise and 10 % mass mismatch, task 1")



def robustness_table(records):
    base = first_flown(records, "tracking", **mujoco_case(task="task1", controller="de-ccm",
                                                          learning="none"))
    rs = ([base] if base is not None else []) + sorted(select(records, "robustness"),
                                                       key=lambda r: r.name)
    return make_table("robustness", "Measurement noise and mass mismatch (task 1, DE-CCM, none)",
                  rs, [("case", lambda r: r.name.rsplit("/", 1)[-1], None),
                       ("measurement noise std", setting_of("measurement_noise"), None),
                       ("mismatch", lambda r: (r.settings.get("mismatch") or {}).get("mass"),
                        None), *RUN_COLUMNS,
                       ("max |d_est - d| [N]", value_of("d_est_error_max_N"), None)])



STUDY = Study(
    "robustness", "Measurement noise and mass mismatch", robustness_flights,
    full=RobustnessParams(), quick=None, tags=("beyond-paper",),
    figures=(FigureSpec("robustness.png", "Measurement noise and mass mismatch",
                        "beyond the paper", fig_robustness),),
    tables=(robustness_table,),
)
