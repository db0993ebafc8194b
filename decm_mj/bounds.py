"""Bound calculator: Lemmas 3, 4 and 5 of the paper and Theorem 1's sufficient conditions.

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
(DESIGN.md errata; computed here from the impulse response delta(t) - k e^{-kt}): ::

    psi_2 = b_d (kf_max / kf_min) (1 - e^{-kf_min T}),
    psi_1(t) = psi_2 on [0, T),  psi_2 + delta0(T) kf_max / kf_min  for t >= T,
    delta_de(t) = psi_1(t) + ||I - C||_L1 sqrt(m) delta_tilde.

Without a filter (C = I) the estimate is the raw one and delta_de = delta0 (Lemma 3).

Lemma 5 (eq:k-bnd-actual) ::

    ||k*|| <= delta_u^L = (d_bar / 2) sup_X lambda_max(L^T G_hat L) / sigma_min>0(B^T L^{-T})
                          + delta_tilde + 2 delta_de(t),
    G_hat = <M df_hat/dx> + d_{f_hat} M + 2 lambda M,   W = M^{-1} = L L^T

(DESIGN.md errata: Lemma 2's formula holds for W = L L^T). With z = L^{-1} delta the energy
rate reads z^T L^T G_hat L z and the control authority B^T M delta = B^T L^{-T} z, so the
denominator is sigma(B^T L^{-T}) = sigma(L^{-1} B); both quantities do not depend on which
factor L of W is used (for the symmetric square root L = W^{1/2} the paper's "B^T L^{-1}" is the
same matrix). Computed in the dual form L^T G_hat L = L^{-1} (A W + W A^T - dW/dt_f + 2 lambda W)
L^{-T}, A = df_hat/dx, without inverting W. f_hat = f + B d_hat (learned drift) if a learned
model is given, else f.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate, optimize

from .dynamics import PlanarQuadrotor
from .estimator import EstimatorSettings
from .metric import Metric
from .params import (
    INPUT_DIM,
    STATE_DIM,
    STATE_NAMES,
    STATE_SET,
    Box,
    DisturbanceBounds,
    QuadrotorParams,
    input_set,
)


class BoundsError(ValueError):
    """Invalid input to a bound computation (names the bad value)."""


def _positive(name: str, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise BoundsError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _nonnegative(name: str, value) -> float:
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
        step = _positive("input grid step", input_step)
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
    a = _positive("estimator gain a", a)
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
    T = _positive("sampling time T", T)
    sqn = math.sqrt(c.n)
    return (2.0 * sqn * c.phi * T * (c.lipschitz_d * c.max_B_norm + c.lipschitz_B * c.bound_d)
            - math.expm1(-c.a * T) * sqn * c.bound_d * c.max_B_norm)


def raw_eeb(t: float, T: float, c: EstimationBoundConstants) -> float:
    """delta0(t) of eq:estimation_error_bound (N): b_d on [0, T), alpha(T) max||B^+|| after."""
    t = _nonnegative("time t", t)
    if t < T:
        return c.bound_d
    return alpha(T, c) * c.max_B_pinv_norm


def raw_eeb_after_first_sample(T: float, c: EstimationBoundConstants) -> float:
    """alpha(T) max ||B^+||: the Lemma 3 bound for t >= T (N)."""
    return alpha(T, c) * c.max_B_pinv_norm


def sample_time_for_eeb(eeb: float, c: EstimationBoundConstants) -> float:
    """The sampling time T (s) with alpha(T) max||B^+|| = eeb (alpha is increasing in T)."""
    eeb = _positive("requested EEB", eeb)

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
        _positive("filter bandwidth k_f", k)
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
    t = _nonnegative("time t", t)
    T = _positive("sampling time T", T)
    dt = _nonnegative("model error bound delta_tilde", model_error_bound)
    if filter_kf is None:
        return raw_eeb(t, T, c)
    kfs = np.atleast_1d(np.asarray(filter_kf, float))
    kmin, kmax = float(kfs.min()), float(kfs.max())
    _positive("filter bandwidth k_f", kmin)
    if l1_norm_I_minus_C is None:
        l1_norm_I_minus_C = filter_l1_norms(kfs)[1]
    psi2 = c.bound_d * kmax / kmin * (-math.expm1(-kmin * T))
    psi1 = psi2 if t < T else psi2 + raw_eeb_after_first_sample(T, c) * kmax / kmin
    return psi1 + l1_norm_I_minus_C * math.sqrt(m) * dt


# ----------------------------------------------------------------------------------------
# Lemma 5
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlEffortGain:
    """sup over the grid of lambda_max(L^T G_hat L) / sigma_min>0(B^T L^{-T}).

    gain: the sup (N per unit Riemann distance); argmax_state (6,); max_numerator (1/s),
    min_denominator; rate: lambda used (1/s); n_points: grid size; learned: whether the
    learned drift was used.
    """

    gain: float
    argmax_state: tuple[float, ...]
    max_numerator: float
    min_denominator: float
    rate: float
    n_points: int
    learned: bool


def _learned_jacobian(d_hat: Callable, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of d_hat at states x (K, 6) -> (K, 2, 6)."""
    J = np.empty((x.shape[0], INPUT_DIM, STATE_DIM))
    for i in range(STATE_DIM):
        e = np.zeros(STATE_DIM)
        e[i] = eps
        J[:, :, i] = (np.asarray(d_hat(x + e)) - np.asarray(d_hat(x - e))) / (2 * eps)
    return J


