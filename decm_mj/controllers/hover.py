"""``lqr``: a linear-quadratic regulator about hover that tracks a reference.

Linearizing x' = f(x) + B u at hover (phi = 0, velocities 0, u = m g / 2 per rotor) gives
A = df/dx(hover), B; the gain K (2, 6) solves the continuous-time algebraic Riccati equation
for weights Q, R. The tracking law is

    u = clip_U( u*(t) - K (x - x*(t)) ),

with (x*, u*) from the reference (or a fixed hover set-point). It is the simple baseline of
``decm-mj run --controller lqr``: a linear controller with no contraction metric, no energy
(``energy`` is nan), no disturbance estimate or learned model, and no guarantee away from
hover. It shows what the contraction controllers add; with the 2 m start offsets of the
tasks its roll rate usually leaves the failure set within the first tenth of a second.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, QuadrotorParams, input_set
from decm_mj.types import ControlOutput, Reference

#: Default weights: positions 4, angle 1, velocities 1, angular rate 0.5; inputs 10 (a 0.5 m
#: offset then needs a peak roll rate of about 0.8 rad/s, well inside X).
DEFAULT_Q = (4.0, 4.0, 1.0, 1.0, 1.0, 0.5)
DEFAULT_R = (10.0, 10.0)


def hover_lqr_gain(params: QuadrotorParams | None = None, q=DEFAULT_Q, r=DEFAULT_R) -> np.ndarray:
    """LQR gain K (2, 6) about hover for diagonal weights q (6,) and r (2,)."""
    q, r = np.asarray(q, float), np.asarray(r, float)
    if q.shape != (STATE_DIM,) or np.any(q < 0):
        raise ValueError(f"q must be 6 non-negative weights, got {q}")
    if r.shape != (2,) or np.any(r <= 0):
        raise ValueError(f"r must be 2 positive weights, got {r}")
    model = PlanarQuadrotor(params)
    A = model.dfdx(np.zeros(STATE_DIM))
    B = model.B_const
    P = scipy.linalg.solve_continuous_are(A, B, np.diag(q), np.diag(r))
    return np.linalg.solve(np.diag(r), B.T @ P)


class LqrController:
    """LQR tracking controller (name ``lqr``) satisfying ``decm_mj.types.Controller``.

    reference: a :class:`decm_mj.types.Reference` (uses ``sample_one`` when available);
    setpoint: alternatively a fixed position (p_x, p_z) to hover at. params: the
    controller's (nominal) model. Inputs are clipped to U (``saturated`` reports it).
    """

    name = "lqr"
    rate = math.nan

    def __init__(self, reference: Reference | None = None,
                 setpoint: tuple[float, float] | None = None,
                 params: QuadrotorParams | None = None, q=DEFAULT_Q, r=DEFAULT_R) -> None:
        if (reference is None) == (setpoint is None):
            raise ValueError("give exactly one of reference or setpoint")
        self.params = params or QuadrotorParams()
        self.reference = reference
        self.gain = hover_lqr_gain(self.params, q, r)
        box = input_set(self.params)
        (self._lo1, self._lo2), (self._hi1, self._hi2) = box.lo.tolist(), box.hi.tolist()
        if setpoint is not None:
            self._x_set = np.array([setpoint[0], setpoint[1], 0, 0, 0, 0], dtype=float)
            self._u_set = PlanarQuadrotor(self.params).hover_input()
        self._sample_one = getattr(reference, "sample_one", None)
        self.control_dt = None
        self.last_geodesic = None

    def __repr__(self) -> str:
        return f"LqrController(reference={self.reference!r})"

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        self.control_dt = control_dt

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self.reference is None:
            return self._x_set, self._u_set
        if self._sample_one is not None:
            return self._sample_one(t)
        x, u = self.reference.sample(np.array([t]))
        return x[0], u[0]

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        x_ref, u_ref = self._reference(t)
        u1, u2 = (u_ref - self.gain @ (x - x_ref)).tolist()
        c1 = min(max(u1, self._lo1), self._hi1)
        c2 = min(max(u2, self._lo2), self._hi2)
        return ControlOutput(u=np.array((c1, c2)), x_ref=x_ref, u_ref=u_ref,
                             saturated=(c1 != u1 or c2 != u2))


__all__ = ["DEFAULT_Q", "DEFAULT_R", "LqrController", "hover_lqr_gain"]
