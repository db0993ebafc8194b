"""Analytic planar-quadrotor model (paper section V): f(x), B(x) and df/dx.

x = [p_x, p_z, phi, v_x, v_z, phidot] (body-frame velocities), u = [u1, u2] in N.

    p_x'    = v_x cos(phi) - v_z sin(phi)
    p_z'    = v_x sin(phi) + v_z cos(phi)
    phi'    = phidot
    v_x'    = v_z phidot - g sin(phi)
    v_z'    = -v_x phidot - g cos(phi) + (u1 + u2 + d1 + d2) / m
    phidot' = l (u1 - u2 + d1 - d2) / J

All functions take arrays with any leading batch shape: x (..., 6), u (..., 2).
"""

from __future__ import annotations

import numpy as np

from decm_mj.params import INPUT_DIM, STATE_DIM, QuadrotorParams


def _as_states(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape[-1:] != (STATE_DIM,):
        raise ValueError(f"states must have shape (..., {STATE_DIM}), got {x.shape}")
    return x


def _as_inputs(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if u.shape[-1:] != (INPUT_DIM,):
        raise ValueError(f"inputs must have shape (..., {INPUT_DIM}), got {u.shape}")
    return u


class PlanarQuadrotor:
    """The control-affine model x' = f(x) + B(x) (u + d).

    Parameters default to the reference setup (m = 0.486 kg, J = 0.00383 kg m^2,
    l = 0.25 m, g = 9.81 m/s^2).
    """

    def __init__(self, params: QuadrotorParams | None = None) -> None:
        self.params = params or QuadrotorParams()
        p = self.params
        self._B = np.zeros((STATE_DIM, INPUT_DIM))
        self._B[4, :] = 1.0 / p.mass
        self._B[5, 0] = p.arm / p.inertia
        self._B[5, 1] = -p.arm / p.inertia
        self._B.setflags(write=False)

    def __repr__(self) -> str:
        return f"PlanarQuadrotor({self.params})"

    @property
    def B_const(self) -> np.ndarray:
        """B (6, 2); constant for this model (L_B = 0)."""
        return self._B

    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift f(x), (..., 6), units of the state derivative."""
        x = _as_states(x)
        g = self.params.gravity
        phi, vx, vz, w = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
        c, s = np.cos(phi), np.sin(phi)
        out = np.empty_like(x)
        out[..., 0] = vx * c - vz * s
        out[..., 1] = vx * s + vz * c
        out[..., 2] = w
        out[..., 3] = vz * w - g * s
        out[..., 4] = -vx * w - g * c
        out[..., 5] = 0.0
        return out

    def B(self, x: np.ndarray) -> np.ndarray:
        """Input matrix B(x), (..., 6, 2)."""
        x = _as_states(x)
        return np.broadcast_to(self._B, (*x.shape[:-1], STATE_DIM, INPUT_DIM)).copy()

    def dfdx(self, x: np.ndarray) -> np.ndarray:
        """Jacobian of the drift, (..., 6, 6), entry [i, j] = d f_i / d x_j."""
        x = _as_states(x)
        g = self.params.gravity
        phi, vx, vz, w = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
        c, s = np.cos(phi), np.sin(phi)
        A = np.zeros((*x.shape[:-1], STATE_DIM, STATE_DIM))
        A[..., 0, 2] = -vx * s - vz * c
        A[..., 0, 3] = c
        A[..., 0, 4] = -s
        A[..., 1, 2] = vx * c - vz * s
        A[..., 1, 3] = s
        A[..., 1, 4] = c
        A[..., 2, 5] = 1.0
        A[..., 3, 2] = -g * c
        A[..., 3, 4] = w
        A[..., 3, 5] = vz
        A[..., 4, 2] = g * s
        A[..., 4, 3] = -w
        A[..., 4, 5] = -vx
        return A

    def xdot(self, x: np.ndarray, u: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """f(x) + B(x)(u + d), (..., 6); d defaults to zero."""
        x, u = _as_states(x), _as_inputs(u)
        w = u if d is None else u + _as_inputs(d)
        return self.f(x) + w @ self._B.T

    def B_pinv(self) -> np.ndarray:
        """Moore-Penrose pseudoinverse of B, (2, 6)."""
        return np.linalg.pinv(self._B)

    def hover_input(self) -> np.ndarray:
        """Input (2,) that holds a level vehicle at rest: m g / 2 per rotor."""
        return np.full(INPUT_DIM, self.params.hover_thrust)