def energy_rate_matrix(metric: Metric, x: np.ndarray, rate: float, model=None,
                       d_hat: Callable | None = None) -> np.ndarray:
    """The dual form A W + W A^T - dW/dt_fhat + 2 lambda W at states x (K, 6) -> (K, 6, 6),
    A = df_hat/dx; equal to W G_hat W with G_hat of Lemma 5."""
    model = model or PlanarQuadrotor()
    x = np.atleast_2d(np.asarray(x, float))
    A = model.dfdx(x)
    fh = model.f(x)
    if d_hat is not None:
        Bm = model.B(x)
        A = A + Bm @ _learned_jacobian(d_hat, x)
        fh = fh + np.einsum("kij,kj->ki", Bm, np.asarray(d_hat(x)))
    W = metric.W(x)
    Wdot = np.einsum("kijl,ki->kjl", metric.dW_dx(x), fh)
    AW = A @ W
    return AW + np.swapaxes(AW, -1, -2) - Wdot + 2.0 * rate * W


def control_effort_gain(metric: Metric, model=None, d_hat: Callable | None = None,
                        rate: float | None = None, states: np.ndarray | None = None,
                        counts: Sequence[int] | None = None,
                        state_set: Box = STATE_SET) -> ControlEffortGain:
    """The sup of Lemma 5 over a grid of X (or the given states (K, 6)).

    rate: lambda (default metric.rate); d_hat: learned model (states (K, 6) -> (K, 2)) for
    the learned drift f + B d_hat (Jacobian by central differences), else the nominal f;
    counts: grid points per axis (default (1, 1, 13, 13, 9, 13) nominal, positions 7 each
    with a learned model, which may depend on them).
    """
    model = model or PlanarQuadrotor()
    lam = _positive("contraction rate lambda", metric.rate if rate is None else rate)
    if states is None:
        if counts is None:
            counts = (1, 1, 13, 13, 9, 13) if d_hat is None else (7, 7, 9, 9, 5, 9)
        states = state_grid(state_set, counts)
    states = np.atleast_2d(np.asarray(states, float))
    if states.shape[-1] != STATE_DIM:
        raise BoundsError(f"states must have shape (K, 6), got {states.shape}")
    W = metric.W(states)
    try:
        L = np.linalg.cholesky(W)
    except np.linalg.LinAlgError as exc:
        raise BoundsError(f"metric W is not positive definite on the grid: {exc}") from None
    Cdual = energy_rate_matrix(metric, states, lam, model, d_hat)
    Linv = np.linalg.inv(L)
    H = Linv @ Cdual @ np.swapaxes(Linv, -1, -2)
    H = 0.5 * (H + np.swapaxes(H, -1, -2))
    num = np.linalg.eigvalsh(H)[:, -1]
    LinvB = Linv @ model.B(states)
    sv = np.linalg.svd(LinvB, compute_uv=False)               # (K, 2), descending
    tol = sv[:, :1] * 1e-12
    den = np.where(sv > tol, sv, np.inf).min(axis=-1)
    ratio = num / den
    k = int(np.argmax(ratio))
    return ControlEffortGain(
        gain=float(ratio[k]), argmax_state=tuple(float(v) for v in states[k]),
        max_numerator=float(num.max()), min_denominator=float(den.min()), rate=lam,
        n_points=int(states.shape[0]), learned=d_hat is not None)


