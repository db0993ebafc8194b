"""The authors' 0.2 m planner margin against the body margin (beyond the paper,
claim T5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from decm_mj.experiments.paper.evidence import (
    TASK_NAMES,
    MissingRuns,
    first_flown,
    fmt,
    has_collided,
    mujoco_case,
    optional,
    select,
    status_text,
)
from decm_mj.experiments.paper.figures import TASK_COLORS, FigureSpec, elapsed, failed_at
from decm_mj.experiments.paper.records import FLOWN
from decm_mj.experiments.paper.study import PROPOSED, Claim, Evidence, Study
from decm_mj.experiments.paper.tables import RUN_COLUMNS, make_table, setting_of, value_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.recording.figures import Panel, Series, time_series_figure


@dataclass(frozen=True)
class MarginParams:
    """DE-CCM on ``tasks`` planned with the authors' 0.2 m margin (``--margin paper``)."""

    tasks: tuple[str, ...] = TASK_NAMES
    duration: float | None = None



def margin_flights(p: MarginParams, earlier=()):
    for task in p.tasks:
        yield (f"margin-paper/{task}-{PROPOSED}-none",
               RunSettings(task=task, margin="paper", duration=p.duration))



def _t5(records, *, near_m):
    runs = [r for r in select(records, "margin-paper") if r.status in FLOWN]
    if not runs:
        raise MissingRuns("no --margin paper runs")
    parts, clearances = [], []
    for r in runs:
        body = optional(records, "tracking", **mujoco_case(task=r.settings["task"],
                                                    controller="de-ccm", learning="none"))
        c = r.value("min_clearance_m")
        clearances.append(c if c is not None else math.inf)
        parts.append(f"{r.settings['task']}: min clearance {fmt(c, 'mm')} (body margin "
                     f"{fmt(None if body is None else body.value('min_clearance_m'), 'mm')}), "
                     f"collided {has_collided(r)}, {status_text(r)}")
    return Evidence([min(clearances) < near_m], "; ".join(parts), [r.name for r in runs])



def fig_margin(out, records, store, rate):
    series = []
    for r in select(records, "margin-paper"):
        body = first_flown(records, "tracking", **mujoco_case(task=r.settings["task"],
                                                              controller="de-ccm",
                                               learning="none"))
        c = TASK_COLORS.get(r.settings["task"], "k")
        for rec, ls, label in ((body, "-", "body"), (r, "--", "paper 0.2 m")):
            ro = store.get(rec)
            if ro is not None:
                series.append(Series(f"{r.settings['task']}, margin {label}", elapsed(ro),
                                     ro.clearance, {"color": c, "ls": ls}, failed_at(rec)))
    if not series:
        return None
    return time_series_figure(out, [Panel("clearance to the obstacles", "clearance [m]",
                                          tuple(series), ylim=(-0.05, 1.0))],
                              title="Planner margin: body (solid) vs the authors' 0.2 m")



def margin_table(records):
    rs = []
    for r in sorted(select(records, "margin-paper"), key=lambda r: r.name):
        body = first_flown(records, "tracking", **mujoco_case(task=r.settings["task"],
                                                              controller="de-ccm",
                                               learning="none"))
        rs += [x for x in (body, r) if x is not None]
    return make_table("margin", "Planner margin: body vs the authors' 0.2 m (DE-CCM, none)", rs, [
        ("task", setting_of("task"), None), ("margin", setting_of("margin"), None),
        ("plan margin [m]", value_of("plan_margin_m"), None), *RUN_COLUMNS])



STUDY = Study(
    "margin-paper", "Planner margin: body vs the authors' 0.2 m (DE-CCM, none)", margin_flights,
    full=MarginParams(), quick=None, tags=("beyond-paper",),
    claims=(
        Claim("T5", "paper-margin-near-miss",
              "With the authors' 0.2 m margin a rotor arm passes within about 1 cm of an "
              "obstacle", "the testbed's --margin paper (docs/run-contract.md)",
              "min clearance over tasks 1-3 < {near_m:g} m", _t5, {"near_m": 0.03}),
    ),
    figures=(FigureSpec("margin.png", "Clearance with the body margin and the authors' 0.2 m "
                        "margin", "beyond the paper", fig_margin),),
    tables=(margin_table,),
)
