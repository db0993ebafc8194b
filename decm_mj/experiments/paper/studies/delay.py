"""The input-delay study (paper sec. V-C, fig:delays, claims P11, P12).
"""

from __future__ import annotations

from dataclasses import dataclass

from decm_mj.experiments.paper.evidence import (
    MissingRuns,
    first_flown,
    more_robust,
    need,
    require_runs,
    robustness_text,
    select,
    status_text,
)
from decm_mj.experiments.paper.figures import (
    LEARNING_COLORS,
    FigureSpec,
    elapsed,
    energy_panels,
    failed_at,
)
from decm_mj.experiments.paper.records import TRANSIENT_S
from decm_mj.experiments.paper.study import PROPOSED, Claim, Evidence, Study
from decm_mj.experiments.paper.tables import make_table, mm, setting_of, sorted_by, value_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.learning import LEARNING_CASES
from decm_mj.recording.figures import Series, time_series_figure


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



def fig_delays(out, records, store, rate):
    panels = []
    for delay in (10.0, 30.0):
        series, t_end = [], 0.0
        for lc in LEARNING_CASES:
            for ctrl, ls in (("de-ccm", "-"), ("rccm", "--")):
                r = first_flown(records, "delay", task="task1", controller=ctrl, learning=lc,
                         delay_ms=delay)
                ro = store.get(r)
                if ro is None:
                    continue
                t = elapsed(ro)
                t_end = max(t_end, float(t[-1]))
                series.append(Series(f"{ctrl}, {lc}", t, ro.energy,
                                     {"color": LEARNING_COLORS[lc], "ls": ls}, failed_at(r)))
        if series:
            panels += energy_panels(f"{delay:g} ms input delay (k_f = 30)", series, t_end)
    if not panels:
        return None
    return time_series_figure(out, panels, ncols=2, title="Riemann energy, DE-CCM (solid) "
                              "vs RCCM (dashed) under input delay (fig:delays)")



def delay_table(records):
    rs = sorted_by(select(records, "delay", include_skipped=True), "delay_ms", "learning",
                 "controller")
    return make_table("delay", "Input delay, task 1, k_f = 30 (fig:delays)", rs, [
        ("delay [ms]", setting_of("delay_ms"), None), ("controller", setting_of("controller"),
                                                       None),
        ("learning", setting_of("learning"), None), ("status", status_text, None),
        ("energy peak", value_of("energy_peak"), None), ("energy mean", value_of("energy_mean"),
                                                         None),
        (f"peak after {TRANSIENT_S:g} s", value_of("energy_after_transient_peak"), None),
        (f"mean after {TRANSIENT_S:g} s", value_of("energy_after_transient_mean"), None),
        (f"std(u1 - u2) after {TRANSIENT_S:g} s [N]", value_of("u_diff_std_after_transient_N"),
         None),
        ("final err [mm]", value_of("final_position_error_m"), mm),
        ("collided", value_of("collided"), None)],
        "RCCM has no estimator: k_f does not affect it.")



STUDY = Study(
    "delay", "Input delay, task 1, k_f = 30 (fig:delays)", delay_flights,
    full=DelayParams(), quick=DelayParams(delays_ms=(10.0,), learning=("none",), duration=4.0),
    tags=("paper",),
    # DE-CCM with k_f = 30 holds a 10 ms delay over the quick 4 s (fig:delays; it crashes
    # only at 6.9-7.3 s, docs/findings.md "Not reproduced: input delay")
    quick_statuses=(("delay/10ms-de-ccm-none", "ok"),),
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
