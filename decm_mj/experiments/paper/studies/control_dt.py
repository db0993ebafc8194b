"""The control period (beyond the paper, claim T2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decm_mj.experiments.paper.evidence import MissingRuns, fmt, has_collided, select, status_text
from decm_mj.experiments.paper.figures import FigureSpec, colors, elapsed, failed_at
from decm_mj.experiments.paper.records import FLOWN, TRANSIENT_S
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.experiments.paper.tables import RUN_COLUMNS, make_table, value_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.recording.figures import Panel, Series, time_series_figure


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:g}ms"



@dataclass(frozen=True)
class ControlDtParams:
    """Task 1 with each (control_dt, estimator_dt, sim_dt) of ``cases`` (s)."""

    cases: tuple[tuple[float, float, float], ...] = (
        (1e-4, 2e-3, 1e-4), (2e-4, 2e-3, 2e-4), (5e-4, 2e-3, 1e-4), (1e-3, 2e-3, 2e-4),
        (2e-3, 2e-3, 2e-4), (4e-3, 4e-3, 2e-4))
    duration: float | None = None



def control_dt_flights(p: ControlDtParams, earlier=()):
    for control_dt, estimator_dt, sim_dt in p.cases:
        log_dt = max(DEFAULT_TIME_STEPS.log_dt, control_dt)  # a multiple of control_dt
        yield (f"control-dt/{_ms(control_dt)}-Ts{_ms(estimator_dt)}-sim{_ms(sim_dt)}",
               RunSettings(task="task1", control_dt=control_dt, estimator_dt=estimator_dt,
                           sim_dt=sim_dt, log_dt=log_dt, duration=p.duration))



def _t2(records, *, held_ms):
    held_dt = held_ms * 1e-3
    runs = [r for r in select(records, "control-dt") if r.status in FLOWN]
    by_dt = {r.settings["control_dt"]: r for r in runs}
    fine, held = by_dt.get(DEFAULT_TIME_STEPS.control_dt), by_dt.get(held_dt)
    if fine is None or held is None:
        raise MissingRuns(f"control_dt study: needs control_dt = "
                          f"{DEFAULT_TIME_STEPS.control_dt * 1e3:g} ms and "
                          f"{held_dt * 1e3:g} ms")
    rf, rh = fine.value("energy_bound_ratio_max"), held.value("energy_bound_ratio_max")
    degraded = (held.status != "ok" or has_collided(held) or
                (rf is not None and rh is not None and rh > 10 * rf))
    text = "; ".join(
        f"control_dt {r.settings['control_dt'] * 1e3:g} ms (T_s "
        f"{r.settings['estimator_dt'] * 1e3:g} ms): {status_text(r)}, final "
        f"{fmt(r.value('final_position_error_m'), 'mm')}, max after {TRANSIENT_S:g} s "
        f"{fmt(r.value('position_error_after_transient_max_m'), 'mm')}, energy ratio "
        f"{fmt(r.value('energy_bound_ratio_max'))}, collided {has_collided(r)}"
        for r in sorted(runs, key=lambda r: (r.settings["control_dt"],
                                             r.settings["estimator_dt"])))
    return Evidence([degraded], text, [r.name for r in runs])



_HELD_MS = 2.0



def fig_control_dt(out, records, store, rate):
    runs = sorted((r for r in select(records, "control-dt") if r.status in FLOWN),
                  key=lambda r: (r.settings["control_dt"], r.settings["estimator_dt"]))
    energy, err = [], []
    for r, c in zip(runs, colors(len(runs)), strict=True):
        ro = store.get(r)
        if ro is None:
            continue
        t = elapsed(ro)
        label = (f"control_dt {r.settings['control_dt'] * 1e3:g} ms, T_s "
                 f"{r.settings['estimator_dt'] * 1e3:g} ms")
        energy.append(Series(label, t, ro.energy, {"color": c}, failed_at(r)))
        err.append(Series(label, t, np.linalg.norm(ro.x[:, :2] - ro.x_ref[:, :2], axis=1),
                          {"color": c}, failed_at(r)))
    if not energy:
        return None
    return time_series_figure(out, [Panel("Riemann energy", "E", tuple(energy), logy=True),
                                    Panel("position error", "||p - p*|| [m]", tuple(err),
                                          logy=True)], ncols=2,
                              title="control_dt study, task 1, DE-CCM, no learning")



def control_dt_table(records):
    rs = sorted(select(records, "control-dt"), key=lambda r: (r.settings["control_dt"],
                                                             r.settings["estimator_dt"]))
    return make_table("control_dt", "control_dt study (task 1, DE-CCM, no learning)", rs, [
        ("control_dt [ms]", lambda r: r.settings["control_dt"] * 1e3, None),
        ("T_s [ms]", lambda r: r.settings["estimator_dt"] * 1e3, None),
        ("sim_dt [ms]", lambda r: r.settings["sim_dt"] * 1e3, None), *RUN_COLUMNS,
        ("realtime factor", value_of("realtime_factor"), None)],
        "sim_dt differs from the default physics step where control_dt is not a whole "
        "multiple of it (see the sim_dt column).")



STUDY = Study(
    "control-dt", "control_dt study (task 1, DE-CCM, no learning)", control_dt_flights,
    full=ControlDtParams(),
    quick=ControlDtParams(cases=((2e-4, 2e-3, 2e-4), (2e-3, 2e-3, 2e-4))),
    tags=("beyond-paper",),
    claims=(
        Claim("T2", "held-command-degrades",
              f"Holding the DE-CCM command for {_HELD_MS:g} ms degrades tracking",
              "the testbed's timing rule (the law runs at every physics step)",
              "control_dt = {held_ms:g} ms fails, collides, or has an energy ratio > 10x "
              f"that at {DEFAULT_TIME_STEPS.control_dt * 1e3:g} ms", _t2,
              {"held_ms": _HELD_MS}, quick_outcome="reproduced"),
    ),
    figures=(FigureSpec("control_dt.png", "control_dt study", "beyond the paper",
                        fig_control_dt),),
    tables=(control_dt_table,),
)
