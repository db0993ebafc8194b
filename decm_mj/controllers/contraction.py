"""The contraction-metric controllers: DE-CCM (the paper's), CCM, RCCM and Ad-CCM.

All four share one loop per control sample (t, x):

1. the reference (x*, u*) at t and the learned value d_hat(x*) (tabulated ahead in chunks);
2. the geodesic from x* to x (warm-started pseudospectral solver, :mod:`decm_mj.geodesic`),
   giving E, gamma_s(0), gamma_s(1); a non-converged solve reuses the previous sample's
   energy and tangents and is reported (``geodesic_converged=False``; the loop ends the run
   after 5 in a row);
3. the law of :mod:`decm_mj.controllers.law` with inputs that depend on the controller:

   ========  ===================================  ==========================
   name      d_check in phi0                      eeb
   ========  ===================================  ==========================
   ccm       d_hat(x)  (learned dynamics only)    0
   rccm      d_hat(x)  (model-error estimate 0)   b_d
   de-ccm    filtered estimate (estimator)         b_d on [0, T_s), then EEB
   ad-ccm    d_hat(x), then u -= Phi(x) theta     0
   ========  ===================================  ==========================

4. U is enforced by clipping (counted as saturation).

Ad-CCM (Lopez & Slotine): u = u_ccm - Phi(x) theta_hat with
theta_hat' = Gamma Phi(x)^T B^T M(x) gamma_s(1), discretized by forward Euler at the
control rate (theta_hat is held over a control period), theta_hat(0) = 0. Regressors:
``"true"`` Phi = [1; 1] rho(p) (v_x^2 + v_z^2) (the no-learning case; true theta = s/2),
``"poly"`` the paper's second-order polynomial [1; 1][1, p_x, p_x^2, p_z, p_z^2, v_x, v_x^2,
v_z, v_z^2] for the learned model's error.

The estimator is fed the input this controller *commanded* (DESIGN.md section 1).

The reference's derivative. dE/dt contains -2 gamma_s(0)^T M(x*) xdot*, where xdot* is the
time derivative of the reference that is actually tracked. The paper writes F_l(x*, u*),
equal to it for an exactly feasible reference. A collocation plan satisfies the dynamics
only at its knots and midpoints: between them the Hermite cubic's derivative differs from
F_l(x*, u*) by up to 0.04 (v_x channel, task 1, 60 segments; mean 8e-4). Because
M = W^{-1} reaches 1/w_lower = 100, this defect enters dE/dt with a weight that dominates
lambda E once E is small (about 1e-2), and E then stops decaying in MuJoCo even though the
condition holds at every sample. So by default the law uses the trajectory's own
derivative (``sample_xdot``, exact for the interpolant); ``reference_derivative="model"``
restores the paper's F_l(x*, u*).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from ..dynamics import PlanarQuadrotor
from ..estimator import (
    DisturbanceEstimator,
    EstimatorSettings,
    _planar_step,
    planar_drift_kernel,
)
from ..geodesic import DEFAULT_DEGREE, DEFAULT_NODES, GeodesicSolver
from ..geodesic_kernels import (
    CODE_BAD_ENDPOINT,
    CODE_CONVERGED,
    OUT_ENERGY,
    cholesky_inplace,
    cholesky_solve,
    solve_geodesic_kernel,
)
from ..metric import Metric, metric_eval
from ..params import DisturbanceBounds, QuadrotorParams, input_set
from ..types import ControlOutput, Reference
from .law import clip_to_box, min_norm_correction, rre_terms

CONTRACTION_CONTROLLERS = ("de-ccm", "ccm", "rccm", "ad-ccm")
AD_CCM_REGRESSORS = ("true", "poly")
_CHUNK = 4096


@dataclass(frozen=True)
class ContractionSettings:
    """Settings of a contraction controller.

    kind: one of CONTRACTION_CONTROLLERS; rate: lambda (1/s), default the metric's;
    estimator: estimator settings (DE-CCM only: a, T_s, k_f, EEB); rccm_eeb: the bound used
    by RCCM (N, default b_d); adaptation_gain: Gamma (scalar times I) for Ad-CCM;
    regressor: "true" or "poly" for Ad-CCM; reference_derivative: where xdot* in the energy
    condition comes from, "trajectory" (the reference's own time derivative, when it has
    ``sample_xdot``) or "model" (the paper's F_l(x*, u*)); geodesic_degree, geodesic_nodes: solver
    discretization; enforce_input_set: clip to U.
    """

    kind: str = "de-ccm"
    rate: float | None = None
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    rccm_eeb: float = DisturbanceBounds().bound
    adaptation_gain: float = 100.0
    regressor: str = "true"
    reference_derivative: str = "trajectory"
    geodesic_degree: int = DEFAULT_DEGREE
    geodesic_nodes: int = DEFAULT_NODES
    enforce_input_set: bool = True

    def __post_init__(self) -> None:
        if self.kind not in CONTRACTION_CONTROLLERS:
            raise ValueError(
                f"unknown controller {self.kind!r}; valid: {', '.join(CONTRACTION_CONTROLLERS)}")
        if self.rate is not None and not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"contraction rate must be positive, got {self.rate!r}")
        if not (math.isfinite(self.rccm_eeb) and self.rccm_eeb >= 0):
            raise ValueError(f"RCCM bound must be >= 0, got {self.rccm_eeb!r}")
        if not (math.isfinite(self.adaptation_gain) and self.adaptation_gain > 0):
            raise ValueError(f"adaptation gain must be positive, got {self.adaptation_gain!r}")
        if self.reference_derivative not in ("trajectory", "model"):
            raise ValueError(
                "reference_derivative must be 'trajectory' or 'model', got "
                f"{self.reference_derivative!r}")
        if self.regressor not in AD_CCM_REGRESSORS:
            raise ValueError(
                f"unknown Ad-CCM regressor {self.regressor!r}; valid: {AD_CCM_REGRESSORS}")


@numba.njit(cache=True)
def _metric_solve(kind, exps, coeffs, x, g, W, Wp, Wv, out) -> bool:
    """out = W(x)^{-1} g = M(x) g (6,); False if W(x) is not positive definite."""
    metric_eval(kind, exps, coeffs, x[2], x[3], W, Wp, Wv)
    if not cholesky_inplace(W):
        return False
    cholesky_solve(W, g, out)
    return True


@numba.njit(cache=True)
def contraction_law_kernel(kind, exps, coeffs, B, gravity, x, x_ref, u_ref, xdot_ref, gs0,
                           gs1, energy, d_check, eeb, rate, u_min, u_max, clip,
                           work, out) -> bool:
    """One evaluation of the min-norm law. out = [u1, u2, phi0, saturated, satisfied,
    M(x) gs1 (6)] (11,). work: scratch (>= 30,). False if a metric was not PD."""
    W = np.empty((6, 6))
    Wp = np.empty((6, 6))
    Wv = np.empty((6, 6))
    Mgs1 = work[0:6]
    Mgs0 = work[6:12]
    f_x = work[12:18]
    if not _metric_solve(kind, exps, coeffs, x, gs1, W, Wp, Wv, Mgs1):
        return False
    if not _metric_solve(kind, exps, coeffs, x_ref, gs0, W, Wp, Wv, Mgs0):
        return False
    planar_drift_kernel(x, gravity, f_x)
    phi0, phi1 = rre_terms(Mgs1, Mgs0, f_x, B, u_ref, d_check, xdot_ref, eeb, rate, energy)
    k = min_norm_correction(phi0, phi1)
    u = u_ref + k
    saturated = False
    if clip:
        u, saturated = clip_to_box(u, u_min, u_max)
    value = phi0 + phi1[0] * (u[0] - u_ref[0]) + phi1[1] * (u[1] - u_ref[1])
    out[0] = u[0]
    out[1] = u[1]
    out[2] = phi0
    out[3] = 1.0 if saturated else 0.0
    out[4] = 1.0 if value <= 1e-9 * max(1.0, abs(phi0)) else 0.0
    for i in range(6):
        out[5 + i] = Mgs1[i]
    return True


def ad_ccm_regressor(kind: str, x: np.ndarray) -> np.ndarray:
    """Phi(x), (2, p): "true" p = 1, "poly" p = 9 (see the module docstring)."""
    px, pz, vx, vz = x[0], x[1], x[3], x[4]
    if kind == "true":
        rho = 1.0 / ((px - 5.0) ** 2 + (pz - 5.0) ** 2 + 1.0)
        row = np.array([rho * (vx * vx + vz * vz)])
    else:
        row = np.array([1.0, px, px * px, pz, pz * pz, vx, vx * vx, vz, vz * vz])
    return np.vstack([row, row])


class ContractionController:
    """A CCM-family controller tracking ``reference`` with ``metric`` (see module doc).

    learned_model: callable states (..., 6) -> d_hat (..., 2) in N, or None for no
    learning. params: the controller's model of the plant (nominal by default; a mismatch
    study changes only the plant).
    """

    def __init__(self, metric: Metric, reference: Reference,
                 settings: ContractionSettings | None = None,
                 learned_model: Callable[[np.ndarray], np.ndarray] | None = None,
                 params: QuadrotorParams | None = None) -> None:
        self.settings = settings or ContractionSettings()
        self.name = self.settings.kind
        self.metric = metric
        self.reference = reference
        self.learned_model = learned_model
        self.plant = PlanarQuadrotor(params)
        self.rate = float(self.settings.rate if self.settings.rate is not None else metric.rate)
        U = input_set(self.plant.params)
        self._u_min, self._u_max = U.lo.copy(), U.hi.copy()
        self._B = np.ascontiguousarray(self.plant.B_const, dtype=float)
        self._gravity = float(self.plant.params.gravity)
        self.solver = GeodesicSolver(metric, self.settings.geodesic_degree,
                                     self.settings.geodesic_nodes)
        self._kernel = (metric.kind_code, metric.exponents, np.ascontiguousarray(metric.coeffs))
        # basis T_k(t) - T_{k mod 2}(t), k = 2..D, at 9 curve samples (for last_geodesic)
        self._curve_t = np.linspace(-1.0, 1.0, 9)
        vander = np.polynomial.chebyshev.chebvander(self._curve_t, self.settings.geodesic_degree)
        ks = np.arange(2, self.settings.geodesic_degree + 1)
        self._curve_basis = vander[:, ks] - vander[:, ks % 2]
        self._last_endpoints = (np.zeros(6), np.zeros(6))
        self._work = np.zeros(32)
        self._out = np.zeros(11)
        self._zeros2 = np.zeros(2)
        self._zeros2.setflags(write=False)
        self.estimator: DisturbanceEstimator | None = None
        self.estimator_dt: float | None = None
        if self.name == "de-ccm":
            self.estimator_dt = self.settings.estimator.sample_time
        self.theta = np.zeros(0)
        self._control_dt = float("nan")

    # -- reference tabulation ------------------------------------------------------------
    def _tabulate(self, start: int) -> None:
        k = np.arange(start, start + _CHUNK)
        t = self._t0 + k * self._control_dt
        x_ref, u_ref = self.reference.sample(t)
        self._tab_x = np.array(x_ref, dtype=float)
        self._tab_u = np.array(u_ref, dtype=float)
        self._tab_x.setflags(write=False)
        self._tab_u.setflags(write=False)
        if (self.settings.reference_derivative == "trajectory"
                and getattr(self.reference, "sample_xdot", None) is not None):
            xdot = self.reference.sample_xdot(t)
        else:
            d_hat = (np.zeros((_CHUNK, 2)) if self.learned_model is None
                     else self.learned_model(self._tab_x))
            xdot = self.plant.xdot(self._tab_x, self._tab_u, d_hat)
        self._tab_xdot = np.ascontiguousarray(xdot, dtype=float)
        self._tab_start = start

    def _learned(self, x: np.ndarray) -> np.ndarray:
        if self.learned_model is None:
            return self._zeros2
        fast = getattr(self.learned_model, "evaluate_one", None)
        return np.asarray(fast(x) if fast is not None else self.learned_model(x), dtype=float)

    # -- the Controller protocol ------------------------------------------------------------
    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        self._t0 = float(t0)
        self._control_dt = float(control_dt)
        self._tabulate(0)
        self.solver.reset()
        sv = self.solver
        self._geo_const = sv.kernel_args
        self._geo_state = (sv.tol, sv.max_iter, sv.max_factor_age, sv.line_check, sv.coef,
                           sv.factor, sv.work, sv.out, sv.istate)
        self.geodesic_us: list[float] = []
        self._prev = None
        self._u_prev: np.ndarray | None = None
        self._inv_dt = 1.0 / self._control_dt
        self._clip = self.settings.enforce_input_set and self.name != "ad-ccm"
        if self.name == "de-ccm":
            self.estimator = DisturbanceEstimator(self.settings.estimator, control_dt,
                                                  self.plant)
            self.estimator.reset(np.asarray(x0, dtype=float))
            # the hot path calls the estimator's kernel directly (inputs are checked here)
            est = self.estimator
            self._est_args = (est._state, est._consts, est._B, est._B_pinv)
            self._est_fx = np.zeros(6)
            self._est_raw = np.zeros(2)
            self._est_first_update = est.samples_per_update
            self._eeb_initial = self.settings.estimator.initial_eeb
            self._eeb = self.settings.estimator.eeb
        if self.name == "ad-ccm":
            p = 1 if self.settings.regressor == "true" else 9
            self.theta = np.zeros(p)

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        k = int((t - self._t0) * self._inv_dt + 0.5)
        i = k - self._tab_start
        if i < 0 or i >= _CHUNK:
            self._tabulate(k)
            i = 0
        x_ref = self._tab_x[i]
        u_ref = self._tab_u[i]
        xdot_ref = self._tab_xdot[i]
        x = np.ascontiguousarray(x, dtype=float)  # non-finite x: the geodesic solver raises

        # the solver's numba kernel called directly (GeodesicSolver.solve adds only checks
        # and copies; a bad endpoint is re-raised through it with the offending values)
        sv = self.solver
        tic = time.perf_counter()
        code = solve_geodesic_kernel(*self._geo_const, x_ref, x, *self._geo_state)
        self.geodesic_us.append((time.perf_counter() - tic) * 1e6)
        if code == CODE_BAD_ENDPOINT:
            sv.solve(x_ref, x)  # raises GeodesicInputError naming the bad values
        converged = code == CODE_CONVERGED
        self._last_endpoints = (x_ref, x)
        if converged or self._prev is None:
            energy = float(sv.out[OUT_ENERGY])
            gs0, gs1 = sv.gamma_s0, sv.gamma_s1
            if converged:
                self._prev = (energy, gs0.copy(), gs1.copy())
        else:
            energy, gs0, gs1 = self._prev

        d_hat_x = self._learned(x)
        kind = self.name
        if kind == "de-ccm":
            d_check = np.empty(2)
            u_prev = self._zeros2 if self._u_prev is None else self._u_prev
            state, consts, B, B_pinv = self._est_args
            _planar_step(state, consts, B, B_pinv, x, u_prev, d_hat_x, d_check, self._est_raw,
                         self._gravity, self._est_fx)
            # EEB schedule (Lemma 3): b_d until the first update after t = T_s
            eeb = self._eeb_initial if k < self._est_first_update else self._eeb
        elif kind == "rccm":
            d_check, eeb = d_hat_x, self.settings.rccm_eeb
        else:
            d_check, eeb = d_hat_x, 0.0
        clip = self._clip
        ok = contraction_law_kernel(
            self._kernel[0], self._kernel[1], self._kernel[2], self._B, self._gravity, x,
            x_ref, u_ref, xdot_ref, gs0, gs1, energy, d_check, eeb, self.rate, self._u_min,
            self._u_max, clip, self._work, self._out)
        if not ok:
            raise FloatingPointError(
                f"metric W is not positive definite at x = {x} or x* = {x_ref} (t = {t:.4f})")
        out = self._out
        u = out[0:2].copy()
        saturated = bool(out[3])
        satisfied = bool(out[4])
        if kind == "ad-ccm":
            phi = ad_ccm_regressor(self.settings.regressor, x)
            u = u - phi @ self.theta
            # theta' = Gamma Phi^T B^T M(x) gs1, forward Euler over the control period
            self.theta = self.theta + self._control_dt * self.settings.adaptation_gain * (
                phi.T @ (self._B.T @ out[5:11]))
            if self.settings.enforce_input_set:
                u, saturated = clip_to_box(u, self._u_min, self._u_max)
        self._u_prev = u
        # x_ref, u_ref are rows of read-only tables; d_check is fresh or the learned value
        return ControlOutput(
            u=u, x_ref=x_ref, u_ref=u_ref, energy=float(energy), d_est=d_check,
            d_learned=d_hat_x, eeb=float(eeb), geodesic_converged=converged,
            rre_satisfied=satisfied, saturated=saturated)

    @property
    def last_geodesic(self) -> np.ndarray:
        """Samples (9, 6) of the current geodesic at s = 0 (x*), 1/8, ..., 1 (x).

        Evaluated with a precomputed basis: gamma = (x* + x)/2 + (x - x*)/2 t
        + sum_k a_k (T_k(t) - T_{k mod 2}(t)), t = 2 s - 1 (see :mod:`decm_mj.geodesic`).
        """
        x_star, x = self._last_endpoints
        return (0.5 * (x_star + x) + np.outer(self._curve_t, 0.5 * (x - x_star))
                + self._curve_basis @ self.solver.coef)


def make_controller(kind: str, metric: Metric, reference: Reference, *,
                    learned_model=None, estimator: EstimatorSettings | None = None,
                    regressor: str | None = None, **kwargs) -> ContractionController:
    """A contraction controller by name; ValueError listing the valid names otherwise.

    For Ad-CCM the regressor defaults to "true" without learning and "poly" with it.
    """
    if kind not in CONTRACTION_CONTROLLERS:
        raise ValueError(
            f"unknown controller {kind!r}; valid: {', '.join(CONTRACTION_CONTROLLERS)}")
    if regressor is None:
        regressor = "true" if learned_model is None else "poly"
    settings = ContractionSettings(kind=kind, estimator=estimator or EstimatorSettings(),
                                   regressor=regressor, **kwargs)
    return ContractionController(metric, reference, settings, learned_model)
