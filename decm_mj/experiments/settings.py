"""The settings of one flight (:class:`RunSettings`): every flag of ``decm-mj run``, with
its default from the one place that owns it (controllers, learning, estimation, time steps)
and its validation (a ValueError naming the bad value)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from decm_mj.ccm.metric import resolve_metric_path
from decm_mj.controllers import CONTROLLER_NAMES, DEFAULT_ADAPTATION_GAIN
from decm_mj.estimation.estimator import DEFAULT_EEB
from decm_mj.learning import resolve_learning_path
from decm_mj.params import DEFAULT_TIME_STEPS, get_task
from decm_mj.simulation.mjcf import PlantMismatch, check_motor_tau


@dataclass(frozen=True)
class RunSettings:
    """Everything that defines one run (the flags of ``decm-mj run``).

    Times in seconds (delay_ms in milliseconds); margin "body", "paper" or metres;
    filter_kf rad/s or None; eeb N; duration None = the plan's arrival time;
    adaptation_gain: Ad-CCM's Gamma (scalar times I);
    learning: a learning case (none, poor, moderate, good) or the path of a learned-model
    file written by ``decm-mj train --out``; metric: ``own`` (the project's synthesized
    metric), ``authors`` (the paper authors' published metric) or the path of a metric file
    written by ``decm-mj synth-ccm``;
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
    adaptation_gain: float = DEFAULT_ADAPTATION_GAIN
    metric: str = "own"
    law: str = "min-norm"
    motor_tau: float = 0.0
    disturbance_scale: float = 1.0
    # -- predictor feedback (stand-in until the settings scheme declares them) ----------
    #: "none" or "model" (decm_mj.controllers.predictor); assumed_delay_ms: the delay the
    #: predictor assumes (ms, None = the plant's delay_ms)
    predictor: str = "none"
    assumed_delay_ms: float | None = None
    #: the motor lag the predictor models (s; 0 = none)
    assumed_motor_tau: float = 0.0

    def __post_init__(self) -> None:
        self._check_predictor()
        # numpy scalars (e.g. from a sweep's arrays) as plain Python numbers: equal values,
        # plain in messages and in JSON
        for name in ("delay_ms", "filter_kf", "eeb", "start_noise", "duration", "sim_dt",
                     "control_dt", "estimator_dt", "log_dt", "margin", "disturbance_sign",
                     "adaptation_gain", "measurement_noise", "motor_tau",
                     "disturbance_scale"):
            value = getattr(self, name)
            if isinstance(value, np.floating | np.integer):
                object.__setattr__(self, name, float(value))
        if isinstance(self.seed, np.integer):
            object.__setattr__(self, "seed", int(self.seed))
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
        resolve_learning_path(self.learning)  # ValueError for an unknown name
        resolve_metric_path(self.metric)  # MetricError (a ValueError) for an unknown name
        if not (math.isfinite(self.delay_ms) and self.delay_ms >= 0):
            raise ValueError(f"delay must be >= 0 ms, got {self.delay_ms!r}")
        if self.filter_kf is not None and not (math.isfinite(self.filter_kf)
                                               and self.filter_kf > 0):
            raise ValueError(f"filter bandwidth k_f must be positive, got {self.filter_kf!r}")
        if not (math.isfinite(self.eeb) and self.eeb >= 0):
            raise ValueError(f"EEB must be >= 0, got {self.eeb!r}")
        if not (math.isfinite(self.adaptation_gain) and self.adaptation_gain > 0):
            raise ValueError(f"adaptation gain must be positive, got {self.adaptation_gain!r}")
        if self.disturbance_sign not in (-1.0, 1.0):
            raise ValueError(f"disturbance sign must be -1 or 1, got {self.disturbance_sign!r}")

    def _check_predictor(self) -> None:
        from decm_mj.controllers.predictor import PREDICTORS

        if self.predictor not in PREDICTORS:
            raise ValueError(f"unknown predictor {self.predictor!r}; valid: "
                             f"{', '.join(PREDICTORS)}")
        if self.predictor != "none" and self.controller == "lqr":
            raise ValueError("predictor applies to the contraction controllers only, not lqr")
        m = self.assumed_motor_tau
        if not (isinstance(m, (int, float)) and math.isfinite(m) and m >= 0):
            raise ValueError(f"assumed motor tau must be >= 0 s, got {m!r}")
        if m > 0 and (self.predictor == "none" or self.controller == "ad-ccm"):
            raise ValueError("--assumed-motor-tau needs --predictor model and a controller "
                             "other than ad-ccm")
        a = self.assumed_delay_ms
        if a is not None and not (isinstance(a, (int, float)) and math.isfinite(a) and a >= 0):
            raise ValueError(f"assumed delay must be >= 0 ms, got {a!r}")

    @property
    def predictor_delay_s(self) -> float:
        """The delay the predictor assumes (s): assumed_delay_ms, else the plant's."""
        ms = self.delay_ms if self.assumed_delay_ms is None else self.assumed_delay_ms
        return float(ms) * 1e-3

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mismatch"] = None if self.mismatch is None else asdict(self.mismatch)
        return d
