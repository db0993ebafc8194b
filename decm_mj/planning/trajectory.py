"""A planned trajectory (x*(t), u*(t)) represented by its Hermite-Simpson collocation
polynomials: on each segment [t_k, t_{k+1}] the state is the cubic Hermite polynomial with
the knot values x_k, x_{k+1} and slopes xdot_k, xdot_{k+1} (the dynamics at the knots), the
input the quadratic through u_k, u_mid_k (at the segment midpoint) and u_{k+1}.

This is the interpolant the collocation constraints were written for, so sampling it gives
a reference consistent with the dynamics (the cubic's slope matches f + B (u + d_hat) at the
knots and at the midpoints), unlike linear interpolation of the states.

Arrays (K knots, K - 1 segments): t (K,) s strictly increasing; x (K, 6); u (K, 2) N;
xdot (K, 6) the state derivative at the knots; u_mid (K - 1, 2) N.
Outside [t0, t_final] the trajectory holds its first/last state and input (zero slope).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decm_mj.fileio import atomic_savez
from decm_mj.params import INPUT_DIM, STATE_DIM

TRAJECTORY_FORMAT = "decm-mj.trajectory.hermite-simpson.v1"
_FIELDS = ("t", "x", "u", "xdot", "u_mid")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Hermite-Simpson trajectory; satisfies :class:`decm_mj.types.Reference`."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    xdot: np.ndarray
    u_mid: np.ndarray

    def __post_init__(self) -> None:
        arrays = {name: _readonly(getattr(self, name)) for name in _FIELDS}
        t = arrays["t"]
        k = t.shape[0] if t.ndim == 1 else -1
        if k < 2:
            raise ValueError(f"trajectory needs t of shape (K,) with K >= 2, got {t.shape}")
        expected = {"x": (k, STATE_DIM), "u": (k, INPUT_DIM), "xdot": (k, STATE_DIM),
                    "u_mid": (k - 1, INPUT_DIM)}
        for name, shape in expected.items():
            if arrays[name].shape != shape:
                raise ValueError(
                    f"trajectory field {name} has shape {arrays[name].shape}, expected {shape}")
        for name, a in arrays.items():
            if not np.all(np.isfinite(a)):
                raise ValueError(f"trajectory field {name} contains non-finite values")
        steps = np.diff(t)
        if np.any(steps <= 0):
            i = int(np.argmin(steps))
            raise ValueError(
                f"trajectory times must be strictly increasing; t[{i}] = {t[i]!r} >= "
                f"t[{i + 1}] = {t[i + 1]!r}")
        for name, a in arrays.items():
            object.__setattr__(self, name, a)

    # ---------------------------------------------------------------- properties
    @property
    def t0(self) -> float:
        """Initial time, s."""
        return float(self.t[0])

    @property
    def t_final(self) -> float:
        """Final (arrival) time, s."""
        return float(self.t[-1])

    @property
    def duration(self) -> float:
        """t_final - t0, s."""
        return self.t_final - self.t0

    @property
    def n_segments(self) -> int:
        return int(self.t.shape[0] - 1)

    @property
    def x_mid(self) -> np.ndarray:
        """The cubic's value at each segment midpoint, (K - 1, 6)."""
        h = np.diff(self.t)[:, None]
        return 0.5 * (self.x[:-1] + self.x[1:]) + h / 8.0 * (self.xdot[:-1] - self.xdot[1:])

    # ------------------------------------------------------------------ sampling
    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Segment index (N,), local coordinate tau in [0, 1] (N,), segment length (N,),
        and the mask of times outside [t0, t_final]."""
        t = np.asarray(t, dtype=float)
        if np.any(np.isnan(t)):
            raise ValueError("sample times contain NaN")
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.n_segments - 1)
        h = self.t[k + 1] - self.t[k]
        tau = (t - self.t[k]) / h
        outside = (t < self.t[0]) | (t > self.t[-1])
        return k, np.clip(tau, 0.0, 1.0), h, outside

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N, 6) and inputs (N, 2) at times t (N,) s; a scalar t gives (6,), (2,).

        Inside [t0, t_final]: the collocation cubic and quadratic; outside: the first or
        last knot (held).
        """
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1:
            raise ValueError(f"sample times must have shape (N,), got {np.shape(t)}")
        k, tau, h, _ = self._locate(tt)
        tau2, tau3 = tau * tau, tau * tau * tau
        h00 = 2 * tau3 - 3 * tau2 + 1
        h10 = tau3 - 2 * tau2 + tau
        h01 = -2 * tau3 + 3 * tau2
        h11 = tau3 - tau2
        x = (h00[:, None] * self.x[k] + (h10 * h)[:, None] * self.xdot[k]
             + h01[:, None] * self.x[k + 1] + (h11 * h)[:, None] * self.xdot[k + 1])
        l0 = 2 * (tau - 0.5) * (tau - 1)
        lm = -4 * tau * (tau - 1)
        l1 = 2 * tau * (tau - 0.5)
        u = l0[:, None] * self.u[k] + lm[:, None] * self.u_mid[k] + l1[:, None] * self.u[k + 1]
        if scalar:
            return x[0], u[0]
        return x, u

    def sample_xdot(self, t: np.ndarray) -> np.ndarray:
        """Time derivative of the state cubic at times t (N,), (N, 6); zero outside
        [t0, t_final] (the held state)."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        k, tau, h, outside = self._locate(tt)
        tau2 = tau * tau
        d00 = 6 * tau2 - 6 * tau
        d10 = 3 * tau2 - 4 * tau + 1
        d01 = -6 * tau2 + 6 * tau
        d11 = 3 * tau2 - 2 * tau
        xd = ((d00 / h)[:, None] * self.x[k] + d10[:, None] * self.xdot[k]
              + (d01 / h)[:, None] * self.x[k + 1] + d11[:, None] * self.xdot[k + 1])
        xd[outside] = 0.0
        return xd[0] if np.ndim(t) == 0 else xd

    def dense(self, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times every dt from t0 (plus t_final if it is not on the grid), with the sampled
        states and inputs: (N,), (N, 6), (N, 2)."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dense sampling step must be positive, got {dt!r}")
        n = int(np.floor(self.duration / dt + 1e-9))
        t = self.t0 + dt * np.arange(n + 1)
        if self.t_final - t[-1] > 1e-9 * max(1.0, self.t_final):
            t = np.append(t, self.t_final)
        x, u = self.sample(t)
        return t, x, u

    def input_energy(self) -> float:
        """Exact integral of ||u(t)||^2 over [t0, t_final] (N^2 s) of the quadratic input:
        3-point Gauss-Legendre per segment (exact for the quartic integrand)."""
        nodes = 0.5 + 0.5 * np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
        weights = np.array([5.0, 8.0, 5.0]) / 18.0
        h = np.diff(self.t)
        tt = self.t[:-1, None] + h[:, None] * nodes
        _, u = self.sample(tt.ravel())
        integrand = np.sum(u * u, axis=-1).reshape(tt.shape)
        return float(np.sum(h * (integrand @ weights)))

    # ------------------------------------------------------------------------ io
    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in _FIELDS}

    def save(self, path: str | os.PathLike, **extra: np.ndarray) -> Path:
        """Write the knot arrays (and any extra arrays) to an ``.npz`` atomically."""
        path = Path(path)
        return atomic_savez(path, format=np.array(TRAJECTORY_FORMAT), **self.arrays(), **extra)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Trajectory:
        """Read a file written by :meth:`save` (ValueError naming a wrong format)."""
        with np.load(path, allow_pickle=False) as z:
            fmt = str(z["format"]) if "format" in z.files else None
            if fmt != TRAJECTORY_FORMAT:
                raise ValueError(
                    f"{path}: not a Hermite-Simpson trajectory file (format {fmt!r}, expected "
                    f"{TRAJECTORY_FORMAT!r})")
            return cls(**{name: z[name] for name in _FIELDS})


__all__ = ["TRAJECTORY_FORMAT", "Trajectory"]
