"""The input-delay studies (paper sec. V-C, fig:delays, claims P11, P12), the filter
ablation (appendix, fig:filters, P13, P14; without delay P15) and safe exploration
(sec. V-B, fig:safe_explore, P16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

from decm_mj.experiments.claim_helpers import (
    MissingRuns,
    fmt,
    has_collided,
    kf_text,
    kf_value,
    more_robust,
    need,
    require_runs,
    robustness_key,
    robustness_text,
    select,
    spearman,
    status_text,
    tracks,
)
from decm_mj.experiments.flight import RunSettings
from decm_mj.experiments.records import FLOWN, TRANSIENT_S, RunRecord
from decm_mj.experiments.report_figures import (
    FigureSpec,
    fig_delays,
    fig_filters,
    fig_filters_nodelay,
    fig_safe_explore,
)
from decm_mj.experiments.report_tables import delay_table, exploration_table, filter_table
from decm_mj.experiments.study import PROPOSED, Claim, Evidence, Study
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import EXPLORATION_TASKS


def _kf(r: RunRecord) -> str:
    return kf_text(r.settings.get("filter_kf"))


def _kf_name(kf: float | None) -> str:
    """The k_f part of a filter run's directory name ("30", "none")."""
    return "none" if kf is None else f"{kf:g}"


# ------------------------------------------------------------------ delay
@dataclass(frozen=True)
class DelayParams:
    """Task 1 with ``delays_ms`` (ms) x ``controllers`` x ``learning``, filter k_f
    (rad/s); ``duration`` in s (None: the plan's)."""

    delays_ms: tuple[float, ...] = (10.0, 30.0)
    controllers: tuple[str, ...] = (PROPOSED, "rccm")
    learning: tuple[str, ...] = LEARNING_CASES
    filter_kf: float = 30.0
    duration: float | None = None


def delay_flights(p: DelayParams, earlier=()):
    for delay in p.delays_ms:
        for ctrl in p.controllers:
            for learning in p.learning:
                yield (f"delay/{delay:g}ms-{ctrl}-{learning}",
                       RunSettings(task="task1", controller=ctrl, learning=learning,
                                   delay_ms=delay, filter_kf=p.filter_kf, duration=p.duration))


def _pair(records, delay, learning_a, ctrl_a, learning_b, ctrl_b):
    a = need(records, "delay", task="task1", controller=ctrl_a, learning=learning_a,
             delay_ms=delay)
    b = need(records, "delay", task="task1", controller=ctrl_b, learning=learning_b,
             delay_ms=delay)
    return a, b


def _p11(records):
    checks, parts, missing, runs = [], [], [], []
    for delay in (10.0, 30.0):
        for lc in LEARNING_CASES:
            try:
                de, rc = _pair(records, delay, lc, "de-ccm", lc, "rccm")
            except MissingRuns as exc:
                missing.append(str(exc))
                continue
            checks.append(more_robust(de, rc))
            runs += [de.name, rc.name]
            parts.append(f"{delay:g} ms/{lc}: DE-CCM {robustness_text(de)} | RCCM "
                         f"{robustness_text(rc)}")
    require_runs(checks, missing)
    return Evidence(checks, "; ".join(parts), runs, missing)


def _p12(records):
    checks, parts, missing, runs = [], [], [], []
    for delay in (10.0, 30.0):
        for ctrl in ("de-ccm", "rccm"):
            try:
                good, none = _pair(records, delay, "good", ctrl, "none", ctrl)
            except MissingRuns as exc:
                missing.append(str(exc))
                continue
            checks.append(more_robust(good, none))
            runs += [none.name, good.name]
            parts.append(f"{delay:g} ms/{ctrl}: good {robustness_text(good)} | none "
                         f"{robustness_text(none)}")
    require_runs(checks, missing)
    return Evidence(checks, "; ".join(parts), runs, missing)


