"""The tracking study (paper sec. V-B, fig:results-diff-learning): DE-CCM on tasks 1-3
under each learning case, the baselines on task 1 under each case and on tasks 2-3 without
learning; its claims P1-P5 (the paper's) and T1, T6, T7 (the testbed's acceptance and
Theorem 1 along the flights), its figures and its table.
"""

from __future__ import annotations

from dataclasses import dataclass

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.paper.evidence import (
    TASK_NAMES,
    TRACKING_FINAL_ERROR_M,
    available_runs,
    certificate_held,
    first_flown,
    fmt,
    has_collided,
    mujoco_case,
    need,
    optional,
    require_runs,
    select,
    status_text,
    tracks,
)
from decm_mj.experiments.paper.figures import CONTROLLER_COLORS, TASK_COLORS, FigureSpec
from decm_mj.experiments.paper.records import TRANSIENT_S, RunRecord
from decm_mj.experiments.paper.study import BASELINES, PROPOSED, Claim, Evidence, Study
from decm_mj.experiments.paper.tables import RUN_COLUMNS, make_table, setting_of, sorted_by
from decm_mj.experiments.settings import RunSettings
from decm_mj.learning import LEARNING_CASES
from decm_mj.recording.figures import PathPanel, PathSeries, paths_figure
from decm_mj.simulation.certificate import DEFAULT_FLOOR_M, DEFAULT_TOLERANCE
from decm_mj.simulation.summary import ENERGY_FLOOR

_FINAL_MM = f"{TRACKING_FINAL_ERROR_M * 1e3:g}"



@dataclass(frozen=True)
class TrackingParams:
    """DE-CCM flies ``tasks`` x ``learning``; each baseline flies task 1 under every case of
    ``baseline_learning`` (the paper's figure) and the other ``baseline_tasks`` without
    learning (the tasks 1-3 acceptance table). ``duration`` in s (None: the plan's
    arrival time)."""

    tasks: tuple[str, ...] = TASK_NAMES
    learning: tuple[str, ...] = LEARNING_CASES
    baselines: tuple[str, ...] = BASELINES
    baseline_learning: tuple[str, ...] = LEARNING_CASES
    baseline_tasks: tuple[str, ...] = TASK_NAMES
    duration: float | None = None



def tracking_flights(p: TrackingParams, earlier=()):
    for task in p.tasks:
        for learning in p.learning:
            yield (f"tracking/{task}-{PROPOSED}-{learning}",
                   RunSettings(task=task, controller=PROPOSED, learning=learning,
                               duration=p.duration))
    for ctrl in p.baselines:
        for task in p.baseline_tasks:
            for learning in (p.baseline_learning if task == "task1" else ("none",)):
                yield (f"tracking/{task}-{ctrl}-{learning}",
                       RunSettings(task=task, controller=ctrl, learning=learning,
                                   duration=p.duration))



def steady_error(r: RunRecord) -> float | None:
    """Max position error after the transient (TRANSIENT_S), else after 1 s (the summary's
    max_position_error_after_1s_m) for shorter runs (m); None for runs shorter than 1 s."""
    e = r.value("position_error_after_transient_max_m")
    if e is not None:
        return e
    simulated = r.value("simulated_s", r.value("duration_s"))
    if simulated is not None and simulated < 1.0:
        return None
    return r.value("max_position_error_after_1s_m")



def _strong_deviation(r: RunRecord, ref: RunRecord, factor: float, min_m: float) -> bool:
    if r.status != "ok" or has_collided(r):
        return True
    e, e_ref = steady_error(r), steady_error(ref)
    return e is not None and e_ref is not None and e >= min_m and e >= factor * e_ref



def _de_ccm_cases():
    return [mujoco_case(task=t, controller="de-ccm", learning=lc)
            for t in TASK_NAMES for lc in LEARNING_CASES]



def _p1(records):
    found, missing = available_runs(records, "tracking", _de_ccm_cases())
    require_runs(found, missing)
    parts = [f"{r.settings['task']}/{r.settings['learning']}: "
             f"{'tracks' if tracks(r) else 'does not track'} ({status_text(r)}, final "
             f"{fmt(r.value('final_position_error_m'), 'mm')}, max after {TRANSIENT_S:g} s "
             f"{fmt(steady_error(r), 'mm')}"
             f"{', collided' if has_collided(r) else ''})" for r in found]
    return Evidence([tracks(r) for r in found], "; ".join(parts), [r.name for r in found],
                    missing)