def control_effort_bound(distance_bound: float, gain: float, model_error_bound: float,
                         eeb: float) -> float:
    """delta_u^L of eq:k-bnd-actual (N): d_bar/2 gain + delta_tilde + 2 delta_de."""
    d = _nonnegative("Riemann distance bound d_bar", distance_bound)
    return 0.5 * d * float(gain) + _nonnegative("model error bound", model_error_bound) + \
        2.0 * _nonnegative("EEB", eeb)


def straight_line_length(metric: Metric, x_a: np.ndarray, x_b: np.ndarray,
                         nodes: int = 32) -> float:
    """Riemann length of the straight segment x_a -> x_b (Gauss-Legendre quadrature): an
    upper bound on the Riemann distance d(x_a, x_b)."""
    x_a, x_b = np.asarray(x_a, float), np.asarray(x_b, float)
    s, w = np.polynomial.legendre.leggauss(nodes)
    s, w = 0.5 * (s + 1.0), 0.5 * w
    delta = x_b - x_a
    pts = x_a[None] + s[:, None] * delta[None]
    M = metric.M(pts)
    speed = np.sqrt(np.einsum("i,kij,j->k", delta, M, delta))
    return float(np.sum(w * speed))


def metric_bounds(metric: Metric, counts: Sequence[int] = (1, 1, 41, 41, 1, 1),
                  state_set: Box = STATE_SET) -> tuple[float, float]:
    """(alpha_1, alpha_2) with alpha_1 I <= M(x) <= alpha_2 I on a grid of X."""
    eig = np.linalg.eigvalsh(metric.W(state_grid(state_set, counts)))
    return 1.0 / float(eig[:, -1].max()), 1.0 / float(eig[:, 0].min())


# ----------------------------------------------------------------------------------------
# Theorem 1
# ----------------------------------------------------------------------------------------
def shrink_box(box: Box, radius: float) -> Box | None:
    """U minus the 2-norm ball of the given radius (Minkowski difference): the box shrunk by
    the radius on every face, None if empty."""
    r = _nonnegative("radius", radius)
    lo, hi = box.lo + r, box.hi - r
    if np.any(lo > hi):
        return None
    return Box(tuple(float(v) for v in lo), tuple(float(v) for v in hi))


@dataclass(frozen=True)
class ConditionResult:
    """One sufficient condition: label (equation), holds (None if not evaluated), detail."""

    label: str
    holds: bool | None
    detail: str


@dataclass(frozen=True)
class Theorem1Check:
    """The conditions of Theorem 1 for one plan; ``all_hold`` is True only if each holds."""

    conditions: tuple[ConditionResult, ...]

    @property
    def all_hold(self) -> bool:
        return all(c.holds is True for c in self.conditions)

    def by_label(self, label: str) -> ConditionResult:
        for c in self.conditions:
            if c.label == label:
                return c
        raise KeyError(f"no condition {label!r}; have {[c.label for c in self.conditions]}")

    def format(self) -> str:
        lines = []
        for c in self.conditions:
            mark = {True: "holds", False: "FAILS", None: "not evaluated"}[c.holds]
            lines.append(f"  {c.label:<42s} {mark:<14s} {c.detail}")
        return "\n".join(lines)


