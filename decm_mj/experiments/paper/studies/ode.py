"""The ODE backend against MuJoCo (beyond the paper, claim T3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from decm_mj.experiments.paper.evidence import (
    MissingRuns,
    first_flown,
    flight_status,
    fmt,
    has_collided,
    mujoco_case,
    need,
    require_runs,
    select,
    status_text,
)
from decm_mj.experiments.paper.figures import CONTROLLER_COLORS, FigureSpec, elapsed, failed_at
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.experiments.paper.tables import Table, cell, mm, sorted_by
from decm_mj.recording.figures import Panel, Series, time_series_figure


@dataclass(frozen=True)
class OdeParams:
    """The tracking study's flights on the ODE backend (only those without learning when
    ``only_none``)."""

    only_none: bool = False



def ode_flights(p: OdeParams, earlier=()):
    for group, name, s in earlier:
        if group == "tracking" and not (p.only_none and s.learning != "none"):
            yield name.replace("tracking/", "ode/", 1), replace(s, backend="ode")



def _t3(records, *, agreement):
    pairs, missing = [], []
    for r in select(records, "ode"):
        kw = {k: r.settings[k] for k in ("task", "controller", "learning")}
        try:
            pairs.append((need(records, "tracking", **mujoco_case(**kw)), r))
        except MissingRuns as exc:
            missing.append(str(exc))
    require_runs(pairs, missing)
    checks, parts = [], []
    for mj, ode in pairs:
        jm, jo = mj.value("cost_J"), ode.value("cost_J")
        rel = abs(jo - jm) / jm if (jm and jo is not None) else math.inf
        # the same verdict; flights that flew the horizon agree in cost, crashes hit the
        # same obstacle (their costs differ with the end time)
        same = flight_status(mj) == flight_status(ode) and has_collided(mj) == has_collided(
            ode) and (
            rel < agreement if mj.status == "ok" else
            (mj.value("crash") or {}).get("obstacle") == (ode.value("crash") or {}).get(
                "obstacle"))
        checks.append(same)
        parts.append(f"{ode.settings['task']}/{ode.settings['controller']}/"
                     f"{ode.settings['learning']}: J {fmt(jm)} vs {fmt(jo)} "
                     f"({fmt(100 * rel)} %), final "
                     f"{fmt(mj.value('final_position_error_m'), 'mm')} vs "
                     f"{fmt(ode.value('final_position_error_m'), 'mm')}, "
                     f"{status_text(mj)} vs {status_text(ode)}")
    return Evidence(checks, "; ".join(parts), [n for a, b in pairs for n in (a.name, b.name)],
                    missing)



def fig_ode(out, records, store, rate):
    series = []
    for r in select(records, "ode", task="task1", learning="none"):
        mj = first_flown(records, "tracking", **mujoco_case(task="task1",
                                                            controller=r.settings["controller"],
                                             learning="none"))
        c = CONTROLLER_COLORS.get(r.settings["controller"], "k")
        for rec, ls, backend in ((mj, "-", "mujoco"), (r, ":", "ode")):
            ro = store.get(rec)
            if ro is not None:
                series.append(Series(f"{r.settings['controller']}, {backend}", elapsed(ro),
                                     ro.energy, {"color": c, "ls": ls}, failed_at(rec)))
    if not series:
        return None
    return time_series_figure(out, [Panel("task 1, no learning: MuJoCo (solid) vs ODE "
                                          "(dotted)", "E", tuple(series), logy=True)],
                              title="Physics backends")



def ode_table(records):
    rows = []
    for r in sorted_by(select(records, "ode", include_skipped=True), "controller", "task",
                     "learning"):
        mj = first_flown(records, "tracking", **mujoco_case(task=r.settings["task"],
                                             controller=r.settings["controller"],
                                             learning=r.settings["learning"]))
        def pair(key, fmt=cell, mj=mj, r=r):
            return f"{fmt(None if mj is None else mj.value(key))} / {fmt(r.value(key))}"
        rows.append((r.settings["task"], r.settings["controller"], r.settings["learning"],
                     f"{'' if mj is None else status_text(mj)} / {status_text(r)}",
                     pair("cost_J", lambda v: cell(v, "{:.2f}")),
                     pair("final_position_error_m", mm),
                     pair("max_position_error_after_1s_m", mm),
                     pair("energy_bound_ratio_max"), pair("collided")))
    return Table("ode", "Tracking on MuJoCo / ODE (RK4 on the analytic model)",
                 ("task", "controller", "learning", "status", "cost J", "final err [mm]",
                  "max err after 1 s [mm]", "energy ratio", "collided"), tuple(rows))



STUDY = Study(
    "ode", "Tracking on MuJoCo / ODE (RK4 on the analytic model)", ode_flights,
    full=OdeParams(), quick=OdeParams(only_none=True), tags=("beyond-paper",),
    claims=(
        Claim("T3", "ode-backend-agrees",
              "The ODE backend reproduces the MuJoCo tracking results",
              "the testbed's --backend ode (docs/run-contract.md)",
              "same verdict and collision flag; flights of the whole horizon: cost J within "
              "{agreement:.0%}; crashes: the same obstacle", _t3, {"agreement": 0.01},
              quick_outcome="reproduced"),
    ),
    figures=(FigureSpec("backends.png", "MuJoCo vs ODE backend, task 1", "beyond the paper",
                        fig_ode),),
    tables=(ode_table,),
)
