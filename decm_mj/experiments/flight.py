"""One experiment end to end: plan (cached), controller, closed-loop flight, outputs.

``run_flight(RunSettings(...))`` is the Python face of ``decm-mj run``; it returns a
:class:`RunResult` and :func:`write_outputs` writes the files of docs/run-contract.md
(``summary.json``, ``rollout.npz``, ``recording.rrd``) into a directory. A run that fails
part-way (status "failed") still writes everything it computed, and so does a run that
raised inside user code (then the exception is re-raised after writing).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from decm_mj.ccm.metric import DEFAULT_METRIC_PATH, Metric, load_metric
from decm_mj.controllers import CONTROLLER_NAMES
from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.estimation.estimator import DEFAULT_EEB, EstimatorSettings
from decm_mj.fileio import git_commit, json_default, sha256_file
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import DEFAULT_TIME_STEPS, FAILURE_SET, STATE_SET, failure_set, get_task
from decm_mj.planning.reference import held_at_goal
from decm_mj.simulation.mjcf import PlantMismatch, check_motor_tau
from decm_mj.simulation.rollout import Rollout
from decm_mj.version import __version__


@dataclass(frozen=True)
class RunSettings:
    """Everything that defines one run (the flags of ``decm-mj run``).

    Times in seconds (delay_ms in milliseconds); margin "body", "paper" or metres;
    filter_kf rad/s or None; eeb N; duration None = the plan's arrival time;
    adaptation_gain: Ad-CCM's Gamma (scalar times I, the authors' metric scaling);
    failure_phidot: the roll-rate bound of the failure rule (rad/s; default 2 pi/3);
    law: the contraction controllers' control law (``decm_mj.controllers.law.LAWS``,
    default "min-norm", the paper's; docs/control-laws.md);
    motor_tau: the rotors' first-order thrust lag (s, 0 = ideal thrust; modelled in MuJoCo);
    measurement_noise: std of the Gaussian noise on the state the controller sees (one
    value or 6, state units; seeded by ``seed``); mismatch: the plant's mass / inertia / arm
    scale factors against the controller's nominal model; disturbance_scale: factor on the
    paper's disturbance field (> 0).
    """

    task: str = "task1"
    controller: str = "de-ccm"
    learning: str = "none"
    delay_ms: float = 0.0
    filter_kf: float | None = None
    eeb: float = DEFAULT_EEB
    seed: int = 0
    start_noise: float = 0.0
    duration: float | None = None
    sim_dt: float = DEFAULT_TIME_STEPS.sim_dt
    control_dt: float = DEFAULT_TIME_STEPS.control_dt
    estimator_dt: float = DEFAULT_TIME_STEPS.estimator_dt
    log_dt: float = DEFAULT_TIME_STEPS.log_dt
    margin: str | float = "body"
    disturbance_sign: float = -1.0
    backend: str = "mujoco"
    mismatch: PlantMismatch | None = None
    measurement_noise: float | tuple[float, ...] | None = None
    progress: bool = False
    adaptation_gain: float = 100.0
    failure_phidot: float = FAILURE_SET.upper[5]
    law: str = "min-norm"
    motor_tau: float = 0.0
    disturbance_scale: float = 1.0

    def __post_init__(self) -> None:
        check_motor_tau(self.motor_tau)
        if not (isinstance(self.disturbance_scale, (int, float))
                and math.isfinite(self.disturbance_scale) and self.disturbance_scale > 0):
            raise ValueError(f"disturbance scale must be positive and finite, got "
                             f"{self.disturbance_scale!r}")
        if self.measurement_noise is not None:
            std = np.atleast_1d(np.asarray(self.measurement_noise, dtype=float))
            if std.shape not in ((1,), (6,)) or not (np.all(np.isfinite(std))
                                                     and np.all(std >= 0)):
                raise ValueError(f"measurement noise std must be one value or 6 values, each "
                                 f">= 0 and finite, got {self.measurement_noise!r}")
        if self.mismatch is not None and not isinstance(self.mismatch, PlantMismatch):
            raise ValueError(f"mismatch must be a PlantMismatch, got {self.mismatch!r}")
        from decm_mj.controllers.law import law_code

        law_code(self.law)  # ValueError naming an unknown law
        if self.controller == "lqr" and self.law != "min-norm":
            raise ValueError(f"law {self.law!r} applies to the contraction controllers only, "
                             "not to lqr")
        get_task(self.task)  # ValueError listing the valid tasks
        if self.controller not in CONTROLLER_NAMES:
            raise ValueError(
                f"unknown controller {self.controller!r}; valid: {', '.join(CONTROLLER_NAMES)}")
        if self.learning not in LEARNING_CASES:
            raise ValueError(
                f"unknown learning case {self.learning!r}; valid: {', '.join(LEARNING_CASES)}")
        if not (math.isfinite(self.delay_ms) and self.delay_ms >= 0):
            raise ValueError(f"delay must be >= 0 ms, got {self.delay_ms!r}")
        if self.filter_kf is not None and not (math.isfinite(self.filter_kf)
                                               and self.filter_kf > 0):
            raise ValueError(f"filter bandwidth k_f must be positive, got {self.filter_kf!r}")
        if not (math.isfinite(self.eeb) and self.eeb >= 0):
            raise ValueError(f"EEB must be >= 0, got {self.eeb!r}")
        if not (math.isfinite(self.adaptation_gain) and self.adaptation_gain > 0):
            raise ValueError(f"adaptation gain must be positive, got {self.adaptation_gain!r}")
        failure_set(self.failure_phidot)  # ValueError naming a bad bound
        if self.disturbance_sign not in (-1.0, 1.0):
            raise ValueError(f"disturbance sign must be -1 or 1, got {self.disturbance_sign!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mismatch"] = None if self.mismatch is None else asdict(self.mismatch)
        return d


@dataclass
class RunResult:
    """The outcome of :func:`run_flight`: the rollout (with its summary), the plan used,
    the planned path (N, 6) and the metric (None for LQR)."""

    settings: RunSettings
    rollout: Rollout
    plan: object
    metric: Metric | None
    provenance: dict = field(default_factory=dict)
    error: BaseException | None = None

    @property
    def summary(self) -> dict:
        return self.rollout.summary




def learned_models(learning: str):
    """(numpy model or None, planner model or None, artifact path or None)."""
    if learning == "none":
        return None, None, None
    from decm_mj.learning import MODELS_DIR, load_learned_model
    from decm_mj.planning.model import as_network_model

    model = load_learned_model(learning)
    return model, as_network_model(model, name=f"learned-{learning}"), (
        MODELS_DIR / f"{learning}.npz")


def planner_settings(margin):
    """The planner settings of a run (the default settings with that clearance margin)."""
    from decm_mj.planning.planner import PlannerSettings

    return PlannerSettings(margin=margin)


def run_flight(settings: RunSettings, metric: Metric | None = None) -> RunResult:
    """Plan (or load the cached plan), build the controller and fly the task.

    Exceptions from user code propagate with ``exc.run_result`` attached (partial results).
    """
    from decm_mj.planning.cache import cached_plan
    from decm_mj.simulation.loop import simulate

    spec = get_task(settings.task)
    learned, planner_model, model_path = learned_models(settings.learning)
    plan, plan_key, _ = cached_plan(spec, planner_model, planner_settings(settings.margin))
    reference = held_at_goal(plan.trajectory, learned)
    if settings.controller == "lqr":
        from decm_mj.controllers.hover import LqrController

        controller = LqrController(reference=reference)
        metric = None
    else:
        from decm_mj.controllers.contraction import make_controller

        metric = metric or load_metric()
        estimator = EstimatorSettings(sample_time=settings.estimator_dt,
                                      filter_kf=settings.filter_kf, eeb=settings.eeb)
        controller = make_controller(settings.controller, metric, reference,
                                     learned_model=learned, estimator=estimator,
                                     adaptation_gain=settings.adaptation_gain,
                                     law=settings.law)
    duration = settings.duration if settings.duration is not None else (
        reference.t_final - reference.t0)
    provenance = {
        "package_version": __version__,
        "git_commit": git_commit(),
        "metric_sha256": sha256_file(DEFAULT_METRIC_PATH) if metric is not None else None,
        "learned_model_sha256": sha256_file(model_path),
        "plan_key": plan_key,
        "python": sys.version.split()[0],
    }
    kwargs = dict(
        reference=reference, x0=spec.state(spec.actual_start),
        disturbance=(PaperDisturbance(settings.disturbance_sign)
                     if settings.disturbance_scale == 1.0 else
                     PaperDisturbance(settings.disturbance_sign, settings.disturbance_scale)),
        duration=duration,
        sim_dt=settings.sim_dt, control_dt=settings.control_dt, log_dt=settings.log_dt,
        delay=settings.delay_ms * 1e-3, backend=settings.backend, seed=settings.seed,
        start_noise=settings.start_noise, mismatch=settings.mismatch,
        measurement_noise=settings.measurement_noise, progress=settings.progress,
        failure_set=failure_set(settings.failure_phidot), motor_tau=settings.motor_tau)
    if settings.controller == "de-ccm":
        kwargs["estimator_dt"] = settings.estimator_dt
    error = None
    try:
        rollout = simulate(controller, **kwargs)
    except Exception as exc:  # user code failed: keep the partial rollout, then re-raise
        rollout = getattr(exc, "partial_rollout", None)
        if rollout is None:
            raise
        error = exc
    _add_controller_fields(rollout, controller)
    result = RunResult(settings, rollout, plan, metric, provenance, error)
    return result


def _add_controller_fields(rollout: Rollout, controller) -> None:
    s = rollout.summary
    us = np.asarray(getattr(controller, "geodesic_us", []), dtype=float)
    s["geodesic_median_us"] = float(np.median(us)) if us.size else None
    s["geodesic_p99_us"] = float(np.percentile(us, 99)) if us.size else None
    theta = getattr(controller, "theta", None)
    if theta is not None and np.size(theta):
        s["adaptive_theta_final"] = [float(v) for v in np.ravel(theta)]
    if len(rollout):
        outside = ~STATE_SET.contains(rollout.x)
        dt = float(np.median(np.diff(rollout.t))) if len(rollout) > 1 else 0.0
        s["time_outside_X_s"] = float(np.count_nonzero(outside) * dt)


def write_outputs(result: RunResult, out_dir: str | os.PathLike, *,
                  recording: bool = True) -> dict:
    """Write summary.json, rollout.npz and (optionally) recording.rrd; returns the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = result.settings
    rollout = result.rollout
    summary = {
        "task": s.task, "controller": s.controller, "law": s.law, "learning": s.learning,
        "delay_ms": s.delay_ms, "filter_kf": s.filter_kf, "eeb": s.eeb, "seed": s.seed,
        "start_noise": s.start_noise, "sim_dt": s.sim_dt, "control_dt": s.control_dt,
        "estimator_dt": s.estimator_dt, "log_dt": s.log_dt, "margin": s.margin,
        "disturbance_sign": s.disturbance_sign, "disturbance_scale": s.disturbance_scale,
        "backend": s.backend,
        "plan_cost_J": result.plan.cost_J,
        "arrival_time_s": result.plan.arrival_time_s,
        "plan_margin_m": result.plan.margin_m,
        **rollout.summary,
        "settings": s.to_dict(),
        "provenance": result.provenance,
    }
    if result.error is not None:
        summary["status"] = "failed"
        summary["reason"] = f"{type(result.error).__name__}: {result.error}"
    rollout.save(out / "rollout.npz")
    if recording:
        from decm_mj.recording.rrd import write_recording

        metric = result.metric
        alpha1 = None if metric is None else 1.0 / metric.w_upper
        rate = float("nan") if metric is None else metric.rate
        path = write_recording(out / "recording.rrd", rollout, result.plan.trajectory.x,
                               rate=rate, alpha1=alpha1,
                               metadata={k: v for k, v in summary.items()
                                         if not isinstance(v, dict)})
        summary["recording"] = str(path)
    else:
        summary["recording"] = None
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default))
    return summary


def run_and_write(settings: RunSettings, out_dir, *, recording: bool = True) -> dict:
    """:func:`run_flight` then :func:`write_outputs`; re-raises a user-code exception after
    writing the partial results."""
    tic = time.perf_counter()
    result = run_flight(settings)
    summary = write_outputs(result, out_dir, recording=recording)
    summary["total_wall_time_s"] = time.perf_counter() - tic
    if result.error is not None:
        raise result.error
    return summary
