"""The contraction-metric controllers: DE-CCM (the paper's), CCM, RCCM and Ad-CCM.

All four share one loop per control sample (t, x):

1. the reference (x*, u*) at t and the learned value d_hat(x*) (tabulated ahead in chunks);
2. the geodesic from x* to x (warm-started pseudospectral solver, :mod:`decm_mj.geodesic.solver`),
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

   The law itself is a setting (``law``, :data:`decm_mj.controllers.law.LAWS`):
   ``min-norm`` (default, the paper's eq:qp) or ``cancel`` (the estimate cancelled on both
   rotors, the min-norm correction only for the nominal condition; docs/control-laws.md).
4. U is enforced by clipping (counted as saturation).

Steps 2-4 (and DE-CCM's estimator) run as ONE numba call per sample,
:func:`decm_mj.controllers.step_kernel.control_step_kernel`, which calls the solver, the
estimator and the law kernels in this order with the same operands (bitwise the results of
calling them one by one); only Ad-CCM's adaptive term stays in Python.

Ad-CCM (Lopez & Slotine): u = u_ccm - Phi(x) theta_hat with
theta_hat' = Gamma Phi(x)^T B^T M(x) gamma_s(1), discretized by forward Euler at the
control rate (theta_hat is held over a control period), theta_hat(0) = 0. Regressors:
``"true"`` Phi = [1; 1] rho(p) (v_x^2 + v_z^2) (the no-learning case; true theta = s/2),
``"poly"`` the paper's second-order polynomial [1; 1][1, p_x, p_x^2, p_z, p_z^2, v_x, v_x^2,
v_z, v_z^2] for the learned model's error.

The estimator is fed the input this controller *commanded* (the run contract,
docs/run-contract.md: ``u_cmd``, not the delayed input the plant receives), except with
predictor feedback (``predictor="model"``, :mod:`decm_mj.controllers.predictor`): then it is
fed the input the plant applies (the command sent the assumed delay earlier, the hover
input before the first one; with a modelled motor lag the modelled thrust), the geodesic
and the law are evaluated at the state predicted the assumed delay ahead against the
reference that far ahead, and the energy reported is that one; the ControlOutput's x_ref,
u_ref stay the present reference (the logged tracking error).

The reference's derivative. dE/dt contains -2 gamma_s(0)^T M(x*) xdot*, where xdot* is the
time derivative of the reference that is actually tracked. The paper writes F_l(x*, u*),
equal to it for an exactly feasible reference. By default a flight tracks one: the plan
re-integrated on the controller's model (:mod:`decm_mj.planning.consistent`), whose own
derivative is F_l(x*, u*) to interpolation error. A collocation plan flown as it is
(``--reference plan``) satisfies the dynamics only at its knots and midpoints: between them
the Hermite cubic's derivative differs from F_l(x*, u*) by up to 0.05 in the unmatched rows
in the plan's first and last second; because M = W^{-1} reaches 1/w_lower = 100, that
defect makes E rise at the end of the plan. The law uses the tracked reference's own
derivative (``sample_xdot``; ``reference_derivative="trajectory"``, the default: the xdot*
that dE/dt actually contains, for either reference); ``reference_derivative="model"``
restores the paper's F_l(x*, u*).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from decm_mj.ccm.metric import Metric
from decm_mj.controllers import DEFAULT_ADAPTATION_GAIN
from decm_mj.controllers.certificate_inputs import (
    SharedDefects,
    metric_norms,
    true_energies,
)
from decm_mj.controllers.law import LAWS, clip_to_box, law_code
from decm_mj.controllers.predictor import (
    P_RING,
    P_X,
    PREDICTORS,
    delay_samples,
    make_predictor_buffer,
    samples_per_step,
)
from decm_mj.controllers.step_kernel import (
    F_U_LAST,
    F_U_PREV,
    I_PRED_HEAD,
    STEP_BAD_ENDPOINT,
    STEP_BAD_ESTIMATOR_INPUT,
    STEP_FLAGS,
    StepBuffers,
    add_curve_line,
    control_step_kernel,
)
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation.estimator import STATE_SIZE, DisturbanceEstimator, EstimatorSettings
from decm_mj.geodesic.solver import DEFAULT_DEGREE, DEFAULT_NODES, GeodesicSolver
from decm_mj.params import DEFAULT_MOTOR_TAU, DisturbanceBounds, QuadrotorParams, input_set
from decm_mj.types import ControllerFailure, ControlOutput, Reference

CONTRACTION_CONTROLLERS = ("de-ccm", "ccm", "rccm", "ad-ccm")
AD_CCM_REGRESSORS = ("true", "poly")
GEODESIC_WARM_STARTS = ("previous", "closer")
_CHUNK = 4096
#: The lag-aware predictor's shaping time t_s (s): the command is T + (tau_m / t_s)(u - T).
DEFAULT_LAG_SHAPING_TIME = 0.01
_F64 = np.dtype(np.float64)
_ndarray, _empty, _ascontiguousarray = np.ndarray, np.empty, np.ascontiguousarray


@dataclass(frozen=True)
class ContractionSettings:
    """Settings of a contraction controller.

    kind: one of CONTRACTION_CONTROLLERS; rate: lambda (1/s), default the metric's;
    estimator: estimator settings (DE-CCM only: a, T_s, k_f, EEB); rccm_eeb: the bound used
    by RCCM (N, default b_d); adaptation_gain: Gamma (scalar times I) for Ad-CCM;
    regressor: "true" or "poly" for Ad-CCM; reference_derivative: where xdot* in the energy
    condition comes from, "trajectory" (the reference's own time derivative, when it has
    ``sample_xdot``) or "model" (the paper's F_l(x*, u*)); geodesic_degree, geodesic_nodes: solver
    discretization; geodesic_warm_start: "closer" (default: from the curve of the last or of
    two samples ago, whichever has the closer endpoints: fewer Newton steps under the
    min-norm law's period-2 chattering) or "previous" (always the last sample's curve; the
    two agree within the solver's tolerance, not bitwise); enforce_input_set: clip to U;
    law: the control law, one of :data:`decm_mj.controllers.law.LAWS` (default "min-norm");
    predictor: "none" (default) or "model" (predictor feedback for an input delay,
    :mod:`decm_mj.controllers.predictor`); assumed_delay: the delay the predictor assumes
    (s, a whole number of control periods; required with "model"); assumed_motor_tau: the
    first-order motor lag the predictor models (s, 0 = none; the thrusts become states of
    the prediction and the command is shaped through the lag with the gain
    assumed_motor_tau / lag_shaping_time, docs/control-laws.md); robust_layer: the robust
    term's boundary layer (energy / s; 0 = the paper's discontinuous term,
    :func:`decm_mj.controllers.law.robust_term`).
    """

    kind: str = "de-ccm"
    rate: float | None = None
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    rccm_eeb: float = DisturbanceBounds().bound
    adaptation_gain: float = DEFAULT_ADAPTATION_GAIN
    regressor: str = "true"
    reference_derivative: str = "trajectory"
    geodesic_degree: int = DEFAULT_DEGREE
    geodesic_nodes: int = DEFAULT_NODES
    geodesic_warm_start: str = "closer"
    enforce_input_set: bool = True
    law: str = LAWS[0]
    predictor: str = "none"
    assumed_delay: float | None = None
    assumed_motor_tau: float = DEFAULT_MOTOR_TAU
    lag_shaping_time: float = DEFAULT_LAG_SHAPING_TIME
    robust_layer: float = 0.0

    def __post_init__(self) -> None:
        law_code(self.law)  # ValueError naming an unknown law
        if self.predictor not in PREDICTORS:
            raise ValueError(
                f"unknown predictor {self.predictor!r}; valid: {', '.join(PREDICTORS)}")
        if self.predictor != "none" and self.assumed_delay is None:
            raise ValueError("predictor 'model' needs the assumed delay (s), got None")
        for name in ("assumed_motor_tau", "lag_shaping_time", "robust_layer"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.assumed_motor_tau > 0 and (self.predictor == "none" or self.kind == "ad-ccm"
                                           or not self.lag_shaping_time > 0):
            raise ValueError("a modelled motor lag needs predictor 'model', a positive "
                             "shaping time and a controller other than ad-ccm")
        if self.assumed_delay is not None and not (
                isinstance(self.assumed_delay, (int, float)) and math.isfinite(self.assumed_delay)
                and self.assumed_delay >= 0):
            raise ValueError(f"assumed delay must be >= 0 s, got {self.assumed_delay!r}")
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
        if self.geodesic_warm_start not in GEODESIC_WARM_STARTS:
            raise ValueError(
                f"unknown geodesic warm start {self.geodesic_warm_start!r}; valid: "
                f"{GEODESIC_WARM_STARTS}")
        if self.regressor not in AD_CCM_REGRESSORS:
            raise ValueError(
                f"unknown Ad-CCM regressor {self.regressor!r}; valid: {AD_CCM_REGRESSORS}")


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
        #: set by the batched loop while it assembles a batch's results: the reference's
        #: weighted defect computed once for the batch's flights (None: computed here)
        self.shared_defects: SharedDefects | None = None
        self.rate = float(self.settings.rate if self.settings.rate is not None else metric.rate)
        U = input_set(self.plant.params)
        self._u_min, self._u_max = U.lo.copy(), U.hi.copy()
        self._B = np.ascontiguousarray(self.plant.B_const, dtype=float)
        self._gravity = float(self.plant.params.gravity)
        self.solver = GeodesicSolver(metric, self.settings.geodesic_degree,
                                     self.settings.geodesic_nodes)
        self._clip = self.settings.enforce_input_set and self.name != "ad-ccm"
        self._step = StepBuffers(metric, self.solver, self._B, self._u_min, self._u_max,
                                 self._gravity, self.name, self._clip, self.settings.rccm_eeb,
                                 law_code(self.settings.law), self.settings.robust_layer)
        self.law = self.settings.law
        # basis T_k(t) - T_{k mod 2}(t), k = 2..D, at 9 curve samples (for last_geodesic)
        self._curve_t = np.linspace(-1.0, 1.0, 9)
        vander = np.polynomial.chebyshev.chebvander(self._curve_t, self.settings.geodesic_degree)
        ks = np.arange(2, self.settings.geodesic_degree + 1)
        self._curve_basis = vander[:, ks] - vander[:, ks % 2]
        self._last_endpoints = (np.zeros(6), np.zeros(6))
        self._zeros2 = np.zeros(2)
        self._zeros2.setflags(write=False)
        self._no_estimate = np.zeros(2)  # d_out of the controllers without an estimator
        self._estimating = self.name == "de-ccm"
        self._adaptive = self.name == "ad-ccm"
        self._res = self._step.res
        self.estimator: DisturbanceEstimator | None = None
        self.estimator_dt: float | None = None
        if self.name == "de-ccm":
            self.estimator_dt = self.settings.estimator.sample_time
        self.theta = np.zeros(0)
        self._control_dt = float("nan")
        self._delay = 0  # predictor: D control periods (set at reset)
        self._predicting = False
        self._pbuf = np.zeros(P_RING)
        #: the input delay this controller models (s; 0: it predicts nothing)
        self.modelled_delay_s = 0.0
        #: the motor lag time constant this controller models (s; 0: none)
        self.modelled_motor_tau_s = 0.0

    # -- reference tabulation ------------------------------------------------------------
    def _tabulate(self, start: int) -> None:
        """Tables of the reference from sample ``start`` on: the present rows (``_now_x``,
        ``_now_u``, returned in the ControlOutput) and the rows the law uses (``_tab_*``,
        tau ahead with a predictor, else the same arrays)."""
        k = np.arange(start, start + _CHUNK)
        t = self._t0 + k * self._control_dt
        x_ref, u_ref = self.reference.sample(t)
        self._now_x = np.array(x_ref, dtype=float)
        self._now_u = np.array(u_ref, dtype=float)
        self._now_x.setflags(write=False)
        self._now_u.setflags(write=False)
        if self._delay:
            t = self._t0 + (k + self._delay) * self._control_dt
            x_ref, u_ref = self.reference.sample(t)
            self._tab_x = np.array(x_ref, dtype=float)
            self._tab_u = np.array(u_ref, dtype=float)
            self._tab_x.setflags(write=False)
            self._tab_u.setflags(write=False)
        else:
            self._tab_x, self._tab_u = self._now_x, self._now_u
        # d_hat(x*): the learned disturbance the reference already accounts for (cancel law)
        self._tab_dref = (np.zeros((_CHUNK, 2)) if self.learned_model is None
                          else np.ascontiguousarray(self.learned_model(self._tab_x), dtype=float))
        self._tab_dref.setflags(write=False)
        if (self.settings.reference_derivative == "trajectory"
                and getattr(self.reference, "sample_xdot", None) is not None):
            xdot = self.reference.sample_xdot(t)
        else:
            xdot = self.plant.xdot(self._tab_x, self._tab_u, self._tab_dref)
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
        self._inv_dt = 1.0 / self._control_dt
        s = self.settings
        self._delay = (delay_samples(float(s.assumed_delay), self._control_dt)
                       if s.predictor == "model" else 0)
        self.modelled_delay_s = self._delay * self._control_dt
        self._predicting = bool(self._delay) or (s.predictor == "model"
                                                 and s.assumed_motor_tau > 0)
        lag = s.assumed_motor_tau if s.predictor == "model" else 0.0
        self.modelled_motor_tau_s = float(lag)
        self._pbuf = make_predictor_buffer(self._delay, self._control_dt,
                                           self.plant.hover_input(), lag, s.lag_shaping_time)
        per_step = samples_per_step(self._control_dt)
        self._tabulate(0)
        self.solver.reset()
        self.geodesic_us = array("d")
        self._end_of_hold = array("d")  # per sample (the kernel's end-of-hold value)
        self._predicted = array("d")  # per sample, the predicted state (6), predictor only
        self._adaptive_terms = array("d")  # per sample, Ad-CCM's Phi(x) theta_hat (2)
        est_state = np.zeros(STATE_SIZE)  # unused by the controllers without an estimator
        warm_two_back = self.settings.geodesic_warm_start == "closer"
        if self.name == "de-ccm":
            self.estimator = DisturbanceEstimator(self.settings.estimator, control_dt,
                                                  self.plant)
            self.estimator.reset(np.asarray(x0, dtype=float))
            # the step kernel advances the estimator's own state (inputs checked there)
            est_state = self.estimator.kernel_state
            est = self.settings.estimator
            self._step.configure(self.solver, self.rate, self.estimator, est.initial_eeb,
                                 est.eeb, warm_two_back, self._delay, per_step, lag > 0)
        else:
            self._step.configure(self.solver, self.rate, warm_two_back=warm_two_back,
                                 delay=self._delay, per_step=per_step, lag=lag > 0)
        if self.name == "ad-ccm":
            p = 1 if self.settings.regressor == "true" else 9
            self.theta = np.zeros(p)
        sv = self.solver
        self._step_state = (sv.coef, sv.factor, sv.work, sv.out, sv.istate, est_state,
                            self._step.fbuf, self._step.ibuf)

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        k = int((t - self._t0) * self._inv_dt + 0.5)
        i = k - self._tab_start
        if i < 0 or i >= _CHUNK:
            self._tabulate(k)
            i = 0
        if not (type(x) is _ndarray and x.dtype is _F64 and x.flags.c_contiguous):
            x = _ascontiguousarray(x, dtype=float)  # non-finite x: the geodesic check raises
        d_hat_x = self._zeros2 if self.learned_model is None else self._learned(x)
        u = _empty(2)
        if self._estimating:
            d_est = d_out = _empty(2)
        else:
            d_est, d_out = d_hat_x, self._no_estimate
        x_ref = self._tab_x[i]
        code = control_step_kernel(x, x_ref, self._tab_u[i], self._tab_xdot[i], d_hat_x,
                                   self._tab_dref[i], k,
                                   *self._step_state, u, d_out, self._pbuf)
        if code < 0:
            self._pad_failed_sample()
            self._raise_step_error(code, t, x, x_ref, d_hat_x)
        energy, eeb, geodesic_us, end_of_hold = self._res.tolist()
        self.geodesic_us.append(geodesic_us)
        self._end_of_hold.append(end_of_hold)
        if self._predicting:
            x_law = self._pbuf[P_X:P_X + 6].copy()
            self._predicted.extend(x_law)
        else:
            x_law = x
        self._last_endpoints = (x_ref, x_law)
        converged, saturated, satisfied = STEP_FLAGS[code]
        if self._adaptive:
            u, saturated = self._adapt(x_law, u, saturated)
        # x_ref, u_ref are rows of read-only tables; d_est is fresh or the learned value;
        # the reference returned is the present one (the law's is tau ahead with a predictor)
        return ControlOutput(u, self._now_x[i], self._now_u[i], energy, d_est, d_hat_x, eeb,
                             converged, satisfied, saturated)

    def _pad_failed_sample(self) -> None:
        """The per-sample records of a sample whose step failed (nan), so that they stay
        aligned with the flight's samples when a supervisor keeps flying after the failure."""
        self._end_of_hold.append(math.nan)
        if self._predicting:
            self._predicted.extend((math.nan,) * 6)
        if self._adaptive:
            self._adaptive_terms.extend((math.nan, math.nan))

    def applied_input(self, u: np.ndarray) -> None:
        """The input u (2,) N the plant receives over the control period after the latest
        :meth:`command` when another controller's command flies instead (a runtime-assurance
        supervisor's recovery, :mod:`decm_mj.controllers.supervisor`): the estimator is fed
        it at the next sample, and the next end-of-hold check holds it. ValueError with a
        predictor (its ring and motor model hold the commands)."""
        if self._predicting:
            raise ValueError("applied_input: not supported with predictor feedback")
        f = self._step.fbuf
        f[F_U_PREV] = f[F_U_LAST] = float(u[0])
        f[F_U_PREV + 1] = f[F_U_LAST + 1] = float(u[1])

    def _adapt(self, x: np.ndarray, u: np.ndarray, saturated: bool) -> tuple[np.ndarray, bool]:
        """Ad-CCM: u - Phi(x) theta_hat (clipped to U), and the adaptation step
        theta' = Gamma Phi^T B^T M(x) gamma_s(1) (forward Euler over the control period)."""
        phi = ad_ccm_regressor(self.settings.regressor, x)
        adaptive = phi @ self.theta
        self._adaptive_terms.extend(adaptive)
        u = u - adaptive
        self.theta = self.theta + self._control_dt * self.settings.adaptation_gain * (
            phi.T @ (self._B.T @ self._step.Mgs1))
        if self.settings.enforce_input_set:
            u, saturated = clip_to_box(u, self._u_min, self._u_max)
        if self._delay:  # the ring holds what the plant will get: the final command in U
            slot = P_RING + 2 * ((int(self._step.ibuf[I_PRED_HEAD]) - 1) % self._delay)
            self._pbuf[slot:slot + 2] = np.clip(u, self._u_min, self._u_max)
        return u, saturated

    def _raise_step_error(self, code: int, t: float, x: np.ndarray, x_ref: np.ndarray,
                          d_hat: np.ndarray) -> None:
        """Raise the error a negative step-kernel code stands for, naming the values."""
        if code == STEP_BAD_ENDPOINT:
            if self._predicting and np.all(np.isfinite(x)):
                raise ControllerFailure(
                    f"the predicted state {self._pbuf[P_X:P_X + 6]} is not finite "
                    f"(x = {x}, t = {t:.4f})")
            self.solver.solve(x_ref, x)  # raises GeodesicInputError naming the bad values
        if code == STEP_BAD_ESTIMATOR_INPUT:
            raise ValueError(f"estimator inputs must be finite: x = {x}, d_hat = {d_hat} "
                             f"(t = {t:.4f})")
        raise ControllerFailure(
            f"metric W is not positive definite at x = {x} or x* = {x_ref} (t = {t:.4f})")

    @property
    def law_delay_samples(self) -> int:
        """D: the law's input computed at sample k acts at sample k + D (the predictor's
        control periods; 0 without a predictor)."""
        return int(self._delay)

    def certificate_samples(self, per_sample: dict, t0: float, control_dt: float) -> dict:
        """This controller's per-sample inputs of the flight's certificate
        (:mod:`decm_mj.simulation.certificate`), for the K samples of ``per_sample`` (the
        flight's ``RunStatistics.per_sample()``; t0 and control_dt in s):
        ``end_of_hold_excess`` (K,) max(0, phi0 + phi1^T (u_held - u*)) at each sample for
        the command held since the previous one (nan at the first); ``reference_defect``
        (K,) the M-weighted unmatched defect of the reference the law used
        (:func:`~decm_mj.controllers.certificate_inputs.weighted_unmatched_defect`, tau ahead
        with a predictor); with a predictor also ``energy_true`` (K,) E(x*(t_k), x_k) of the
        true state against the present reference and ``prediction_error`` (K,) the M-norm at
        x_{k+D} of x_pred(k) - x_{k+D} (nan for the last D samples); for Ad-CCM ``d_check``
        (K, 2) d_hat(x) + Phi(x) theta_hat, the disturbance its input accounts for."""
        x = np.asarray(per_sample["x"], dtype=float)
        n = len(x)
        t = t0 + np.arange(n) * control_dt
        out: dict = {}
        eoh = np.full(n, np.nan)
        m = min(n, len(self._end_of_hold))
        eoh[:m] = self._end_of_hold[:m]
        out["end_of_hold_excess"] = np.maximum(eoh, 0.0)
        defects = self.shared_defects or SharedDefects()  # the batch's, or this flight's own
        out["reference_defect"] = defects.defect(self.metric, self.plant, self.reference, t0,
                                                 control_dt, n, self._delay, self.learned_model)
        if self._predicting:
            x_ref_now = np.asarray(self.reference.sample(t)[0], dtype=float)
            out["energy_true"] = true_energies(self.metric, x_ref_now, x,
                                               self.settings.geodesic_degree,
                                               self.settings.geodesic_nodes)
            predicted = np.full((n, 6), np.nan)
            q = min(n, len(self._predicted) // 6)
            predicted[:q] = np.frombuffer(self._predicted, dtype=float)[: 6 * q].reshape(q, 6)
            error = np.full(n, np.nan)
            D = self._delay
            if n > D:
                error[: n - D] = metric_norms(self.metric, x[D:], predicted[: n - D] - x[D:])
            out["prediction_error"] = error
        if self._adaptive:
            terms = np.full((n, 2), np.nan)
            q = min(n, len(self._adaptive_terms) // 2)
            terms[:q] = np.frombuffer(self._adaptive_terms, dtype=float)[: 2 * q].reshape(q, 2)
            out["d_check"] = np.asarray(per_sample["d_check"], dtype=float) + terms
        return out

    @property
    def last_geodesic(self) -> np.ndarray:
        """Samples (9, 6) of the current geodesic at s = 0 (x*), 1/8, ..., 1 (x).

        Evaluated with a precomputed basis: gamma = (x* + x)/2 + (x - x*)/2 t
        + sum_k a_k (T_k(t) - T_{k mod 2}(t)), t = 2 s - 1 (see
        :mod:`decm_mj.geodesic.discretization`).
        """
        x_star, x = self._last_endpoints
        g = self._curve_basis @ self.solver.coef
        # = 0.5 * (x_star + x) + np.outer(self._curve_t, 0.5 * (x - x_star)) + g, bitwise
        add_curve_line(x_star, x, self._curve_t, g)
        return g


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
