"""Estimation error bounds: Lemmas 3 and 4 of the paper (Lemma 5 and Theorem 1 are in
:mod:`decm_mj.estimation.theorem`).

Lemma 3 (eq:estimation_error_bound, eq:phi-defn). With n the state dimension, ::

    phi      = max_{x in X, u in U} ||f(x) + B(x) u||  +  b_d max_X ||B(x)||
    alpha(T) = 2 sqrt(n) phi T (L_d max_X ||B|| + L_B b_d) + (1 - e^{-aT}) sqrt(n) b_d max_X ||B||
    delta0(t) = b_d on [0, T),  alpha(T) max_X ||B^+(x)||  for t >= T   (N)

(2-norms, spectral norm for matrices). ||f + B u||^2 is convex in u, so its maximum over the
box U is attained at a vertex: the maximum over U is exact with the four vertices; X is
gridded (f does not depend on the positions) and the best grid point is refined by a bounded
local search. The paper's phi = 783.96 is reproduced by a u-grid of step 0.5 N (which stops at
7.0 N, short of 1.5 m g = 7.1515 N) with b_d = 3.54; the exact maximum gives 793.43
(see :func:`paper_phi_reproduction`).

Lemma 4 (eq:estimation_error_bound_filtered) with the corrected ||I - C||_L1 = 2
(a correction of the paper, listed in the paper map docs/paper-map.md; computed here from
the impulse response delta(t) - k e^{-kt}): ::

    psi_2 = b_d (kf_max / kf_min) (1 - e^{-kf_min T}),
    psi_1(t) = psi_2 on [0, T),  psi_2 + delta0(T) kf_max / kf_min  for t >= T,
    delta_de(t) = psi_1(t) + ||I - C||_L1 sqrt(m) delta_tilde.

Without a filter (C = I) the estimate is the raw one and delta_de = delta0 (Lemma 3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate, optimize

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import (
    INPUT_DIM,
    STATE_DIM,
    STATE_NAMES,
    STATE_SET,
    Box,
    DisturbanceBounds,
    input_set,
)


class BoundsError(ValueError):
    """Invalid input to a bound computation (names the bad value)."""


def check_positive(name: str, value) -> float:
    """float(value) if it is a positive finite number; BoundsError naming it otherwise."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise BoundsError(f"{name} must be a positive finite number, got {value!r}")
    return v


def check_nonnegative(name: str, value) -> float:
    """float(value) if it is a non-negative finite number; BoundsError naming it otherwise."""
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise BoundsError(f"{name} must be a non-negative finite number, got {value!r}")
    return v


# ----------------------------------------------------------------------------------------
# grids
# ----------------------------------------------------------------------------------------
def _axes(box: Box, counts: Sequence[int]) -> list[np.ndarray]:
    lo, hi = box.lo, box.hi
    if len(counts) != lo.size:
        raise BoundsError(f"grid counts {tuple(counts)} must have one entry per axis ({lo.size})")
    axes = []
    for i, c in enumerate(counts):
        if int(c) != c or c < 1:
            raise BoundsError(f"grid count for axis {i} must be a positive integer, got {c!r}")
        axes.append(np.array([0.5 * (lo[i] + hi[i])]) if c == 1 else np.linspace(lo[i], hi[i],
                                                                                  int(c)))
    return axes


def state_grid(box: Box = STATE_SET, counts: Sequence[int] = (1, 1, 13, 13, 9, 13)) -> np.ndarray:
    """All grid points (K, n) of a box, ``counts[i]`` equally spaced points per axis
    (endpoints included; a count of 1 takes the centre)."""
    axes = _axes(box, counts)
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


