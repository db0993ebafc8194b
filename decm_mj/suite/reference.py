"""A placeholder reference for the task suite: a rest-to-rest straight line, level flight.

Until a planned trajectory (``decm_mj.planning.planner`` /
``decm_mj.planning.trajectory.Trajectory``) is passed to ``tasks.load(..., reference=...)``,
a task tracks this kinematic reference from its planned start to its target:

    p*(t) = p0 + s(tau) (p1 - p0),   s(tau) = 3 tau^2 - 2 tau^3,   tau = (t - t0) / T in [0, 1],
    phi* = 0, phidot* = 0, (v_x*, v_z*) = p*'(t) (body = world frame at phi = 0),
    u*(t) = m (g + p_z*''(t)) / 2 per rotor.

It starts and ends at rest (s'(0) = s'(1) = 0) and its thrust balances the vertical
acceleration, but it is NOT dynamically feasible for horizontal motion (level flight cannot
accelerate sideways): it is a placeholder for the planner's output, which is. With equal
start and target it is a hover reference. Outside [t0, t0 + T] it holds its end states and
inputs (the :class:`decm_mj.types.Reference` convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from decm_mj.params import INPUT_DIM, STATE_DIM, QuadrotorParams


@dataclass(frozen=True)
class StraightLineReference:
    """Rest-to-rest straight line from ``start`` to ``target`` (positions (2,), m) in
    ``duration`` s starting at ``t0`` s; satisfies :class:`decm_mj.types.Reference`."""

    start: tuple[float, float]
    target: tuple[float, float]
    duration: float = 10.0
    t0: float = 0.0
    params: QuadrotorParams = field(default_factory=QuadrotorParams)

    def __post_init__(self) -> None:
        for name in ("start", "target"):
            p = np.asarray(getattr(self, name), dtype=float)
            if p.shape != (2,) or not np.all(np.isfinite(p)):
                raise ValueError(f"{name} must be a finite position (p_x, p_z), got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, (float(p[0]), float(p[1])))
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got "
                             f"{self.duration!r}")
        if not math.isfinite(self.t0):
            raise ValueError(f"t0 must be finite, got {self.t0!r}")

    @property
    def t_final(self) -> float:
        """Arrival time, s."""
        return self.t0 + self.duration

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N, 6) and inputs (N, 2) at times t (N,) s (a scalar gives N = 1)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"times must have shape (N,), got {t.shape}")
        if t.shape[0] == 1:
            return self._sample_one(float(t[0]))
        T = self.duration
        tau = np.clip((t - self.t0) / T, 0.0, 1.0)
        inside = (t > self.t0) & (t < self.t_final)
        s = tau * tau * (3.0 - 2.0 * tau)
        ds = np.where(inside, 6.0 * tau * (1.0 - tau) / T, 0.0)
        dds = np.where(inside, (6.0 - 12.0 * tau) / (T * T), 0.0)
        p0, p1 = np.array(self.start), np.array(self.target)
        delta = p1 - p0
        x = np.zeros((t.shape[0], STATE_DIM))
        x[:, 0:2] = p0 + s[:, None] * delta
        x[:, 3:5] = ds[:, None] * delta
        m, g = self.params.mass, self.params.gravity
        u = np.empty((t.shape[0], INPUT_DIM))
        u[:] = (0.5 * m * (g + dds * delta[1]))[:, None]
        return x, u

    def _sample_one(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The same formulas for one time in scalar arithmetic (the per-step path)."""
        T = self.duration
        tau = min(max((t - self.t0) / T, 0.0), 1.0)
        inside = self.t0 < t < self.t_final
        s = tau * tau * (3.0 - 2.0 * tau)
        ds = 6.0 * tau * (1.0 - tau) / T if inside else 0.0
        dds = (6.0 - 12.0 * tau) / (T * T) if inside else 0.0
        (x0, z0), (x1, z1) = self.start, self.target
        dx, dz = x1 - x0, z1 - z0
        x = np.array([[x0 + s * dx, z0 + s * dz, 0.0, ds * dx, ds * dz, 0.0]])
        thrust = 0.5 * self.params.mass * (self.params.gravity + dds * dz)
        return x, np.array([[thrust, thrust]])


__all__ = ["StraightLineReference"]
