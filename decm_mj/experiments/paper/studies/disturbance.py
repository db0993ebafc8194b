"""The estimated disturbance (paper sec. V-B, fig:disturbance, claims P7, P8): DE-CCM on
tasks 1-3 under each learning case (tracking flights: the suite merges equal settings).
"""

from __future__ import annotations

from dataclasses import dataclass

from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.experiments.paper.evidence import (
    available_runs,
    first_flown,
    fmt,
    mujoco_case,
    need,
    require_runs,
)
from decm_mj.experiments.paper.figures import FigureSpec, elapsed
from decm_mj.experiments.paper.study import PROPOSED, Claim, Evidence, Study
from decm_mj.experiments.settings import RunSettings
from decm_mj.learning import LEARNING_CASES
from decm_mj.recording.figures import Panel, Series, time_series_figure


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



def _p7(records, *, eeb):
    cases = [mujoco_case(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "good")]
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
    none = need(records, "disturbance", **mujoco_case(task="task1", controller="de-ccm",
                                                      learning="none"))
    good = need(records, "disturbance", **mujoco_case(task="task1", controller="de-ccm",
                                                      learning="good"))
    vals = {k: (none.value(k), good.value(k)) for k in ("d_true_norm_max_N",
                                                        "d_true_norm_mean_N")}
    ok = all(a is not None and b is not None and b < a for a, b in vals.values())
    text = "; ".join(f"{k}: none {fmt(a, 'N')}, good {fmt(b, 'N')}" for k, (a, b) in
                     vals.items())
    return Evidence([ok], text, [none.name, good.name])



def fig_disturbance(out, records, store, rate):
    panels = []
    for lc in ("none", "good"):
        r = first_flown(records, "disturbance", **mujoco_case(task="task1", controller="de-ccm",
                                                              learning=lc))
        ro = store.get(r)
        if ro is None:
            continue
        t = elapsed(ro)
        panels.append(Panel(f"task 1, {lc} learning", "d_1 [N]", (
            Series("d_1 (true)", t, ro.d_true[:, 0], {"color": "k"}),
            Series("hat d_1 (learned)", t, ro.d_learned[:, 0], {"color": "tab:green",
                                                                 "ls": "--"}),
            Series("check d_1 (estimated)", t, ro.d_est[:, 0], {"color": "tab:red",
                                                                "lw": 0.8}))))
    if not panels:
        return None
    return time_series_figure(out, panels, ncols=2, title="True, learned and estimated "
                              "disturbance (fig:disturbance)")



STUDY = Study(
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