DELAY = Study(
    "delay", "Input delay, task 1, k_f = 30 (fig:delays)", delay_flights,
    full=DelayParams(), quick=DelayParams(delays_ms=(10.0,), learning=("none",), duration=4.0),
    tags=("paper",),
    # DE-CCM with k_f = 30 holds a 10 ms delay over the quick 4 s (fig:delays; it crashes
    # only at 6.9-7.3 s, docs/findings.md "Not reproduced: input delay")
    quick_verdicts=(("delay/10ms-de-ccm-none", "ok"),),
    claims=(
        Claim("P11", "de-ccm-more-robust-to-delay",
              "DE-CCM is more robust to input delay than RCCM (10 and 30 ms, each learning "
              "case, k_f = 30)", "sec. V-C, fig:delays",
              "in each pair DE-CCM runs to the end and RCCM fails, or both run to the end and "
              f"DE-CCM's mean energy after {TRANSIENT_S:g} s is lower (both failing: not "
              "shown)", _p11),
        Claim("P12", "learning-improves-delay-robustness",
              "Learning improves the robustness of DE-CCM and RCCM against input delay",
              "sec. V-C, fig:delays",
              "good learning more robust than no learning (as in P11) for each delay and "
              "controller", _p12),
    ),
    figures=(FigureSpec("delays.png", "Riemann energy of DE-CCM vs RCCM with 10 and 30 ms "
                        "input delay", "fig:delays", fig_delays),),
    tables=(delay_table,),
)


# ------------------------------------------------------------------ filter
@dataclass(frozen=True)
class FilterParams:
    """DE-CCM, task 1, no learning, with ``delay_ms`` (ms) and each k_f of ``kfs`` (rad/s;
    None = no filter); ``duration`` in s (None: the plan's)."""

    kfs: tuple[float | None, ...] = (1.0, 5.0, 10.0, 30.0, 50.0, 100.0, 200.0, None)
    delay_ms: float = 10.0
    duration: float | None = None


def filter_flights(p: FilterParams, earlier=()):
    for kf in p.kfs:
        yield (f"filter/{p.delay_ms:g}ms-kf-{_kf_name(kf)}",
               RunSettings(task="task1", delay_ms=p.delay_ms, filter_kf=kf,
                           duration=p.duration))


def _filter_runs(records, delay_ms: float, group: str):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms)
            if r.status in FLOWN]
    return sorted(runs, key=kf_value)


def _p13(records, *, rho_min):
    runs = _filter_runs(records, 10.0, "filter")
    if len(runs) < 3:
        raise MissingRuns(f"filter study: {len(runs)} usable runs, need >= 3")
    kfs = [min(kf_value(r), 1e9) for r in runs]
    # rank of robustness: completed runs by mean energy, then failed runs by failure time
    order = sorted(range(len(runs)), key=lambda i: robustness_key(runs[i]))
    badness = [0.0] * len(runs)
    for rank, i in enumerate(order):
        badness[i] = float(rank)
    rho = spearman(kfs, badness)
    outcome = "not checked" if math.isnan(rho) else (
        "reproduced" if rho > rho_min else
        "partly reproduced" if rho > 0 else "not reproduced")
    text = (f"Spearman rho(k_f, worse robustness) = {fmt(rho)}; " +
            "; ".join(f"{_kf(r)}: {robustness_text(r)}" for r in runs))
    return Evidence([outcome == "reproduced"], text, [r.name for r in runs], outcome=outcome)


def _p14(records):
    runs = _filter_runs(records, 10.0, "filter")
    by_kf = {kf_value(r): r for r in runs}
    targets = [by_kf.get(200.0), by_kf.get(math.inf)]
    if any(t is None for t in targets):
        raise MissingRuns("filter study: needs k_f = 200 and no filter with a 10 ms delay")
    low = [r for k, r in by_kf.items() if k <= 100.0]
    checks = [t.status == "failed" for t in targets] + [r.status == "ok" for r in low]
    text = "; ".join(f"{_kf(r)}: {status_text(r)}" for r in runs)
    return Evidence(checks, text, [r.name for r in runs])


FILTER = Study(
    "filter", "Filter ablation, 10 ms delay (fig:filters)", filter_flights,
    full=FilterParams(), quick=FilterParams(kfs=(30.0, 200.0, None), duration=4.0),
    tags=("paper",),
    # without a filter the 10 ms delay diverges (appendix, fig:filters)
    quick_verdicts=(("filter/10ms-kf-none", "crashed"),),
    claims=(
        Claim("P13", "filter-protection-falls-with-kf",
              "The low-pass filter's protection against a 10 ms delay decreases as k_f "
              "increases", "appendix, fig:filters",
              "Spearman correlation of k_f (no filter = infinity) with the robustness rank > "
              "{rho_min:g} (> 0: partly)", _p13, {"rho_min": 0.7},
              quick_outcome="reproduced"),
        # quick: k_f = 200 flies the 4 s (docs/findings.md, "Not reproduced: input delay")
        Claim("P14", "high-kf-diverges",
              "With a 10 ms delay, k_f = 200 and no filter diverge (smaller k_f do not)",
              "appendix, fig:filters",
              "k_f = 200 and no filter end with status failed; every k_f <= 100 runs to the "
              "end", _p14, quick_outcome="partly reproduced"),
    ),
    figures=(FigureSpec("filters.png", "Energy and u_1 of DE-CCM per filter bandwidth, 10 ms "
                        "delay", "fig:filters (appendix)", fig_filters),),
    tables=(partial(filter_table, group="filter",
                    title="Filter ablation, 10 ms delay (fig:filters)"),),
)