def _grid_chunks(box: Box, counts: Sequence[int], n_outer: int = 3):
    """Yield chunks (K, n) of the grid: the product of the first n_outer axes is iterated."""
    axes = _axes(box, counts)
    outer = np.meshgrid(*axes[:n_outer], indexing="ij")
    outer = np.stack([o.ravel() for o in outer], axis=-1)
    inner = np.meshgrid(*axes[n_outer:], indexing="ij")
    inner = np.stack([m.ravel() for m in inner], axis=-1)
    for row in outer:
        chunk = np.empty((inner.shape[0], len(axes)))
        chunk[:, :n_outer] = row
        chunk[:, n_outer:] = inner
        yield chunk


def _input_points(inputs: Box, input_step: float | None) -> np.ndarray:
    """Vertices of U (exact for a convex objective) or a u-grid ``arange(lo, hi, step)``."""
    if input_step is None:
        axes = [np.array([inputs.lo[i], inputs.hi[i]]) for i in range(inputs.lo.size)]
    else:
        step = check_positive("input grid step", input_step)
        axes = [np.arange(inputs.lo[i], inputs.hi[i] + 1e-12, step)
                for i in range(inputs.lo.size)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


# ----------------------------------------------------------------------------------------
# Lemma 3
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EstimationBoundConstants:
    """The constants of Lemma 3.

    n: state dimension; a: predictor gain (1/s); lipschitz_d (L_d), lipschitz_B (L_B),
    bound_d (b_d, N); max_dynamics_norm: max ||f(x) + B(x)u|| over X x U; max_B_norm,
    max_B_pinv_norm: max over X of ||B|| and ||B^+||; phi of eq:phi-defn; grid: a description
    of how the maxima were computed.
    """

    n: int
    a: float
    lipschitz_d: float
    lipschitz_B: float
    bound_d: float
    max_dynamics_norm: float
    max_B_norm: float
    max_B_pinv_norm: float
    grid: str = ""
    argmax_state: tuple[float, ...] = field(default=(), compare=False)
    argmax_input: tuple[float, ...] = field(default=(), compare=False)

    @property
    def phi(self) -> float:
        """phi of eq:phi-defn (units of x')."""
        return self.max_dynamics_norm + self.bound_d * self.max_B_norm


def _max_norm_of_matrix(model, grid_states: np.ndarray, which: str) -> float:
    B_const = getattr(model, "B_const", None)
    if B_const is not None:
        Bm = np.asarray(B_const)[None]
    else:
        Bm = model.B(grid_states)
    if which == "B":
        return float(np.linalg.norm(Bm, ord=2, axis=(-2, -1)).max())
    return float(np.linalg.norm(np.linalg.pinv(Bm), ord=2, axis=(-2, -1)).max())


def estimation_bound_constants(
    model: PlanarQuadrotor | None = None,
    state_set: Box = STATE_SET,
    inputs: Box | None = None,
    bounds: DisturbanceBounds | None = None,
    a: float = 10.0,
    counts: Sequence[int] = (2, 2, 21, 21, 21, 21),
    input_step: float | None = None,
    refine: bool = True,
) -> EstimationBoundConstants:
    """phi and the norms of Lemma 3 on a grid of X x U.

    counts: grid points per state axis (positions do not enter f for the planar quadrotor);
    input_step: None for the vertices of U (exact), or a u-grid step in N (the paper's
    phi = 783.96 comes from step 0.5 with b_d = 3.54); refine: locally maximize from the best
    grid point (bounded L-BFGS-B over x and u).
    """
    model = model or PlanarQuadrotor()
    inputs = inputs or input_set(model.params)
    bounds = bounds or DisturbanceBounds()
    a = check_positive("estimator gain a", a)
    u_pts = _input_points(inputs, input_step)
    best, best_x, best_u = -np.inf, None, None
    for chunk in _grid_chunks(state_set, counts):
        fx = model.f(chunk)                                   # (K, 6)
        if getattr(model, "B_const", None) is not None:
            Bu = (u_pts @ np.asarray(model.B_const).T)[None]  # (1, P, 6)
        else:
            Bu = np.einsum("kij,pj->kpi", model.B(chunk), u_pts)  # (K, P, 6)
        val = np.linalg.norm(fx[:, None, :] + Bu, axis=-1)    # (K, P)
        k, j = np.unravel_index(np.argmax(val), val.shape)
        if val[k, j] > best:
            best, best_x, best_u = float(val[k, j]), chunk[k].copy(), u_pts[j].copy()
    grid_desc = (f"X grid {tuple(int(c) for c in counts)} points per axis "
                 f"({', '.join(STATE_NAMES)}); U "
                 + ("vertices (exact)" if input_step is None else f"grid step {input_step} N"))
    if refine:
        lo = np.concatenate([state_set.lo, inputs.lo])
        hi = np.concatenate([state_set.hi, inputs.hi])

        def neg(z):
            return -float(np.linalg.norm(model.xdot(z[:STATE_DIM], z[STATE_DIM:])))

        if input_step is None:
            z0 = np.concatenate([best_x, best_u])
            res = optimize.minimize(neg, z0, method="L-BFGS-B",
                                    bounds=list(zip(lo, hi, strict=True)))
            if -res.fun > best:
                best, best_x, best_u = -float(res.fun), res.x[:STATE_DIM], res.x[STATE_DIM:]
            grid_desc += "; refined by L-BFGS-B"
    grid_states = state_grid(state_set, tuple(min(int(c), 3) for c in counts))
    return EstimationBoundConstants(
        n=STATE_DIM, a=a, lipschitz_d=bounds.lipschitz, lipschitz_B=bounds.lipschitz_B,
        bound_d=bounds.bound, max_dynamics_norm=best,
        max_B_norm=_max_norm_of_matrix(model, grid_states, "B"),
        max_B_pinv_norm=_max_norm_of_matrix(model, grid_states, "pinv"),
        grid=grid_desc, argmax_state=tuple(float(v) for v in best_x),
        argmax_input=tuple(float(v) for v in best_u))


def alpha(T: float, c: EstimationBoundConstants) -> float:
    """alpha(T) of Lemma 3 (units of x'), for sampling time T (s)."""
    T = check_positive("sampling time T", T)
    sqn = math.sqrt(c.n)
    return (2.0 * sqn * c.phi * T * (c.lipschitz_d * c.max_B_norm + c.lipschitz_B * c.bound_d)
            - math.expm1(-c.a * T) * sqn * c.bound_d * c.max_B_norm)


def raw_eeb(t: float, T: float, c: EstimationBoundConstants) -> float:
    """delta0(t) of eq:estimation_error_bound (N): b_d on [0, T), alpha(T) max||B^+|| after."""
    t = check_nonnegative("time t", t)
    if t < T:
        return c.bound_d
    return alpha(T, c) * c.max_B_pinv_norm


def raw_eeb_after_first_sample(T: float, c: EstimationBoundConstants) -> float:
    """alpha(T) max ||B^+||: the Lemma 3 bound for t >= T (N)."""
    return alpha(T, c) * c.max_B_pinv_norm


def sample_time_for_eeb(eeb: float, c: EstimationBoundConstants) -> float:
    """The sampling time T (s) with alpha(T) max||B^+|| = eeb (alpha is increasing in T)."""
    eeb = check_positive("requested EEB", eeb)

    def g(T):
        return raw_eeb_after_first_sample(T, c) - eeb

    lo, hi = 1e-15, 1e-9
    while g(hi) < 0:
        hi *= 10.0
        if hi > 1e6:
            raise BoundsError(f"no sampling time reaches EEB {eeb!r}")
    return float(optimize.brentq(g, lo, hi, xtol=1e-22, rtol=1e-13))


# ----------------------------------------------------------------------------------------
# Lemma 4 and the filter's L1 norm
# ----------------------------------------------------------------------------------------
def l1_norm_state_space(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float) -> float:
    """L1 norm |D| + int_0^inf |C e^{At} B| dt of a stable SISO system (A, B, C, D).

    The impulse response is integrated numerically (scipy quad on [0, inf)).
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(-1)
    C = np.asarray(C, float).reshape(-1)
    eig, V = np.linalg.eig(A)
    if np.any(eig.real >= 0):
        raise BoundsError(f"system is not stable: eigenvalues {eig}")
    Vinv_B = np.linalg.solve(V, B.astype(complex))
    CV = C @ V

    def impulse(t):
        return abs(float(np.real(np.sum(CV * np.exp(eig * t) * Vinv_B))))

    value, _ = integrate.quad(impulse, 0.0, np.inf, epsabs=1e-13, epsrel=1e-12, limit=200)
    return abs(float(D)) + value


def filter_l1_norms(filter_kf: float | Sequence[float]) -> tuple[float, float]:
    """(||C||_L1, ||I - C||_L1) for C(s) = diag(k_f^j / (s + k_f^j)), from impulse responses.

    C_j: (A, B, C, D) = (-k, k, 1, 0), impulse k e^{-kt}; I - C_j: (-k, k, -1, 1), impulse
    delta(t) - k e^{-kt}. For a diagonal system the L1 norm (induced L_inf gain) is the
    largest channel's norm. Expected: 1 and 2.
    """
    kfs = np.atleast_1d(np.asarray(filter_kf, dtype=float))
    for k in kfs:
        check_positive("filter bandwidth k_f", k)
    nc = max(l1_norm_state_space([[-k]], [k], [1.0], 0.0) for k in kfs)
    ni = max(l1_norm_state_space([[-k]], [k], [-1.0], 1.0) for k in kfs)
    return nc, ni


def filtered_eeb(t: float, T: float, c: EstimationBoundConstants,
                 filter_kf: float | Sequence[float] | None, model_error_bound: float,
                 m: int = INPUT_DIM, l1_norm_I_minus_C: float | None = None) -> float:
    """delta_de(t) of eq:estimation_error_bound_filtered (N), with the corrected L1 norm.

    filter_kf: None for no filter (then delta_de = delta0 of Lemma 3); model_error_bound:
    delta_tilde of Assumption 2 (N); l1_norm_I_minus_C: override (default: computed, = 2).
    """
    t = check_nonnegative("time t", t)
    T = check_positive("sampling time T", T)
    dt = check_nonnegative("model error bound delta_tilde", model_error_bound)
    if filter_kf is None:
        return raw_eeb(t, T, c)
    kfs = np.atleast_1d(np.asarray(filter_kf, float))
    kmin, kmax = float(kfs.min()), float(kfs.max())
    check_positive("filter bandwidth k_f", kmin)
    if l1_norm_I_minus_C is None:
        l1_norm_I_minus_C = filter_l1_norms(kfs)[1]
    psi2 = c.bound_d * kmax / kmin * (-math.expm1(-kmin * T))
    psi1 = psi2 if t < T else psi2 + raw_eeb_after_first_sample(T, c) * kmax / kmin
    return psi1 + l1_norm_I_minus_C * math.sqrt(m) * dt



# ----------------------------------------------------------------------------------------
# the paper's values
# ----------------------------------------------------------------------------------------
PAPER_PHI = 783.96
PAPER_SAMPLE_TIME_FOR_EEB = 2.04e-7


def paper_phi_reproduction(model: PlanarQuadrotor | None = None) -> EstimationBoundConstants:
    """The paper's phi: u-grid of step 0.5 N (max 7.0 N, not 7.1515) and b_d = 3.54."""
    return estimation_bound_constants(
        model, bounds=DisturbanceBounds(bound=3.54), counts=(2, 2, 11, 11, 11, 11),
        input_step=0.5, refine=False)



__all__ = [
    "PAPER_PHI", "PAPER_SAMPLE_TIME_FOR_EEB", "BoundsError", "EstimationBoundConstants",
    "alpha", "check_nonnegative", "check_positive", "estimation_bound_constants",
    "filter_l1_norms", "filtered_eeb", "l1_norm_state_space", "paper_phi_reproduction",
    "raw_eeb", "raw_eeb_after_first_sample", "sample_time_for_eeb", "state_grid",
]
