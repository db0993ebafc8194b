"""A controller plugin: a PD law on the plan, flown with ``--controller pd-tracker``.

Registered as ``pd-tracker`` (entry point group ``decm_mj.controllers``). The factory gets the
flight's frozen context (task, reference, nominal parameters, control_dt, seed, options) and
returns an object with ``name``, ``rate``, ``reset`` and ``command``; ``summary_fields()``
adds its own fields to the flight's summary. Options: ``kp`` (1/s^2), ``kd`` (1/s)
(``--controller-option kp=6``); any other option is rejected.
"""

from __future__ import annotations

import math

import numpy as np

from decm_mj.types import ControlOutput

OPTIONS = {"kp": 4.0, "kd": 4.0}


class PdTracker:
    """Near-level PD tracking of the plan's position, a fast inner loop on the roll angle;
    the plan's input u*(t) is the feed-forward. No contraction rate, no energy."""

    name = "pd-tracker"
    rate = math.nan

    def __init__(self, reference, params, kp: float, kd: float) -> None:
        self.reference = reference
        self.m, self.g = params.mass, params.gravity
        self.j_over_l = params.inertia / params.arm
        self.kp, self.kd = kp, kd
        self.max_error = 0.0

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        self.max_error = 0.0

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        xs, us = self.reference.sample(np.array([t]))
        x_ref, u_ref = xs[0], us[0]
        e = x - x_ref
        self.max_error = max(self.max_error, float(np.hypot(e[0], e[1])))
        phi_des = float(np.clip(x_ref[2] + (self.kp * e[0] + self.kd * e[3]) / self.g,
                                -0.5, 0.5))
        collective = float(u_ref.sum()) - self.m * (self.kp * e[1] + self.kd * e[4])
        roll_acc = -100.0 * (x[2] - phi_des) - 20.0 * (x[5] - x_ref[5])
        diff = float(u_ref[0] - u_ref[1]) + roll_acc * self.j_over_l
        u = np.array([0.5 * (collective + diff), 0.5 * (collective - diff)])
        return ControlOutput(u=u, x_ref=x_ref, u_ref=u_ref)

    def summary_fields(self) -> dict:
        return {"pd_max_position_error_m": self.max_error}


def make_pd_tracker(context) -> PdTracker:
    """The factory (``context``: decm_mj.controllers.plugin.ControllerContext)."""
    unknown = sorted(set(context.options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown option {unknown[0]!r}; valid: {', '.join(OPTIONS)}")
    gains = {**OPTIONS, **context.options}
    if not all(float(v) > 0 for v in gains.values()):
        raise ValueError(f"gains must be > 0, got {gains}")
    return PdTracker(context.reference, context.params, float(gains["kp"]),
                     float(gains["kd"]))


make_pd_tracker.description = "a PD law on the plan (example plugin)"
