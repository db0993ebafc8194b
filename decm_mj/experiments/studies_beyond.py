"""The studies beyond the paper: Monte-Carlo starts (claim T4), the ODE backend (T3),
measurement noise and mass mismatch, the control period (T2) and the authors' 0.2 m
planner margin (T5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.claim_helpers import (
    TASK_NAMES,
    MissingRuns,
    fmt,
    has_collided,
    need,
    optional,
    require_runs,
    select,
    status_text,
    verdict,
)
from decm_mj.experiments.claim_helpers import mujoco_case as _mj
from decm_mj.experiments.flight import RunSettings
from decm_mj.experiments.records import FLOWN, TRANSIENT_S
from decm_mj.experiments.report_figures import (
    FigureSpec,
    fig_control_dt,
    fig_margin,
    fig_montecarlo,
    fig_ode,
    fig_robustness,
)
from decm_mj.experiments.report_tables import (
    control_dt_table,
    margin_table,
    mc_table,
    ode_table,
    robustness_table,
)
from decm_mj.experiments.study import PROPOSED, Claim, Evidence, Study
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.simulation.mjcf import PlantMismatch


# ------------------------------------------------------------------ Monte Carlo
@dataclass(frozen=True)
class MonteCarloParams:
    """``runs`` maps a controller to its number of seeds per task (seeds 0..N-1); starts
    perturbed uniformly by +-``start_noise`` m; ``duration`` in s (None: the plan's)."""

    tasks: tuple[str, ...] = TASK_NAMES
    runs: tuple[tuple[str, int], ...] = tuple(
        (c, 20 if c == PROPOSED else 10) for c in CONTRACTION_CONTROLLERS)
    start_noise: float = 0.5
    duration: float | None = None

    def __post_init__(self) -> None:
        for ctrl, n in self.runs:
            if not (isinstance(n, int) and n >= 0):
                raise ValueError(f"Monte-Carlo run count for {ctrl!r} must be an integer "
                                 f">= 0, got {n!r}")
        if not (math.isfinite(self.start_noise) and self.start_noise >= 0):
            raise ValueError(f"start_noise must be >= 0 m, got {self.start_noise!r}")


def montecarlo_flights(p: MonteCarloParams, earlier=()):
    for ctrl, n in p.runs:
        for task in p.tasks:
            for seed in range(n):
                yield (f"montecarlo/{task}-{ctrl}-seed{seed}",
                       RunSettings(task=task, controller=ctrl, seed=seed,
                                   start_noise=p.start_noise, duration=p.duration))


def _t4(records):
    runs = [r for r in select(records, "montecarlo", controller="de-ccm") if r.status in FLOWN]
    if not runs:
        raise MissingRuns("no DE-CCM Monte-Carlo runs")
    checks, parts = [], []
    for task in TASK_NAMES:
        rs = [r for r in runs if r.settings["task"] == task]
        if not rs:
            continue
        n_coll = sum(has_collided(r) for r in rs)
        n_fail = sum(r.status != "ok" for r in rs)
        checks.append(n_coll == 0 and n_fail == 0)
        finals = [r.value("final_position_error_m") for r in rs
                  if r.value("final_position_error_m") is not None]
        parts.append(f"{task}: {len(rs)} starts, {n_fail} failed, {n_coll} collided, "
                     f"max final error {fmt(max(finals) if finals else None, 'mm')}")
    return Evidence(checks, "; ".join(parts), [r.name for r in runs])


MONTECARLO = Study(
    "montecarlo", "Monte-Carlo starts", montecarlo_flights,
    full=MonteCarloParams(), quick=MonteCarloParams(tasks=("task1",), runs=(("de-ccm", 2),)),
    tags=("beyond-paper",),
    # DE-CCM is collision-free from perturbed starts (the testbed's claim T4)
    quick_verdicts=(("montecarlo/task1-de-ccm-seed0", "ok"),
                    ("montecarlo/task1-de-ccm-seed1", "ok")),
    claims=(
        Claim("T4", "monte-carlo-collision-free",
              "DE-CCM is collision-free from perturbed starts (Monte Carlo)", "beyond the paper",
              "no DE-CCM Monte-Carlo run fails or collides, per task", _t4,
              quick_outcome="reproduced"),
    ),
    figures=(FigureSpec("montecarlo.png", "Monte-Carlo starts per task and controller",
                        "beyond the paper", fig_montecarlo),),
    tables=(mc_table,),
)


# ------------------------------------------------------------------ ODE backend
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
            pairs.append((need(records, "tracking", **_mj(**kw)), r))
        except MissingRuns as exc:
            missing.append(str(exc))
    require_runs(pairs, missing)
    checks, parts = [], []
    for mj, ode in pairs:
        jm, jo = mj.value("cost_J"), ode.value("cost_J")
        rel = abs(jo - jm) / jm if (jm and jo is not None) else math.inf
        # the same verdict; flights that flew the horizon agree in cost, crashes hit the
        # same obstacle (their costs differ with the end time)
        same = verdict(mj) == verdict(ode) and has_collided(mj) == has_collided(ode) and (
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


ODE = Study(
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


# ------------------------------------------------------------------ robustness
@dataclass(frozen=True)
class RobustnessParams:
    """Task 1 with measurement noise (std, m and rad) and a plant mass factor."""

    measurement_noise: float = 1e-3
    mass_mismatch: float = 1.1
    duration: float | None = None


def robustness_flights(p: RobustnessParams, earlier=()):
    yield ("robustness/task1-measurement-noise",
           RunSettings(task="task1", measurement_noise=p.measurement_noise, duration=p.duration))
    yield ("robustness/task1-mass-mismatch",
           RunSettings(task="task1", mismatch=PlantMismatch(mass=p.mass_mismatch),
                       duration=p.duration))


ROBUSTNESS = Study(
    "robustness", "Measurement noise and mass mismatch", robustness_flights,
    full=RobustnessParams(), quick=None, tags=("beyond-paper",),
    figures=(FigureSpec("robustness.png", "Measurement noise and mass mismatch",
                        "beyond the paper", fig_robustness),),
    tables=(robustness_table,),
)


# ------------------------------------------------------------------ control period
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
CONTROL_DT = Study(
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


# ------------------------------------------------------------------ planner margin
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
        body = optional(records, "tracking", **_mj(task=r.settings["task"],
                                                    controller="de-ccm", learning="none"))
        c = r.value("min_clearance_m")
        clearances.append(c if c is not None else math.inf)
        parts.append(f"{r.settings['task']}: min clearance {fmt(c, 'mm')} (body margin "
                     f"{fmt(None if body is None else body.value('min_clearance_m'), 'mm')}), "
                     f"collided {has_collided(r)}, {status_text(r)}")
    return Evidence([min(clearances) < near_m], "; ".join(parts), [r.name for r in runs])


MARGIN = Study(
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

STUDIES = (MONTECARLO, ODE, ROBUSTNESS, CONTROL_DT, MARGIN)

__all__ = ["CONTROL_DT", "MARGIN", "MONTECARLO", "ODE", "ROBUSTNESS", "STUDIES",
           "ControlDtParams", "MarginParams", "MonteCarloParams", "OdeParams",
           "RobustnessParams"]
