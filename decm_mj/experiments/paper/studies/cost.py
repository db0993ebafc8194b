"""The cost of the executed trajectories under learning (paper sec. V-C,
fig:cost_diff_learning, claims P9, P10).
"""

from __future__ import annotations

from decm_mj.experiments.paper.evidence import (
    TASK_NAMES,
    MissingRuns,
    case_label,
    first_flown,
    fmt,
    mujoco_case,
    need,
    require_runs,
    status_text,
)
from decm_mj.experiments.paper.figures import FigureSpec
from decm_mj.experiments.paper.studies.disturbance import CasesParams, de_ccm_flights
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.experiments.paper.tables import Table, cell
from decm_mj.learning import LEARNING_CASES
from decm_mj.recording.figures import bar_chart


def _cost_pairs(records, learning: str):
    """(task, none run, learned run) per task where both ran to the end (the cost of a run
    that ended early is not comparable), and the reasons of the other tasks."""
    pairs, missing = [], []
    for task in TASK_NAMES:
        try:
            base = need(records, "cost", **mujoco_case(task=task, controller="de-ccm",
                                                       learning="none"))
            other = need(records, "cost", **mujoco_case(task=task, controller="de-ccm",
                                                learning=learning))
        except MissingRuns as exc:
            missing.append(str(exc))
            continue
        ended = [r for r in (base, other) if r.status != "ok"]
        if ended:
            missing.extend(f"{case_label(r.settings)} (not comparable: {status_text(r)})"
                           for r in ended)
        else:
            pairs.append((task, base, other))
    return pairs, missing



def _p9(records):
    pairs, missing = _cost_pairs(records, "good")
    require_runs(pairs, missing)
    checks = [o.value("cost_J") < b.value("cost_J") for _, b, o in pairs]
    parts = [f"{t}: J none {fmt(b.value('cost_J'))}, good {fmt(o.value('cost_J'))}"
             for t, b, o in pairs]
    return Evidence(checks, "; ".join(parts), [n for _, b, o in pairs for n in (b.name, o.name)],
                    missing)



def _p10(records):
    parts, increases, missing_all, runs = [], [], [], []
    for learning in ("poor", "moderate"):
        pairs, missing = _cost_pairs(records, learning)
        missing_all += missing
        for t, b, o in pairs:
            up = o.value("cost_J") > b.value("cost_J")
            increases.append(up)
            runs += [b.name, o.name]
            parts.append(f"{t}/{learning}: J {fmt(o.value('cost_J'))} vs none "
                         f"{fmt(b.value('cost_J'))} ({'higher' if up else 'lower'})")
    require_runs(increases, missing_all)
    # "for some task": one increase decides it; without one, a missing case leaves it open
    outcome = "reproduced" if any(increases) else \
        "undecided" if missing_all else "not reproduced"
    return Evidence(increases, "; ".join(parts), runs, missing_all, outcome=outcome)



def fig_cost(out, records, store, rate):
    groups: dict[str, list] = {}
    for lc in LEARNING_CASES:
        vals = []
        for task in TASK_NAMES:
            r = first_flown(records, "cost", **mujoco_case(task=task, controller="de-ccm",
                                                           learning=lc))
            vals.append(None if r is None else r.value("cost_J"))
        if any(v is not None for v in vals):
            groups[lc] = vals
    if not groups:
        return None
    return bar_chart(out, TASK_NAMES, groups, ylabel="J = int ||u||^2 dt + 5 T",
                     title="Cost of the executed trajectories, DE-CCM (fig:cost_diff_learning)")



def cost_table(records):
    rows = []
    for task in TASK_NAMES:
        row = [task]
        for lc in LEARNING_CASES:
            r = first_flown(records, "cost", **mujoco_case(task=task, controller="de-ccm",
                                                           learning=lc))
            row.append("" if r is None else cell(r.value("cost_J"), "{:.2f}"))
        if any(row[1:]):
            rows.append(tuple(row))
    return Table("cost", "Cost J of the executed trajectories, DE-CCM "
                 "(fig:cost_diff_learning)", ("task", *LEARNING_CASES), tuple(rows),
                 "J = sum ||u||^2 dt + 5 T over the executed run; empty = not run.")



STUDY = Study(
    "cost", "Cost J of the executed trajectories (fig:cost_diff_learning)", de_ccm_flights,
    full=CasesParams(tasks=TASK_NAMES), quick=CasesParams(learning=("none",)),
    tags=("paper",),
    claims=(
        Claim("P9", "good-learning-lowers-cost",
              "Good learning reduces the cost J of the executed trajectory for all tasks",
              "sec. V-C, fig:cost_diff_learning", "J(good) < J(none) for tasks 1-3", _p9),
        Claim("P10", "poor-learning-raises-cost",
              "Poor or moderate learning increases the cost for some tasks",
              "sec. V-C, fig:cost_diff_learning",
              "J(poor) > J(none) or J(moderate) > J(none) for at least one task", _p10),
    ),
    figures=(FigureSpec("cost.png", "Cost J of the executed trajectories per task and "
                        "learning case", "fig:cost_diff_learning", fig_cost),),
    tables=(cost_table,),
)
