"""Lemma 5 (the control-effort bound) and Theorem 1's sufficient conditions.

Lemma 5 (eq:k-bnd-actual) ::

    ||k*|| <= delta_u^L = (d_bar / 2) sup_X lambda_max(L^T G_hat L) / sigma_min>0(B^T L^{-T})
                          + delta_tilde + 2 delta_de(t),
    G_hat = <M df_hat/dx> + d_{f_hat} M + 2 lambda M,   W = M^{-1} = L L^T

(a correction of the paper, listed in the paper map docs/paper-map.md: Lemma 2's formula
holds for W = L L^T). With z = L^{-1} delta the energy rate reads z^T L^T G_hat L z and the
control authority B^T M delta = B^T L^{-T} z, so the denominator is sigma(B^T L^{-T}) =
sigma(L^{-1} B); both quantities do not depend on which factor L of W is used (for the
symmetric square root L = W^{1/2} the paper's "B^T L^{-1}" is the same matrix). Computed in
the dual form L^T G_hat L = L^{-1} (A W + W A^T - dW/dt_f + 2 lambda W) L^{-T}, A =
df_hat/dx, without inverting W. f_hat = f + B d_hat (learned drift) if a learned model is
given, else f.

The estimation error bounds delta_de(t) these conditions use are those of Lemmas 3 and 4
(:mod:`decm_mj.estimation.bounds`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from decm_mj.ccm.metric import Metric
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation.bounds import (
    BoundsError,
    EstimationBoundConstants,
    check_nonnegative,
    check_positive,
    estimation_bound_constants,
    filtered_eeb,
    state_grid,
)
from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.params import (
    INPUT_DIM,
    STATE_DIM,
    STATE_SET,
    Box,
    DisturbanceBounds,
    input_set,
)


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
    lam = check_positive("contraction rate lambda", metric.rate if rate is None else rate)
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
    d = check_nonnegative("Riemann distance bound d_bar", distance_bound)
    return 0.5 * d * float(gain) + check_nonnegative("model error bound", model_error_bound) + \
        2.0 * check_nonnegative("EEB", eeb)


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
    r = check_nonnegative("radius", radius)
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
        if theoretical_eeb:
            constants = constants or estimation_bound_constants(model)
            eeb = np.array([filtered_eeb(tk - t[0], settings.sample_time, constants,
                                         settings.filter_kf, model_error_bound) for tk in t])
        else:
            eeb = np.array([settings.eeb_at(tk - t[0]) for tk in t])
        if gain is None:
            gain = control_effort_gain(metric, model, d_hat)
        conds.extend(_metric_conditions(t, x_plan, u_plan, x0, metric, gain, eeb,
                                        model_error_bound, U, state_set, epsilon))
    R = np.linalg.norm(x_plan, axis=-1)
    lit = bool(np.all((-R[:, None] > state_set.lo) & (R[:, None] < state_set.hi)))
    conds.append(ConditionResult(
        "eq:xstar0-x0-condition (as printed)", lit,
        "ball about the origin of radius >= ||x*(t)||; X's positions start at 0, so the origin "
        "is not interior and the printed condition cannot hold"))
    return Theorem1Check(tuple(conds))


def _metric_conditions(t: np.ndarray, x_plan: np.ndarray, u_plan: np.ndarray, x0: np.ndarray,
                       metric: Metric, gain: ControlEffortGain, eeb: np.ndarray,
                       model_error_bound: float, U: Box, state_set: Box, epsilon: float
                       ) -> list[ConditionResult]:
    """The two conditions of :func:`check_theorem1` that need a metric: the input margin
    eq:ustar-bardeltauL-condition with delta_u^L(t) = d_bar(t) gain / 2 + delta_tilde
    + 2 delta_de(t) (eeb (T,) N: delta_de at the plan's times; d_bar(t) = d(x*(0), x(0))
    e^{-lambda t} + epsilon), and the tube condition eq:xstar0-x0-condition as intended."""
    lam = metric.rate
    d0 = straight_line_length(metric, x_plan[0], x0)
    dbar = d0 * np.exp(-lam * (t - t[0])) + epsilon
    du = 0.5 * dbar * gain.gain + model_error_bound + 2.0 * eeb
    lo_ok = u_plan >= U.lo + du[:, None]
    hi_ok = u_plan <= U.hi - du[:, None]
    ok = np.all(lo_ok & hi_ok, axis=-1)
    margin = ConditionResult(
        "eq:ustar-bardeltauL-condition", bool(ok.all()),
        f"delta_u^L in [{du.min():.3g}, {du.max():.3g}] N (gain {gain.gain:.4g}, "
        f"d(x*0,x0) <= {d0:.4g}, delta_tilde {model_error_bound:.4g}, "
        f"delta_de in [{eeb.min():.3g}, {eeb.max():.3g}]); U/2 = {U.hi[0] / 2:.3f} N; "
        f"{int((~ok).sum())} of {t.size} samples violate")
    a1, a2 = metric_bounds(metric)
    r = math.sqrt(a2 / a1) * float(np.linalg.norm(x0 - x_plan[0])) * np.exp(
        -lam * (t - t[0]))
    inner = np.all((x_plan - r[:, None] > state_set.lo) & (x_plan + r[:, None] < state_set.hi),
                   axis=-1)
    tube = ConditionResult(
        "eq:xstar0-x0-condition (tube)", bool(inner.all()),
        f"tube radius sqrt(a2/a1)|x0-x*0| = {r[0]:.4g} at t=0 (a2/a1 = {a2 / a1:.4g}); "
        f"{int((~inner).sum())} of {t.size} samples leave int X")
    return [margin, tube]


__all__ = [
    "ConditionResult", "ControlEffortGain", "Theorem1Check", "check_theorem1",
    "control_effort_bound", "control_effort_gain", "energy_rate_matrix", "metric_bounds",
    "shrink_box", "straight_line_length",
]