def _p15(records, *, spread_max):
    runs = _filter_runs(records, 0.0, "filter-nodelay")
    if len(runs) < 2:
        raise MissingRuns(f"filter study without delay: {len(runs)} usable runs, need >= 2")
    costs = [r.value("cost_J") for r in runs]
    spread = (max(costs) - min(costs)) / min(costs) if all(c is not None for c in costs) \
        else math.inf
    ok = all(tracks(r) for r in runs) and spread < spread_max
    text = (f"relative spread of J {fmt(spread)}; " + "; ".join(
        f"{_kf(r)}: J {fmt(r.value('cost_J'))}, final "
        f"{fmt(r.value('final_position_error_m'), 'mm')} ({status_text(r)})" for r in runs))
    return Evidence([ok], text, [r.name for r in runs])


FILTER_NODELAY = Study(
    "filter-nodelay", "Filter sweep without delay", filter_flights,
    full=FilterParams(kfs=(1.0, 30.0, 200.0, None), delay_ms=0.0), quick=None,
    tags=("paper",),
    claims=(
        Claim("P15", "filter-no-difference-without-delay",
              "Without input delay the filter bandwidth makes little difference",
              "appendix (text)",
              "all runs track and the relative spread of J is < {spread_max:g}", _p15,
              {"spread_max": 0.02}),
    ),
    figures=(FigureSpec("filters_nodelay.png", "The filter sweep without input delay",
                        "appendix (text)", fig_filters_nodelay),),
    tables=(partial(filter_table, group="filter-nodelay", title="Filter sweep without delay"),),
)


# ------------------------------------------------------------------ exploration
@dataclass(frozen=True)
class ExplorationParams:
    """The exploration flights of ``tasks`` (DE-CCM, no learning, the plan's horizon)."""

    tasks: tuple[str, ...] = tuple(t.name for t in EXPLORATION_TASKS)


def exploration_flights(p: ExplorationParams, earlier=()):
    for task in p.tasks:
        yield f"exploration/{task}", RunSettings(task=task)


def _p16(records):
    runs = [r for r in select(records, "exploration") if r.status in FLOWN]
    missing = [f"{r.name} ({r.status})" for r in select(records, "exploration",
                                                         include_skipped=True)
               if r.status not in FLOWN]
    if not runs:
        raise MissingRuns("no exploration runs")
    checks = [r.status == "ok" and not has_collided(r) for r in runs]
    text = "; ".join(f"{r.settings['task']}: {status_text(r)}, min clearance "
                     f"{fmt(r.value('min_clearance_m'), 'mm')}, final "
                     f"{fmt(r.value('final_position_error_m'), 'mm')}" for r in runs)
    return Evidence(checks, text, [r.name for r in runs], missing)


EXPLORATION = Study(
    "exploration", "Safe exploration flights (fig:safe_explore)", exploration_flights,
    full=ExplorationParams(), quick=None, tags=("paper",),
    claims=(
        Claim("P16", "safe-exploration",
              "DE-CCM explores safely: the nine exploration flights end without collision",
              "sec. V-B, fig:safe_explore", "each flight: status ok, no collision", _p16),
    ),
    figures=(FigureSpec("safe_explore.png", "The nine exploration flights", "fig:safe_explore",
                        fig_safe_explore),),
    tables=(exploration_table,),
)

STUDIES = (DELAY, FILTER, FILTER_NODELAY, EXPLORATION)

__all__ = ["DELAY", "EXPLORATION", "FILTER", "FILTER_NODELAY", "STUDIES", "DelayParams",
           "ExplorationParams", "FilterParams", "delay_flights", "exploration_flights",
           "filter_flights"]
