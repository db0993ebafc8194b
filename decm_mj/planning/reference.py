"""Sampled reference trajectories (x*(t), u*(t)) satisfying ``decm_mj.types.Reference``.

:class:`SampledReference` interpolates states with cubic Hermite polynomials (using the
nominal model's x' = f(x) + B u at the samples, so the interpolant is O(h^4) accurate) and
inputs linearly. Outside [t0, t_final] it holds the first/last sample.

:func:`climb_and_turn_reference` builds a feasible test reference through open space without
the planner: a smooth position path p(t) (a C^4 "nonic" smooth step per axis, the climb
leading the turn sideways) gives, by the quadrotor's differential flatness, a smooth input
u(t); the nominal model is then integrated under that input (RK4), so the reference is a
solution of the model's ODE to the integrator's accuracy. :func:`integrate_nominal` is that
integrator for any smooth input function.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import INPUT_DIM, STATE_DIM, QuadrotorParams


class SampledReference:
    """A reference from samples t (N,) s (strictly increasing), x (N, 6), u (N, 2) N.

    xdot (N, 6) are the state derivatives at the samples for Hermite interpolation; by
    default the nominal model's f(x) + B u (no disturbance). udot, optional, N/s: the inputs'
    derivatives, (N, 2) one per sample or (N - 1, 2, 2) per interval at its [start, end]
    (an input with kinks at samples); with them the input is a cubic Hermite polynomial too,
    else it is linear between samples.
    """

    def __init__(self, t: np.ndarray, x: np.ndarray, u: np.ndarray,
                 xdot: np.ndarray | None = None, model: PlanarQuadrotor | None = None,
                 udot: np.ndarray | None = None) -> None:
        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"reference times must be 1-D with >= 2 samples, got {t.shape}")
        if not np.all(np.diff(t) > 0):
            raise ValueError("reference times must be strictly increasing")
        if x.shape != (t.size, STATE_DIM) or u.shape != (t.size, INPUT_DIM):
            raise ValueError(f"reference x {x.shape} / u {u.shape} do not match t {t.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ValueError("reference samples must be finite")
        if xdot is None:
            xdot = (model or PlanarQuadrotor()).xdot(x, u)
        xdot = np.asarray(xdot, dtype=float)
        if xdot.shape != x.shape:
            raise ValueError(f"reference xdot {xdot.shape} does not match x {x.shape}")
        du = None
        if udot is not None:
            udot = np.asarray(udot, dtype=float)
            if udot.shape == u.shape:
                du = np.stack([udot[:-1], udot[1:]], axis=1)
            elif udot.shape == (t.size - 1, 2, INPUT_DIM):
                du = udot
            else:
                raise ValueError(f"reference udot {udot.shape} must have the shape of u "
                                 f"{u.shape} or ({t.size - 1}, 2, {INPUT_DIM})")
            if not np.all(np.isfinite(udot)):
                raise ValueError("reference udot must be finite")
        self.t, self.x, self.u, self.xdot, self.udot = t, x, u, xdot, udot
        self._du = du
        self.t0 = float(t[0])
        self.t_final = float(t[-1])
        self._tlist = t.tolist()
        # per interval i: rows [x_i | u_i], [h x'_i | h u'_i], [x_i+1 | u_i+1],
        # [h x'_i+1 | h u'_i+1] (u' = 0 for a linear input)
        h = np.diff(t)[:, None]
        blocks = np.zeros((t.size - 1, 4, STATE_DIM + INPUT_DIM))
        blocks[:, 0, :STATE_DIM], blocks[:, 0, STATE_DIM:] = x[:-1], u[:-1]
        blocks[:, 1, :STATE_DIM] = h * xdot[:-1]
        blocks[:, 2, :STATE_DIM], blocks[:, 2, STATE_DIM:] = x[1:], u[1:]
        blocks[:, 3, :STATE_DIM] = h * xdot[1:]
        if du is not None:
            blocks[:, 1, STATE_DIM:] = h * du[:, 0]
            blocks[:, 3, STATE_DIM:] = h * du[:, 1]
        self._blocks = blocks
        self._uniform_dt = None
        steps = np.diff(t)
        if np.allclose(steps, steps[0], rtol=1e-9, atol=0):
            self._uniform_dt = float(steps[0])

    def __repr__(self) -> str:
        return (f"SampledReference({self.t.size} samples on [{self.t0:g}, {self.t_final:g}] s)")

    def _index(self, t: float) -> int:
        if self._uniform_dt is not None:
            i = int((t - self.t0) / self._uniform_dt)
        else:
            i = int(np.searchsorted(self.t, t, side="right")) - 1
        return min(max(i, 0), self.t.size - 2)

    def sample_one(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(x*(t) (6,), u*(t) (2,)) at one time; the fast path for control loops (one small
        matrix product with the interval's precomputed Hermite block)."""
        if t <= self.t0:
            return self.x[0].copy(), self.u[0].copy()
        if t >= self.t_final:
            return self.x[-1].copy(), self.u[-1].copy()
        i = self._index(t)
        ta = self._tlist[i]
        s = (t - ta) / (self._tlist[i + 1] - ta)
        s2 = s * s
        s3 = s2 * s
        cubic = (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)
        w = np.array((cubic, cubic if self.udot is not None else (1.0 - s, 0.0, s, 0.0)))
        xu = w @ self._blocks[i]
        return xu[0, :STATE_DIM], xu[1, STATE_DIM:]

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N, 6) and inputs (N, 2) at times t (N,) (scalars give (1, .))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"sample times must be 1-D, got shape {t.shape}")
        tc = np.clip(t, self.t0, self.t_final)
        i = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        h = (self.t[i + 1] - self.t[i])[:, None]
        s = ((tc - self.t[i]) / h[:, 0])[:, None]
        s2, s3 = s * s, s * s * s
        x = ((2 * s3 - 3 * s2 + 1) * self.x[i] + (s3 - 2 * s2 + s) * h * self.xdot[i]
             + (-2 * s3 + 3 * s2) * self.x[i + 1] + (s3 - s2) * h * self.xdot[i + 1])
        if self._du is None:
            u = (1.0 - s) * self.u[i] + s * self.u[i + 1]
        else:
            u = ((2 * s3 - 3 * s2 + 1) * self.u[i] + (s3 - 2 * s2 + s) * h * self._du[i, 0]
                 + (-2 * s3 + 3 * s2) * self.u[i + 1] + (s3 - s2) * h * self._du[i, 1])
        return x, u

    def sample_xdot(self, t: np.ndarray) -> np.ndarray:
        """Time derivative (N, 6) of the state interpolant at times t (N,) (the Hermite
        cubic's slope: xdot at the samples); zero outside [t0, t_final] (the held state)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"sample times must be 1-D, got shape {t.shape}")
        tc = np.clip(t, self.t0, self.t_final)
        i = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        h = (self.t[i + 1] - self.t[i])[:, None]
        s = ((tc - self.t[i]) / h[:, 0])[:, None]
        s2 = s * s
        xd = ((6 * s2 - 6 * s) / h * self.x[i] + (3 * s2 - 4 * s + 1) * self.xdot[i]
              + (-6 * s2 + 6 * s) / h * self.x[i + 1] + (3 * s2 - 2 * s) * self.xdot[i + 1])
        xd[(t < self.t0) | (t > self.t_final)] = 0.0
        return xd


def integrate_nominal(u_of_t: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                      t: np.ndarray, model: PlanarQuadrotor | None = None) -> np.ndarray:
    """RK4 solution (N, 6) of x' = f(x) + B u(t) on the grid t (N,), from x0 (6,).

    u_of_t maps times (M,) to inputs (M, 2) (vectorized); it must be smooth in time (it is
    evaluated at the grid points and the RK4 mid-points).
    """
    model = model or PlanarQuadrotor()
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("integration grid must be 1-D, increasing, with >= 2 points")
    u_grid = np.asarray(u_of_t(t), dtype=float)
    u_mid = np.asarray(u_of_t(0.5 * (t[:-1] + t[1:])), dtype=float)
    x = np.empty((t.size, STATE_DIM))
    x[0] = x0
    xdot = model.xdot
    for k in range(t.size - 1):
        h = t[k + 1] - t[k]
        xk = x[k]
        k1 = xdot(xk, u_grid[k])
        k2 = xdot(xk + 0.5 * h * k1, u_mid[k])
        k3 = xdot(xk + 0.5 * h * k2, u_mid[k])
        k4 = xdot(xk + h * k3, u_grid[k + 1])
        x[k + 1] = xk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# Nonic smooth step: s(0) = 0, s(1) = 1, derivatives 1..4 vanish at both ends (C^4 path, so
# the flat input, which needs the 4th derivative of the position, is continuous).
_SMOOTH_STEP = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_SMOOTH_STEP_DERIVS = [_SMOOTH_STEP.deriv(k) for k in range(5)]


def smooth_step_derivatives(t: np.ndarray, start: float, length: float) -> np.ndarray:
    """The smooth step over [start, start + length] and its time derivatives 1..4,
    shape (5, N) at times t (N,) (s is 0 before and 1 after the window)."""
    tau = (np.asarray(t, dtype=float) - start) / length
    inside = (tau > 0.0) & (tau < 1.0)
    tc = np.clip(tau, 0.0, 1.0)
    out = np.array([p(tc) / length ** k for k, p in enumerate(_SMOOTH_STEP_DERIVS)])
    out[1:, ~inside] = 0.0
    out[0] = np.where(tau >= 1.0, 1.0, np.where(tau <= 0.0, 0.0, out[0]))
    return out


class FlatPath:
    """A planar path p(t) = start + (end - start) s_axis(t) and its flat state and input.

    Each axis follows the smooth step over its own window (start time, length) in s.
    By differential flatness, body z points along (-p_x'', p_z'' + g), the total thrust is
    m |p'' + g e_z|, and u1 - u2 = J phi'' / l.
    """

    def __init__(self, start: tuple[float, float], end: tuple[float, float],
                 window_x: tuple[float, float], window_z: tuple[float, float],
                 params: QuadrotorParams | None = None) -> None:
        for name, (_, length) in (("window_x", window_x), ("window_z", window_z)):
            if not length > 0:
                raise ValueError(f"{name} length must be positive, got {length!r}")
        self.start = np.asarray(start, dtype=float)
        self.end = np.asarray(end, dtype=float)
        self.window_x = window_x
        self.window_z = window_z
        self.params = params or QuadrotorParams()

    def state_and_input(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat states x(t) (N, 6) and inputs u(t) (N, 2) N at times t (N,) (a scalar t
        gives (6,) and (2,))."""
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p = self.params
        dx, dz = self.end - self.start
        px = dx * smooth_step_derivatives(t, *self.window_x)
        pz = dz * smooth_step_derivatives(t, *self.window_z)
        px[0] += self.start[0]
        pz[0] += self.start[1]
        a, da, dda = -px[2], -px[3], -px[4]
        b, db, ddb = pz[2] + p.gravity, pz[3], pz[4]
        den = a * a + b * b
        phi = np.arctan2(a, b)
        num = b * da - a * db
        phidot = num / den
        phiddot = ((b * dda - a * ddb) * den - num * 2.0 * (a * da + b * db)) / (den * den)
        thrust = p.mass * np.sqrt(den)
        diff = p.inertia * phiddot / p.arm
        c, s = np.cos(phi), np.sin(phi)
        x = np.stack([px[0], pz[0], phi, c * px[1] + s * pz[1], -s * px[1] + c * pz[1],
                      phidot], axis=-1)
        u = np.stack([0.5 * (thrust + diff), 0.5 * (thrust - diff)], axis=-1)
        return (x[0], u[0]) if scalar else (x, u)

    def input(self, t: np.ndarray) -> np.ndarray:
        """u(t) (N, 2) N (vectorized)."""
        return self.state_and_input(t)[1]


