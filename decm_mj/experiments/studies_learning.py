"""The studies of learning on DE-CCM (paper sec. V-B and V-C): the estimated disturbance
(fig:disturbance, claims P7, P8), the Riemann energy (fig:energy, P6) and the cost of the
executed trajectories (fig:cost_diff_learning, P9, P10). Their flights are tracking flights
(the suite merges equal settings into one run).
"""

from __future__ import annotations

from dataclasses import dataclass

from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.experiments.claim_helpers import (
    TASK_NAMES,
    MissingRuns,
    available_runs,
    case_label,
    fmt,
    need,
    require_runs,
    status_text,
)
from decm_mj.experiments.claim_helpers import mujoco_case as _mj
from decm_mj.experiments.flight import RunSettings
from decm_mj.experiments.records import RunRecord
from decm_mj.experiments.report_figures import FigureSpec, fig_cost, fig_disturbance, fig_energy
from decm_mj.experiments.report_tables import cost_table
from decm_mj.experiments.study import PROPOSED, Claim, Evidence, Study
from decm_mj.learning import LEARNING_CASES
from decm_mj.simulation.summary import ENERGY_FLOOR


@dataclass(frozen=True)
class CasesParams:
    """DE-CCM flights of ``tasks`` x ``learning``; ``duration`` in s (None: the plan's)."""

    tasks: tuple[str, ...] = ("task1",)
    learning: tuple[str, ...] = LEARNING_CASES
    duration: float | None = None


def de_ccm_flights(p: CasesParams, earlier=()):
    for task in p.tasks:
        for learning in p.learning:
            yield (f"tracking/{task}-{PROPOSED}-{learning}",
                   RunSettings(task=task, learning=learning, duration=p.duration))


# ------------------------------------------------------------------ disturbance
def _p7(records, *, eeb):
    cases = [_mj(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "good")]
    found, missing = available_runs(records, "disturbance", cases)
    require_runs(found, missing)
    checks, parts = [], []
    for r in found:
        err = r.value("d_est_error_max_N")
        checks.append(err is not None and err <= eeb)
        parts.append(f"{r.settings['learning']}: max |d_est - d| after T_s {fmt(err, 'N')} "
                     f"(EEB {eeb} N, violations {r.value('eeb_violations')})")
    return Evidence(checks, "; ".join(parts), [r.name for r in found], missing)


def _p8(records):
    none = need(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning="none"))
    good = need(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning="good"))
    vals = {k: (none.value(k), good.value(k)) for k in ("d_true_norm_max_N",
                                                        "d_true_norm_mean_N")}
    ok = all(a is not None and b is not None and b < a for a, b in vals.values())
    text = "; ".join(f"{k}: none {fmt(a, 'N')}, good {fmt(b, 'N')}" for k, (a, b) in
                     vals.items())
    return Evidence([ok], text, [none.name, good.name])


DISTURBANCE = Study(
    "disturbance", "Estimated disturbance (fig:disturbance)", de_ccm_flights,
    full=CasesParams(learning=("none", "good")), quick=CasesParams(learning=("none",)),
    tags=("paper",),
    claims=(
        Claim("P7", "estimate-within-eeb",
              "The estimated disturbances stay close to the true ones (task 1; none, good)",
              "sec. V-B, fig:disturbance",
              "max |d_est - d_true| after the first sample period <= EEB = {eeb} N", _p7,
              # the paper's empirical estimation error bound: the estimator's default EEB
              {"eeb": EstimatorSettings().eeb}),
        Claim("P8", "good-learning-avoids-disturbance",
              "Good learning avoids the high-disturbance area (smaller disturbance "
              "encountered, task 1)", "sec. V-B, fig:disturbance",
              "max and mean ||d_true|| along the flight are smaller with good learning", _p8),
    ),
    figures=(FigureSpec("disturbance.png", "True, learned and estimated d_1, task 1, none "
                        "and good", "fig:disturbance", fig_disturbance),),
)


# ------------------------------------------------------------------ energy
def _decreases_exponentially(r: RunRecord, drop: float) -> bool:
    e0, ef, rate = r.value("energy_initial"), r.value("energy_final"), \
        r.value("energy_decay_rate")
    return (r.status == "ok" and e0 is not None and ef is not None and rate is not None
            and e0 > 0 and ef / e0 <= drop and rate > 0)


def _p6(records, *, drop):
    cases = [_mj(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "poor", "good")]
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


ENERGY = Study(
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


# ------------------------------------------------------------------ cost
def _cost_pairs(records, learning: str):
    """(task, none run, learned run) per task where both ran to the end (the cost of a run
    that ended early is not comparable), and the reasons of the other tasks."""
    pairs, missing = [], []
    for task in TASK_NAMES:
        try:
            base = need(records, "cost", **_mj(task=task, controller="de-ccm", learning="none"))
            other = need(records, "cost", **_mj(task=task, controller="de-ccm",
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


COST = Study(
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

STUDIES = (DISTURBANCE, ENERGY, COST)

__all__ = ["COST", "DISTURBANCE", "ENERGY", "STUDIES", "CasesParams", "de_ccm_flights"]
