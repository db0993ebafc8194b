"""The static hypotheses of Theorem 1 for a flight: what its settings fix before it flies
(:mod:`decm_mj.simulation.certificate`, docs/run-contract.md, *The certificate block*): the
input delay and the motor lag against what the controller models, compared in whole
control steps with a sign (a model error in either direction fails), a matched disturbance
(or one whose unmatched part the field times, checked per sample), no plant mismatch, no
measurement noise."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decm_mj.dynamics.body_forces import is_matched, unmatched_acting
from decm_mj.params import DEFAULT_MOTOR_TAU, DEFAULT_TIME_STEPS


def _steps(seconds: float, control_dt: float) -> int:
    """A time difference in whole control steps (signed, rounded to the nearest)."""
    if not (math.isfinite(control_dt) and control_dt > 0):
        return 0 if seconds == 0 else int(math.copysign(1, seconds))
    return round(seconds / control_dt)


@dataclass(frozen=True)
class StaticHypotheses:
    """The hypotheses fixed by a flight's settings.

    delay_s, modelled_delay_s: the plant's input delay and the one the controller models
    (s); motor_tau_s, modelled_motor_tau_s: the same for the motors' first-order lag (s);
    control_dt: the control step the models are compared in (s; the differences are
    rounded to whole steps, so floating point never fails a model that matches);
    disturbance_matched: the disturbance acts through B only (false for a field with a body
    force or torque, ``body(t, x)``: outside Theorem 1's model); unmatched_timed: the field
    says when its body part acts (``unmatched_acts``, e.g. a push): the static hypothesis
    then holds and the samples where it acts are not checked (the span hypothesis
    ``H_matched``); plant_matches_model: no plant mismatch; state_exact: no measurement
    noise."""

    delay_s: float = 0.0
    modelled_delay_s: float = 0.0
    motor_tau_s: float = DEFAULT_MOTOR_TAU
    modelled_motor_tau_s: float = DEFAULT_MOTOR_TAU
    control_dt: float = DEFAULT_TIME_STEPS.control_dt
    disturbance_matched: bool = True
    unmatched_timed: bool = False
    plant_matches_model: bool = True
    state_exact: bool = True

    @property
    def delay_error_steps(self) -> int:
        """Plant delay minus modelled delay, whole control steps (> 0: unmodelled)."""
        return _steps(self.delay_s - self.modelled_delay_s, self.control_dt)

    @property
    def motor_lag_error_steps(self) -> int:
        """Plant lag minus modelled lag, whole control steps (> 0: unmodelled)."""
        return _steps(self.motor_tau_s - self.modelled_motor_tau_s, self.control_dt)

    def failures(self) -> list[str]:
        """The reason codes of the failed static hypotheses, in the order of
        :data:`decm_mj.simulation.certificate.REASON_CODES`."""
        out = []
        if self.delay_error_steps:
            out.append("unmodelled_delay" if self.modelled_delay_s == 0
                       else "delay_model_error")
        if self.motor_lag_error_steps:
            out.append("unmodelled_motor_lag" if self.modelled_motor_tau_s == 0
                       else "motor_lag_model_error")
        if not (self.disturbance_matched or self.unmatched_timed):
            out.append("unmatched_disturbance")
        if not self.plant_matches_model:
            out.append("plant_mismatch")
        if not self.state_exact:
            out.append("measurement_noise")
        return out

    @property
    def hold(self) -> bool:
        return not self.failures()

    def describe(self, code: str) -> str:
        """A failed hypothesis in words (for ``reason``)."""
        ms = 1e3
        if code == "unmodelled_delay":
            return f"an input delay of {self.delay_s * ms:.4g} ms that the controller does " \
                   "not model"
        if code == "delay_model_error":
            return (f"the controller models an input delay of {self.modelled_delay_s * ms:.4g}"
                    f" ms, the plant has {self.delay_s * ms:.4g} ms")
        if code == "unmodelled_motor_lag":
            return f"a motor lag of {self.motor_tau_s * ms:.4g} ms that the controller does " \
                   "not model"
        if code == "motor_lag_model_error":
            return (f"the controller models a motor lag of "
                    f"{self.modelled_motor_tau_s * ms:.4g} ms, the motors have "
                    f"{self.motor_tau_s * ms:.4g} ms")
        return {"unmatched_disturbance": "a disturbance outside the matched channel (a body "
                                         "force or torque)",
                "plant_mismatch": "a plant that differs from the controller's model",
                "measurement_noise": "measurement noise on the state"}[code]

    def to_dict(self) -> dict:
        dt = self.control_dt
        return {"hold": self.hold, "failed": self.failures(),
                "delay_s": float(self.delay_s), "modelled_delay_s": float(self.modelled_delay_s),
                "unmodelled_delay_steps": self.delay_error_steps,
                "unmodelled_delay_s": float(self.delay_error_steps * dt),
                "motor_tau_s": float(self.motor_tau_s),
                "modelled_motor_tau_s": float(self.modelled_motor_tau_s),
                "unmodelled_motor_tau_steps": self.motor_lag_error_steps,
                "unmodelled_motor_tau_s": float(self.motor_lag_error_steps * dt),
                "disturbance_matched": bool(self.disturbance_matched),
                "unmatched_timed": bool(self.unmatched_timed),
                "plant_matches_model": bool(self.plant_matches_model),
                "state_exact": bool(self.state_exact)}


def static_hypotheses(config, controller=None, noise_std=None,
                      disturbance=None) -> StaticHypotheses:
    """The static hypotheses of a :class:`decm_mj.simulation.config.SimulationConfig` and a
    controller *after its reset* (what it models, its optional attributes
    ``modelled_delay_s`` and ``modelled_motor_tau_s``, is set at reset): the delay and the
    motor lag against what the controller models, mismatch, measurement noise, whether
    the disturbance field is matched (:func:`~decm_mj.dynamics.body_forces.is_matched`)
    and, if not, whether it says when its unmatched part acts
    (:func:`~decm_mj.dynamics.body_forces.unmatched_acting`)."""
    mismatch = getattr(config, "mismatch", None)
    noise = np.asarray(0.0 if noise_std is None else noise_std, dtype=float)
    matched = is_matched(disturbance)
    return StaticHypotheses(
        delay_s=float(getattr(config, "delay", 0.0) or 0.0),
        modelled_delay_s=float(getattr(controller, "modelled_delay_s", 0.0) or 0.0),
        motor_tau_s=float(getattr(config, "motor_tau", 0.0) or 0.0),
        modelled_motor_tau_s=float(getattr(controller, "modelled_motor_tau_s", 0.0) or 0.0),
        control_dt=float(getattr(config, "control_dt", DEFAULT_TIME_STEPS.control_dt)),
        disturbance_matched=matched,
        unmatched_timed=not matched and unmatched_acting(disturbance, [0.0], [0.0]) is not None,
        plant_matches_model=mismatch is None or bool(mismatch.is_nominal),
        state_exact=not bool(np.any(noise > 0)))


__all__ = ["StaticHypotheses", "static_hypotheses"]