def climb_and_turn_path(params: QuadrotorParams | None = None) -> FlatPath:
    """The default test path: from (1, 1) climb to p_z = 3.5 over [0, 7] s while turning
    toward p_x = 3 over [1.5, 8] s; at rest and level at both ends. It stays in open space
    (more than 1.3 m from every obstacle) and inside X."""
    return FlatPath((1.0, 1.0), (3.0, 3.5), window_x=(1.5, 6.5), window_z=(0.0, 7.0),
                    params=params)


def climb_and_turn_reference(duration: float = 8.0, dt: float = 1e-3,
                             params: QuadrotorParams | None = None,
                             path: FlatPath | None = None) -> SampledReference:
    """A feasible reference: the nominal model integrated (RK4, step dt) under the flat
    input of ``path`` (default :func:`climb_and_turn_path`) from its rest start."""
    if not (duration > 0 and dt > 0):
        raise ValueError(f"duration and dt must be positive, got {duration!r}, {dt!r}")
    model = PlanarQuadrotor(params)
    path = path or climb_and_turn_path(model.params)
    n = round(duration / dt)
    t = np.arange(n + 1) * dt
    x0 = path.state_and_input(0.0)[0]
    x = integrate_nominal(path.input, x0, t, model)
    u = path.input(t)
    return SampledReference(t, x, u, model=model)


