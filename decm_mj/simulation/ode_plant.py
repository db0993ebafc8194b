"""The analytic plant for ``--backend ode``: classical RK4 on x' = f(x) + B (u + d(t, x)).

Same interface as :class:`decm_mj.simulation.mujoco_plant.MujocoPlant`, so the simulation loop is
identical; this separates physics-engine effects from controller effects. The input is held
constant over a step (zero-order hold); the disturbance is evaluated at each RK4 stage
(t_n, t_n + h/2, t_n + h/2, t_n + h) at the stage state. Scalar Python for speed (no numpy
per stage). A motor time constant ``motor_tau > 0`` adds the same first-order thrust lag
as the MuJoCo motors (``dyntype="filterexact"``, ``actearly``): per step the thrust first
moves to f + (u - f)(1 - exp(-sim_dt / tau)), then is held over the RK4 step.
A field's body-force part (:mod:`decm_mj.dynamics.body_forces`) is evaluated at each stage
like the matched part and added as world-frame force and torque.
There are no contacts: :meth:`OdePlant.in_contact` is always False (the
clearance audit still uses the MuJoCo geometry).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

from decm_mj.dynamics.body_forces import body_acceleration, checked_body, has_body_force
from decm_mj.dynamics.disturbance import checked_value, evaluation_mode
from decm_mj.params import DEFAULT_MOTOR_TAU, QuadrotorParams
from decm_mj.simulation.mjcf import check_motor_tau


class OdePlant:
    """RK4 integration of the analytic model with plant parameters ``params``."""

    backend = "ode"

    def __init__(self, params: QuadrotorParams, sim_dt: float, disturbance=None,
                 motor_tau: float = DEFAULT_MOTOR_TAU) -> None:
        if not (math.isfinite(sim_dt) and sim_dt > 0):
            raise ValueError(f"sim_dt must be positive, got {sim_dt!r}")
        self.motor_tau = check_motor_tau(motor_tau)
        self.lagged = self.motor_tau > 0
        self._blend = -math.expm1(-sim_dt / self.motor_tau) if self.lagged else 1.0
        self._cmd = [0.0, 0.0]
        self.params = params
        self.sim_dt = float(sim_dt)
        self.disturbance = disturbance
        self._mode = evaluation_mode(disturbance)
        self._body = has_body_force(disturbance)
        self.last_body_wrench = [0.0, 0.0, 0.0]
        self._x = [0.0] * 6
        self._t0 = 0.0
        self._n = 0
        self._u = [0.0, 0.0]
        self.last_disturbance = [0.0, 0.0]
        self.steps = 0

    def activate(self):
        """No callback to install (a null context)."""
        return contextlib.nullcontext()

    @property
    def time(self) -> float:
        return self._t0 + self._n * self.sim_dt

    def reset(self, t0: float, x0: np.ndarray, thrust0: tuple[float, float] | None = None
              ) -> None:
        """Start at t0 in x0; a lagged plant's thrust state starts at thrust0 (default 0)."""
        self._t0 = float(t0)
        self._n = 0
        self._x = [float(v) for v in x0]
        self._u = [0.0, 0.0]
        if self.lagged and thrust0 is not None:
            self._u = [float(thrust0[0]), float(thrust0[1])]
        self._cmd = [0.0, 0.0]
        self.steps = 0

    def set_input(self, u1: float, u2: float) -> None:
        if self.lagged:
            self._cmd[0] = u1
            self._cmd[1] = u2
        else:
            self._u[0] = u1
            self._u[1] = u2

    def read_force(self) -> tuple[float, float]:
        """The thrust (N per rotor) applied in the latest step."""
        return self._u[0], self._u[1]

    def _d(self, t: float, x: list[float]) -> tuple[float, float]:
        mode = self._mode
        if mode == 0:
            return 0.0, 0.0
        if mode == 1:
            v = self.disturbance.scalar(x)
            return v, v
        d = checked_value(self.disturbance, t, np.array(x))
        return float(d[0]), float(d[1])

    def _deriv(self, t: float, x: list[float]) -> tuple[list[float], tuple[float, float]]:
        p = self.params
        d1, d2 = self._d(t, x)
        _, _, phi, vx, vz, w = x
        c, s = math.cos(phi), math.sin(phi)
        w1 = self._u[0] + d1
        w2 = self._u[1] + d2
        dx = [vx * c - vz * s, vx * s + vz * c, w, vz * w - p.gravity * s,
              -vx * w - p.gravity * c + (w1 + w2) / p.mass,
              p.arm * (w1 - w2) / p.inertia]
        if self._body:
            wrench = checked_body(self.disturbance, t, np.array(x))
            if t == self.time:  # the first stage: the wrench applied in this step
                self.last_body_wrench[:] = wrench.tolist()
            ax, az, aw = body_acceleration(phi, wrench, p.mass, p.inertia)
            dx[3] += ax
            dx[4] += az
            dx[5] += aw
        return dx, (d1, d2)

    def step(self) -> None:
        if self.lagged:
            u, c, b = self._u, self._cmd, self._blend
            u[0] = u[0] + (c[0] - u[0]) * b
            u[1] = u[1] + (c[1] - u[1]) * b
        h = self.sim_dt
        t = self.time
        x = self._x
        k1, d = self._deriv(t, x)
        k2, _ = self._deriv(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k1, strict=True)])
        k3, _ = self._deriv(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k2, strict=True)])
        k4, _ = self._deriv(t + h, [a + h * b for a, b in zip(x, k3, strict=True)])
        h6 = h / 6.0
        self._x = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                   for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
        self.last_disturbance[0], self.last_disturbance[1] = d
        self._n += 1
        self.steps += 1

    def read_state(self, out: np.ndarray) -> np.ndarray:
        out[:] = self._x
        return out

    def read_list(self) -> list[float]:
        """The state as a list of 6 floats."""
        return list(self._x)

    def in_contact(self) -> bool:
        return False

    def disturbance_at(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.disturbance is None:
            return np.zeros(2)
        return checked_value(self.disturbance, t, x)


__all__ = ["OdePlant"]