def check_theorem1(
    t: np.ndarray,
    x_plan: np.ndarray,
    u_plan: np.ndarray,
    x0: np.ndarray,
    metric: Metric | None = None,
    d_hat: Callable | None = None,
    model_error_bound: float | None = None,
    settings: EstimatorSettings | None = None,
    theoretical_eeb: bool = False,
    constants: EstimationBoundConstants | None = None,
    gain: ControlEffortGain | None = None,
    model: PlanarQuadrotor | None = None,
    state_set: Box = STATE_SET,
    epsilon: float = 1e-6,
) -> Theorem1Check:
    """Check Theorem 1's sufficient conditions for a plan (t (T,), x* (T, 6), u* (T, 2)) and
    an actual start x0 (6,).

    Conditions: x(0) in X and x*(t) in X; eq:u-traj-condition-for-feasibility
    (u* + d_hat(x*) in U minus D, D the b_d ball); eq:ustar-bardeltauL-condition
    (u* in U minus the delta_u^L(t) ball, needs a metric) with
    d_bar(t) = d(x*(0), x(0)) e^{-lambda t} + epsilon (d bounded by the straight-line length);
    eq:xstar0-x0-condition as intended (the tube of radius sqrt(alpha2/alpha1)
    ||x(0) - x*(0)|| e^{-lambda t} around x*(t) inside int X) and as printed (a ball about
    the origin, impossible here since the origin is on the boundary of X).
    delta_de(t): the estimator settings' schedule (b_d, then the EEB) or, with
    theoretical_eeb, Lemma 3 / Lemma 4 at the settings' T_s. model_error_bound: delta_tilde
    (default b_d without a learned model).
    """
    model = model or PlanarQuadrotor()
    settings = settings or EstimatorSettings()
    bounds = DisturbanceBounds()
    U = input_set(model.params)
    t = np.asarray(t, float)
    x_plan = np.asarray(x_plan, float)
    u_plan = np.asarray(u_plan, float)
    x0 = np.asarray(x0, float)
    if x_plan.shape != (t.size, STATE_DIM) or u_plan.shape != (t.size, INPUT_DIM):
        raise BoundsError(f"plan shapes t {t.shape}, x {x_plan.shape}, u {u_plan.shape} "
                          "do not match (T,), (T, 6), (T, 2)")
    if model_error_bound is None:
        if d_hat is not None:
            raise BoundsError("model_error_bound (delta_tilde) is required with a learned model")
        model_error_bound = bounds.bound
    conds: list[ConditionResult] = []

    in_x0 = bool(state_set.contains(x0))
    conds.append(ConditionResult("x(0) in X", in_x0, f"x(0) = {np.round(x0, 4).tolist()}"))
    inside = state_set.contains(x_plan, tol=1e-9)
    conds.append(ConditionResult(
        "x*(t) in X", bool(inside.all()), f"{int((~inside).sum())} of {t.size} samples outside"))

    dh = np.zeros_like(u_plan) if d_hat is None else np.asarray(d_hat(x_plan))
    UD = shrink_box(U, bounds.bound)
    v = u_plan + dh
    if UD is None:
        conds.append(ConditionResult("eq:u-traj-condition-for-feasibility", False,
                                     "U minus D is empty"))
    else:
        ok = UD.contains(v)
        conds.append(ConditionResult(
            "eq:u-traj-condition-for-feasibility", bool(ok.all()),
            f"U-D = [{UD.lo[0]:.3f}, {UD.hi[0]:.3f}] N per rotor; u*+d_hat in "
            f"[{v.min():.3f}, {v.max():.3f}] N; {int((~ok).sum())} of {t.size} samples outside"))

    if metric is None:
        conds.append(ConditionResult("eq:ustar-bardeltauL-condition", None, "needs a metric"))
        conds.append(ConditionResult("eq:xstar0-x0-condition (tube)", None, "needs a metric"))
    else:
        lam = metric.rate
        if gain is None:
            gain = control_effort_gain(metric, model, d_hat)
        d0 = straight_line_length(metric, x_plan[0], x0)
        dbar = d0 * np.exp(-lam * (t - t[0])) + epsilon
        T = settings.sample_time
        if theoretical_eeb:
            constants = constants or estimation_bound_constants(model)
            eeb = np.array([filtered_eeb(tk - t[0], T, constants, settings.filter_kf,
                                         model_error_bound) for tk in t])
        else:
            eeb = np.array([settings.eeb_at(tk - t[0]) for tk in t])
        du = 0.5 * dbar * gain.gain + model_error_bound + 2.0 * eeb
        lo_ok = u_plan >= U.lo + du[:, None]
        hi_ok = u_plan <= U.hi - du[:, None]
        ok = np.all(lo_ok & hi_ok, axis=-1)
        conds.append(ConditionResult(
            "eq:ustar-bardeltauL-condition", bool(ok.all()),
            f"delta_u^L in [{du.min():.3g}, {du.max():.3g}] N (gain {gain.gain:.4g}, "
            f"d(x*0,x0) <= {d0:.4g}, delta_tilde {model_error_bound:.4g}, "
            f"delta_de in [{eeb.min():.3g}, {eeb.max():.3g}]); U/2 = {U.hi[0] / 2:.3f} N; "
            f"{int((~ok).sum())} of {t.size} samples violate"))
        a1, a2 = metric_bounds(metric)
        r = math.sqrt(a2 / a1) * float(np.linalg.norm(x0 - x_plan[0])) * np.exp(
            -lam * (t - t[0]))
        inner = np.all((x_plan - r[:, None] > state_set.lo) & (x_plan + r[:, None] < state_set.hi),
                       axis=-1)
        conds.append(ConditionResult(
            "eq:xstar0-x0-condition (tube)", bool(inner.all()),
            f"tube radius sqrt(a2/a1)|x0-x*0| = {r[0]:.4g} at t=0 (a2/a1 = {a2 / a1:.4g}); "
            f"{int((~inner).sum())} of {t.size} samples leave int X"))
    R = np.linalg.norm(x_plan, axis=-1)
    lit = bool(np.all((-R[:, None] > state_set.lo) & (R[:, None] < state_set.hi)))
    conds.append(ConditionResult(
        "eq:xstar0-x0-condition (as printed)", lit,
        "ball about the origin of radius >= ||x*(t)||; X's positions start at 0, so the origin "
        "is not interior and the printed condition cannot hold"))
    return Theorem1Check(tuple(conds))