_DISPLAY = {"ccm": "CCM", "ad-ccm": "Ad-CCM"}



def _deviation(records, ctrl: str, learning: str, factor: float, min_m: float):
    other = need(records, "tracking", **mujoco_case(task="task1", controller=ctrl,
                                                    learning=learning))
    de = need(records, "tracking", **mujoco_case(task="task1", controller="de-ccm",
                                                 learning=learning))
    text = (f"{_DISPLAY[ctrl]}/{learning}: {status_text(other)}, max error after {TRANSIENT_S:g} s "
            f"{fmt(steady_error(other), 'mm')}, final "
            f"{fmt(other.value('final_position_error_m'), 'mm')}, collided "
            f"{has_collided(other)}; DE-CCM/{learning}: {status_text(de)}, max error after "
            f"{TRANSIENT_S:g} s {fmt(steady_error(de), 'mm')}")
    return Evidence([_strong_deviation(other, de, factor, min_m)], text, [other.name, de.name])



def _p2(records, *, factor, min_m):
    return _deviation(records, "ccm", "none", factor, min_m)



def _p3(records):
    cases = [mujoco_case(task="task1", controller="ccm", learning=lc) for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    not_good = [r for r in found if r.settings["learning"] != "good"]
    good = [r for r in found if r.settings["learning"] == "good"]
    checks = []
    if not_good:
        checks.append(any(has_collided(r) for r in not_good))
    if good:
        checks.append(not has_collided(good[0]))
    parts = [f"CCM/{r.settings['learning']}: collided {has_collided(r)}, min clearance "
             f"{fmt(r.value('min_clearance_m'), 'mm')} ({status_text(r)})" for r in found]
    return Evidence(checks, "; ".join(parts), [r.name for r in found], missing,
                    flown=len(found))



def _p4(records, *, factor, min_m):
    return _deviation(records, "ad-ccm", "moderate", factor, min_m)



def _p5(records):
    cases = [mujoco_case(task="task1", controller="rccm", learning=lc) for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    parts = []
    for r in found:
        de = optional(records, "tracking", **mujoco_case(task="task1", controller="de-ccm",
                                                  learning=r.settings["learning"]))
        de_txt = "" if de is None else (
            f" vs DE-CCM final {fmt(de.value('final_position_error_m'), 'mm')}")
        parts.append(f"RCCM/{r.settings['learning']}: {status_text(r)}, saturated "
                     f"{r.value('saturated_samples')} of {r.value('control_samples')} samples, "
                     f"final {fmt(r.value('final_position_error_m'), 'mm')}{de_txt}")
    return Evidence([tracks(r) for r in found], "; ".join(parts), [r.name for r in found],
                    missing)



def _t1(records, *, steady_m):
    cases = [mujoco_case(task=t, controller="de-ccm", learning="none") for t in TASK_NAMES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    checks, parts = [], []
    for r in found:
        late = r.value("position_error_after_transient_max_m")
        checks.append(tracks(r) and late is not None and late < steady_m)
        parts.append(f"{r.settings['task']}: final {fmt(r.value('final_position_error_m'), 'mm')}"
                     f", max after {TRANSIENT_S:g} s {fmt(late, 'mm')}, collided "
                     f"{has_collided(r)}, energy "
                     f"ratio {fmt(r.value('energy_bound_ratio_max'))}, saturated "
                     f"{r.value('saturated_samples')}, time outside X "
                     f"{fmt(r.value('certificate.hypotheses.H_X.time_outside_s'), 's')}")
    return Evidence(checks, "; ".join(parts), [r.name for r in found], missing)



def _t6(records):
    found, missing = available_runs(records, "tracking", _de_ccm_cases())
    require_runs(found, missing)
    ratios = [r.value("energy_bound_ratio_max") for r in found]
    checks = [r.status == "ok" and v is not None and v <= 1.0 for r, v in
              zip(found, ratios, strict=True)]
    parts = [f"{r.settings['task']}/{r.settings['learning']}: {fmt(v)}"
             for r, v in zip(found, ratios, strict=True)]
    head = f"max E(t)/(E(0)(e^(-2 lambda t)+{ENERGY_FLOOR:g})): "
    return Evidence(checks, head + "; ".join(parts), [r.name for r in found], missing)



def certificate_outcome(r: RunRecord) -> str:
    """A flight's certificate in words: held; the conclusion violated (first time and ratio,
    and what explains it); or n/a with its reason code."""
    block = r.value("certificate") or {}
    held = certificate_held(r)
    if held is True:
        return "held"
    conclusion = block.get("conclusion") or {}
    if held is False:
        causes = sorted({name for ep in conclusion.get("violation_episodes") or []
                         for name in ep.get("explained_by") or []})
        why = ", ".join(causes) if causes else "unexplained"
        return (f"violated at {fmt(conclusion.get('first_violation_s'), 's')} (ratio "
                f"{fmt(conclusion.get('first_violation_ratio'))}; {why})")
    return f"n/a ({block.get('reason_code') or 'no certificate'})"



def _certificate_text(r: RunRecord) -> str:
    return f"{r.settings['task']}/{r.settings['learning']}: {certificate_outcome(r)}"



def _t7(records):
    found, missing = available_runs(records, "tracking", _de_ccm_cases())
    require_runs(found, missing)
    held = [certificate_held(r) for r in found]
    head = (f"held on {sum(h is True for h in held)} of {len(found)} flights, conclusion "
            f"violated on {sum(h is False for h in held)}, n/a on "
            f"{sum(h is None for h in held)}; ")
    return Evidence([h is True for h in held],
                    head + "; ".join(_certificate_text(r) for r in found),
                    [r.name for r in found], missing)



#: "Deviates strongly": max position error after the transient at least ``factor`` times
#: DE-CCM's under the same learning case, and at least ``min_m`` (m).
_DEVIATION = {"factor": 3.0, "min_m": 0.3}



_DEVIATION_TEXT = (f"fails, collides, or its max position error after {TRANSIENT_S:g} s is "
                   ">= {factor:g}x DE-CCM's and >= {min_m:g} m")



_FIG = "sec. V-B, fig:results-diff-learning (bottom)"



def fig_tracking_tasks(out, records, store, rate):
    panels = []
    for lc in LEARNING_CASES:
        paths = []
        for task in TASK_NAMES:
            r = first_flown(records, "tracking", **mujoco_case(task=task, controller="de-ccm",
                                                               learning=lc))
            ro = store.get(r)
            if ro is None:
                continue
            c = TASK_COLORS[task]
            paths.append(PathSeries(f"{task} planned", ro.x_ref[:, :2], True, c))
            paths.append(PathSeries(f"{task} actual", ro.x[:, :2], False, c,
                                    r.status == "failed"))
        if paths:
            panels.append(PathPanel(f"DE-CCM, {lc} learning", tuple(paths)))
    if not panels:
        return None
    return paths_figure(out, panels, ncols=4, title="Planned (dashed) and executed paths, "
                        "DE-CCM (fig:results-diff-learning, top)")



def fig_tracking_controllers(out, records, store, rate):
    panels = []
    for lc in LEARNING_CASES:
        paths = []
        for ctrl in CONTRACTION_CONTROLLERS:
            r = first_flown(records, "tracking", **mujoco_case(task="task1", controller=ctrl,
                                                               learning=lc))
            ro = store.get(r)
            if ro is None:
                continue
            if not paths:
                paths.append(PathSeries("planned", ro.x_ref[:, :2], True, "k"))
            paths.append(PathSeries(ctrl, ro.x[:, :2], False, CONTROLLER_COLORS[ctrl],
                                    r.status == "failed"))
        if paths:
            panels.append(PathPanel(f"task 1, {lc} learning", tuple(paths)))
    if not panels:
        return None
    return paths_figure(out, panels, ncols=4, title="Task 1 with DE-CCM, Ad-CCM, RCCM, CCM "
                        "(fig:results-diff-learning, bottom); x = run failed")



def tracking_table(records):
    rs = sorted_by(select(records, "tracking", include_skipped=True), "controller", "task",
                 "learning")
    return make_table("tracking", "Tracking, MuJoCo (fig:results-diff-learning)", rs, [
        ("task", setting_of("task"), None), ("controller", setting_of("controller"), None),
        ("learning", setting_of("learning"), None), *RUN_COLUMNS])



STUDY = Study(
    "tracking", "Tracking, MuJoCo (fig:results-diff-learning)", tracking_flights,
    full=TrackingParams(),
    quick=TrackingParams(tasks=("task1",), learning=("none",), baselines=("ccm", "rccm"),
                         baseline_learning=("none",), baseline_tasks=("task1",)),
    tags=("paper",),
    # DE-CCM and RCCM track task 1 without learning (sec. V-B; P5); CCM without learning
    # collides (sec. V-B, "occasionally collides"; docs/findings.md: into obstacle 2)
    quick_statuses=(("tracking/task1-de-ccm-none", "ok"), ("tracking/task1-rccm-none", "ok"),
                    ("tracking/task1-ccm-none", "crashed")),
    claims=(
        Claim("P1", "de-ccm-tracks-every-task",
              "DE-CCM tracks the planned trajectories of tasks 1-3 under every learning case",
              "sec. V-B, fig:results-diff-learning (top)",
              f"each run: status ok, no collision, final position error < {_FINAL_MM} mm",
              _p1),
        Claim("P2", "ccm-deviates-without-learning",
              "CCM deviates strongly from the plan without learning (task 1)", _FIG,
              "CCM/none " + _DEVIATION_TEXT, _p2, _DEVIATION, quick_outcome="reproduced"),
        Claim("P3", "ccm-collides-unless-good-learning",
              "CCM occasionally collides with obstacles, except with good learning", _FIG,
              "some CCM run among none/poor/moderate collides; CCM/good does not", _p3),
        Claim("P4", "ad-ccm-poor-under-moderate-learning",
              "Ad-CCM tracks poorly under moderate learning (task 1)", _FIG,
              "Ad-CCM/moderate " + _DEVIATION_TEXT + " (against DE-CCM/moderate)", _p4,
              _DEVIATION),
        Claim("P5", "rccm-tracks-without-delay",
              "RCCM performs similarly to DE-CCM without input delay (task 1)", _FIG,
              "each RCCM run tracks (criterion of P1)", _p5),
        # quick: 0.155 m after 3 s on task 1 (docs/findings.md, "Error after 3 s on task 1")
        Claim("T1", "acceptance-tasks-1-3",
              "Acceptance: DE-CCM without learning tracks tasks 1-3 from their offset starts",
              "the testbed's acceptance criteria",
              f"status ok, no collision, final error < {_FINAL_MM} mm, position error "
              f"after {TRANSIENT_S:g} s < " + "{steady_m:g} m", _t1, {"steady_m": 0.1},
              quick_outcome="not reproduced"),
        # quick: the energy ratio is 6.23 on task 1 (docs/findings.md, "Energy ratio above 1")
        Claim("T6", "energy-bound-along-flights",
              "Theorem 1's energy bound E(t) <= E(0) e^(-2 lambda t) holds along the DE-CCM "
              "tracking flights", "Theorem 1 (its conditions do not all hold in this testbed)",
              f"energy_bound_ratio_max <= 1 (relative floor {ENERGY_FLOOR:g}, saturated and "
              "non-converged samples excluded)", _t6, quick_outcome="not reproduced"),
        # quick: held only on task 3 moderate and good (docs/findings.md, "The paper's
        # experiments")
        Claim("T7", "certificate-holds",
              "Theorem 1's promise holds on the DE-CCM tracking flights (tasks 1-3, every "
              "learning case)", "Theorem 1 (the summary's certificate block, "
              "docs/run-contract.md)",
              "certificate held: the static hypotheses hold, and on every span where the "
              "applied input is in U, the robust Riemann energy condition and the EEB hold, "
              "the geodesic converged and the reference is a trajectory of the model, "
              f"E(t) <= (1 + {DEFAULT_TOLERANCE:g}) min_s E(s) e^(-2 lambda (t - s)) + E_f, "
              f"E_f the energy of a {DEFAULT_FLOOR_M * 1e3:g} mm offset",
              _t7, quick_outcome="not reproduced"),
    ),
    figures=(
        FigureSpec("tracking_tasks.png", "Planned and executed paths of tasks 1-3 with "
                   "DE-CCM per learning case", "fig:results-diff-learning (top)",
                   fig_tracking_tasks),
        FigureSpec("tracking_controllers.png", "Task 1 with DE-CCM, Ad-CCM, RCCM and CCM per "
                   "learning case", "fig:results-diff-learning (bottom)",
                   fig_tracking_controllers),
    ),
    tables=(tracking_table,),
)
