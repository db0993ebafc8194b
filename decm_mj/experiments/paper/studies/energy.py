"""The Riemann energy under learning (paper sec. V-C, fig:energy, claim P6).
"""

from __future__ import annotations

import numpy as np

from decm_mj.experiments.paper.evidence import (
    available_runs,
    first_flown,
    fmt,
    mujoco_case,
    require_runs,
    status_text,
)
from decm_mj.experiments.paper.figures import LEARNING_COLORS, FigureSpec, elapsed, failed_at
from decm_mj.experiments.paper.records import RunRecord
from decm_mj.experiments.paper.studies.disturbance import CasesParams, de_ccm_flights
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.recording.figures import Panel, Series, time_series_figure
from decm_mj.simulation.summary import ENERGY_FLOOR


def _decreases_exponentially(r: RunRecord, drop: float) -> bool:
    e0, ef, rate = r.value("energy_initial"), r.value("energy_final"), \
        r.value("energy_decay_rate")
    return (r.status == "ok" and e0 is not None and ef is not None and rate is not None
            and e0 > 0 and ef / e0 <= drop and rate > 0)



def _p6(records, *, drop):
    cases = [mujoco_case(task="task1", controller="de-ccm", learning=lc) for lc in ("none",
                                                                                    "poor", "good")]
    found, missing = available_runs(records, "energy", cases)
    require_runs(found, missing)
    parts = []
    for r in found:
        e0, ef = r.value("energy_initial"), r.value("energy_final")
        ratio = ef / e0 if (e0 and ef is not None) else None
        parts.append(f"{r.settings['learning']}: {status_text(r)}, E(0) {fmt(e0)}, "
                     f"E(end)/E(0) {fmt(ratio)}, "
                     f"fitted rate {fmt(r.value('energy_decay_rate'), '1/s')}, "
                     f"max E/(E(0)(e^(-2 lambda t)+{ENERGY_FLOOR:g})) "
                     f"{fmt(r.value('energy_bound_ratio_max'))}")
    return Evidence([_decreases_exponentially(r, drop) for r in found], "; ".join(parts),
                    [r.name for r in found], missing)



def fig_energy(out, records, store, rate):
    energy, u1 = [], []
    for lc in ("none", "poor", "good"):
        r = first_flown(records, "energy", **mujoco_case(task="task1", controller="de-ccm",
                                                         learning=lc))
        ro = store.get(r)
        if ro is None:
            continue
        t, c = elapsed(ro), LEARNING_COLORS[lc]
        energy.append(Series(f"E, {lc}", t, ro.energy, {"color": c}, failed_at(r)))
        energy.append(Series(f"E(0) e^(-2 lambda t), {lc}", t,
                             ro.energy[0] * np.exp(-2.0 * rate * t),
                             {"color": c, "ls": ":", "lw": 0.9}))
        u1.append(Series(f"u_1, {lc}", t, ro.u[:, 0], {"color": c, "lw": 0.8}, failed_at(r)))
    if not energy:
        return None
    return time_series_figure(out, [
        Panel("Riemann energy, task 1, DE-CCM", "E", tuple(energy), logy=True),
        Panel("first input, task 1, DE-CCM", "u_1 [N]", tuple(u1))], ncols=2,
        title=f"Energy and u_1 (fig:energy); dotted: the bound, lambda = {rate:g}")



STUDY = Study(
    "energy", "Riemann energy (fig:energy)", de_ccm_flights,
    full=CasesParams(learning=("none", "poor", "good")), quick=CasesParams(learning=("none",)),
    tags=("paper",),
    claims=(
        Claim("P6", "energy-decreases-exponentially",
              "The Riemann energy under DE-CCM decreases exponentially (task 1; none, poor, "
              "good)", "sec. V-B, fig:energy",
              "status ok, E(end)/E(0) <= {drop:g} and a positive least-squares decay rate of "
              "log E (the strict bound E(0)e^(-2 lambda t) is reported as the ratio)", _p6,
              {"drop": 1e-2}),
    ),
    figures=(FigureSpec("energy.png", "Riemann energy with the bound E(0)e^(-2 lambda t) and "
                        "u_1, task 1, none / poor / good", "fig:energy", fig_energy),),
)