# ----------------------------------------------------------------------------------------
# reference setup report
# ----------------------------------------------------------------------------------------
PAPER_PHI = 783.96
PAPER_SAMPLE_TIME_FOR_EEB = 2.04e-7


def paper_phi_reproduction(model: PlanarQuadrotor | None = None) -> EstimationBoundConstants:
    """The paper's phi: u-grid of step 0.5 N (max 7.0 N, not 7.1515) and b_d = 3.54."""
    return estimation_bound_constants(
        model, bounds=DisturbanceBounds(bound=3.54), counts=(2, 2, 11, 11, 11, 11),
        input_step=0.5, refine=False)


@dataclass(frozen=True)
class ReferenceBounds:
    """All bounds of the reference setup (see :func:`reference_bounds`)."""

    constants: EstimationBoundConstants
    paper_constants: EstimationBoundConstants
    sample_time: float
    eeb: float
    alpha_at_sample_time: float
    raw_eeb_at_sample_time: float
    sample_time_for_eeb: float
    sample_time_for_eeb_paper_phi: float
    filter_kf: float
    filter_l1_C: float
    filter_l1_I_minus_C: float
    filtered_eeb_first_period: float
    filtered_eeb_at_sample_time: float
    filtered_eeb_at_theoretical_time: float
    model_error_bound: float
    input_tightening: Box | None
    hover_thrust: float
    gain: ControlEffortGain | None
    distance_bound: float | None
    effort_bound_first_period: float | None
    effort_bound_empirical_eeb: float | None
    effort_bound_lemma3_eeb: float | None
    theorem1_hover: Theorem1Check | None
    metric_note: str