def hover_reference(position: tuple[float, float], duration: float,
                    params: QuadrotorParams | None = None) -> SampledReference:
    """Hold a level hover at position (m) for duration (s)."""
    model = PlanarQuadrotor(params)
    x = np.array([[position[0], position[1], 0, 0, 0, 0]] * 2, dtype=float)
    u = np.array([model.hover_input()] * 2)
    return SampledReference(np.array([0.0, float(duration)]), x, u, model=model)


__all__ = ["FlatPath", "SampledReference", "climb_and_turn_path", "climb_and_turn_reference",
           "hover_reference", "integrate_nominal"]


class HeldReference:
    """A reference that, after its final time, holds the final state with an *equilibrium*
    input instead of the final planned input.

    A plan that ends at rest need not end with the hover input (with the authors' free end
    inputs the task1 plan ends at u*(T) = 0), so holding its last input would ask the
    vehicle to fall while staying put. ``hold_input`` (2,) N is the input that keeps the
    final state at rest under the planning model (hover minus d_hat there).
    """

    def __init__(self, reference, hold_input: np.ndarray) -> None:
        self.reference = reference
        self.t0 = float(reference.t0)
        self.t_final = float(reference.t_final)
        self.hold_input = np.asarray(hold_input, dtype=float).reshape(2)
        if not hasattr(reference, "sample_xdot"):
            self.sample_xdot = None  # type: ignore[assignment]

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, u = self.reference.sample(t)
        after = np.asarray(t) > self.t_final
        if np.ndim(t) == 0:
            return x, (self.hold_input.copy() if after else u)
        u = np.array(u, dtype=float, copy=True)
        u[after] = self.hold_input
        return x, u

    def sample_xdot(self, t: np.ndarray) -> np.ndarray:
        """The reference's time derivative (N, 6); zero while holding after t_final.
        AttributeError if the wrapped reference has no ``sample_xdot``."""
        xdot = np.array(self.reference.sample_xdot(t), dtype=float, copy=True)
        after = np.asarray(t) > self.t_final
        xdot[after] = 0.0
        return xdot


def held_at_goal(trajectory, learned_model=None) -> HeldReference:
    """``trajectory`` held beyond its arrival time at its final (rest, level) state with the
    equilibrium input of the planning model: hover minus d_hat there (N per rotor)."""
    x_final = np.asarray(trajectory.x[-1], dtype=float)
    d_hat = (np.zeros(2) if learned_model is None
             else np.asarray(learned_model(x_final), dtype=float))
    return HeldReference(trajectory, PlanarQuadrotor().hover_input() - d_hat)