def reference_bounds(metric: Metric | None = None, settings: EstimatorSettings | None = None,
                     filter_kf: float = 30.0, task: str = "task1") -> ReferenceBounds:
    """Compute every bound for the reference setup (no learning, delta_tilde = b_d).

    metric: for Lemma 5 and Theorem 1 (None: those parts are skipped); task: whose planned /
    actual start define d_bar = d(x*(0), x(0)) (straight-line bound) and the hover check.
    """
    from .params import get_task

    settings = settings or EstimatorSettings()
    model = PlanarQuadrotor()
    c = estimation_bound_constants(model, a=settings.a)
    cp = paper_phi_reproduction(model)
    T = settings.sample_time
    l1c, l1i = filter_l1_norms(filter_kf)
    dtil = DisturbanceBounds().bound
    T_eeb = sample_time_for_eeb(settings.eeb, c)
    gain = dist = eff_0 = eff_emp = eff_th = th = None
    note = "no metric given: Lemma 5 and Theorem 1's effort condition skipped"
    if metric is not None:
        note = f"metric: {metric.feature_kind}, lambda = {metric.rate}, " \
               f"w in [{metric.w_lower}, {metric.w_upper}]"
        gain = control_effort_gain(metric, model)
        spec = get_task(task)
        xs0, x0 = spec.state(spec.planned_start), spec.state(spec.actual_start)
        dist = straight_line_length(metric, xs0, x0)
        eff_0 = control_effort_bound(dist, gain.gain, dtil, settings.initial_eeb)
        eff_emp = control_effort_bound(dist, gain.gain, dtil, settings.eeb)
        eff_th = control_effort_bound(dist, gain.gain, dtil, raw_eeb(T, T, c))
        tt = np.linspace(0.0, 1.0, 501)
        th = check_theorem1(
            tt, np.repeat(xs0[None], tt.size, 0),
            np.repeat(model.hover_input()[None], tt.size, 0), x0, metric, settings=settings,
            gain=gain, model=model)
    return ReferenceBounds(
        constants=c, paper_constants=cp, sample_time=T, eeb=settings.eeb,
        alpha_at_sample_time=alpha(T, c), raw_eeb_at_sample_time=raw_eeb(T, T, c),
        sample_time_for_eeb=T_eeb,
        sample_time_for_eeb_paper_phi=sample_time_for_eeb(
            settings.eeb, _with_phi(c, PAPER_PHI)),
        filter_kf=filter_kf, filter_l1_C=l1c, filter_l1_I_minus_C=l1i,
        filtered_eeb_first_period=filtered_eeb(0.0, T, c, filter_kf, dtil),
        filtered_eeb_at_sample_time=filtered_eeb(T, T, c, filter_kf, dtil),
        filtered_eeb_at_theoretical_time=filtered_eeb(T_eeb, T_eeb, c, filter_kf, dtil),
        model_error_bound=dtil, input_tightening=shrink_box(input_set(), DisturbanceBounds().bound),
        hover_thrust=QuadrotorParams().hover_thrust, gain=gain, distance_bound=dist,
        effort_bound_first_period=eff_0, effort_bound_empirical_eeb=eff_emp,
        effort_bound_lemma3_eeb=eff_th, theorem1_hover=th,
        metric_note=note)


def _with_phi(c: EstimationBoundConstants, phi: float) -> EstimationBoundConstants:
    """Copy of c whose phi equals the given value (by adjusting max ||f + B u||)."""
    from dataclasses import replace
    return replace(c, max_dynamics_norm=phi - c.bound_d * c.max_B_norm)


def format_reference_bounds(r: ReferenceBounds) -> str:
    """A human-readable table of :class:`ReferenceBounds`."""
    c, cp = r.constants, r.paper_constants
    out = io.StringIO()
    p = out.write
    p(f"Lemma 3 (estimation error bound), n = {c.n}, a = {c.a:g}, L_d = {c.lipschitz_d:g}, "
      f"L_B = {c.lipschitz_B:g}, b_d = {c.bound_d:.4f} N\n")
    p(f"  grid: {c.grid}\n")
    p(f"  max ||f + B u|| over X x U   {c.max_dynamics_norm:10.3f}   at x = "
      f"{np.round(c.argmax_state, 4).tolist()}, u = {np.round(c.argmax_input, 4).tolist()}\n")
    p(f"  max ||B||                    {c.max_B_norm:10.4f}   (sqrt(2) l / J)\n")
    p(f"  max ||B^+||                  {c.max_B_pinv_norm:10.5f}   (m / sqrt(2))\n")
    p(f"  phi                          {c.phi:10.3f}   (paper {PAPER_PHI}: "
      f"{100 * (c.phi / PAPER_PHI - 1):+.2f} %)\n")
    p(f"  phi, paper's grid            {cp.phi:10.3f}   (u step 0.5 N stops at 7.0 N, "
      f"b_d = 3.54)\n")
    p(f"  alpha(T_s = {r.sample_time:g} s)       {r.alpha_at_sample_time:10.4g}\n")
    p(f"  delta0 for t >= T_s          {r.raw_eeb_at_sample_time:10.4g} N   "
      f"(b_d = {c.bound_d:.4f} N on [0, T_s))\n")
    p(f"  T_s for EEB {r.eeb:g} N          {r.sample_time_for_eeb:10.4g} s "
      f"(paper {PAPER_SAMPLE_TIME_FOR_EEB:g}: "
      f"{100 * (r.sample_time_for_eeb / PAPER_SAMPLE_TIME_FOR_EEB - 1):+.2f} %; "
      f"with phi = {PAPER_PHI}: {r.sample_time_for_eeb_paper_phi:.4g} s)\n")
    p(f"Lemma 4 (filtered, C = {r.filter_kf:g}/(s + {r.filter_kf:g}), delta_tilde = "
      f"{r.model_error_bound:.4f} N, no learning)\n")
    p(f"  ||C||_L1 = {r.filter_l1_C:.6f}, ||I - C||_L1 = {r.filter_l1_I_minus_C:.6f} "
      "(impulse response; the paper's proof uses 1)\n")
    p(f"  delta_de on [0, T_s)         {r.filtered_eeb_first_period:10.4g} N\n")
    p(f"  delta_de, T_s = {r.sample_time:g} s      {r.filtered_eeb_at_sample_time:10.4g} N\n")
    p(f"  delta_de, T_s = {r.sample_time_for_eeb:.3g} s  "
      f"{r.filtered_eeb_at_theoretical_time:10.4g} N   (dominated by 2 sqrt(2) delta_tilde)\n")
    p("Input tightening (eq:u-traj-condition-for-feasibility)\n")
    if r.input_tightening is None:
        p("  U minus D is empty\n")
    else:
        p(f"  U minus D = [{r.input_tightening.lo[0]:.3f}, {r.input_tightening.hi[0]:.3f}] N "
          f"per rotor; hover {r.hover_thrust:.3f} N is "
          f"{'inside' if r.input_tightening.contains(np.full(2, r.hover_thrust)) else 'OUTSIDE'}"
          " -> fails for every plan that starts or ends at rest without learning\n")
    p("Lemma 5 (control effort)\n")
    p(f"  {r.metric_note}\n")
    if r.gain is not None:
        g = r.gain
        p(f"  sup lambda_max(L^T G L) / sigma_min(B^T L^-T) = {g.gain:.4g} "
          f"(grid {g.n_points} points, max numerator {g.max_numerator:.4g}, min denominator "
          f"{g.min_denominator:.4g}, at x = {np.round(g.argmax_state, 3).tolist()})\n")
        p(f"  d(x*(0), x(0)) <= {r.distance_bound:.4g} (straight line, task start offset)\n")
        p("  delta_u^L (d_bar at t = 0, delta_tilde = b_d; it must stay below U/2 = "
          f"{input_set().hi[0] / 2:.3f} N)\n")
        p(f"    on [0, T_s), delta_de = b_d           {r.effort_bound_first_period:10.4g} N\n")
        p(f"    t >= T_s, empirical EEB {r.eeb:g} N      {r.effort_bound_empirical_eeb:10.4g} N\n")
        p(f"    t >= T_s, Lemma 3 EEB at T_s          {r.effort_bound_lemma3_eeb:10.4g} N\n")
    if r.theorem1_hover is not None:
        p("Theorem 1 on a hover plan at the task's planned start (actual start offset):\n")
        p(r.theorem1_hover.format() + "\n")
    return out.getvalue()


def print_reference_bounds(metric: Metric | str | None = "default", file=None) -> ReferenceBounds:
    """Compute and print the reference bounds. metric: a Metric, None, or "default" to try
    :func:`decm_mj.metric.load_metric` (skipped with a note if the artifact is missing)."""
    import sys

    from .metric import MetricError, load_metric

    note = None
    if isinstance(metric, str):
        if metric != "default":
            raise BoundsError(f"metric must be a Metric, None or 'default', got {metric!r}")
        try:
            metric = load_metric()
        except MetricError as exc:
            metric, note = None, str(exc)
    r = reference_bounds(metric)
    text = format_reference_bounds(r)
    if note:
        text += f"  (default metric unavailable: {note})\n"
    print(text, end="", file=file or sys.stdout)
    return r


__all__ = [
    "PAPER_PHI", "PAPER_SAMPLE_TIME_FOR_EEB", "BoundsError", "ConditionResult",
    "ControlEffortGain", "EstimationBoundConstants", "ReferenceBounds", "Theorem1Check",
    "alpha", "check_theorem1", "control_effort_bound", "control_effort_gain",
    "energy_rate_matrix", "estimation_bound_constants", "filter_l1_norms", "filtered_eeb",
    "format_reference_bounds", "l1_norm_state_space", "metric_bounds",
    "paper_phi_reproduction", "print_reference_bounds", "raw_eeb",
    "raw_eeb_after_first_sample", "reference_bounds", "sample_time_for_eeb", "shrink_box",
    "state_grid", "straight_line_length",
]
