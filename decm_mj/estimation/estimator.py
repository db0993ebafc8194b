"""Piecewise-constant disturbance estimator with an optional low-pass filter (paper II-D, III-B).

The estimator of eq:state-predictor, eq:estimation_law, eq:dcheck-hsigma-relation and
eq:check-d-filter-defn, sampled by the control loop:

* state predictor  ``x_hat' = f(x) + B u + sigma_hat - a x_tilde``,  ``x_tilde = x_hat - x``,
  ``x_hat(0) = x0``;
* update law  ``sigma_hat(t) = sigma_hat(iT)`` on ``[iT, (i+1)T)``,
  ``sigma_hat(iT) = -a / (e^{aT} - 1) x_tilde(iT)``;
* raw estimate  ``d0 = B^+ sigma_hat`` (N);
* filtered estimate  ``d_check = d_hat(x) + C(s)[d0 - d_hat(x)]``, ``C(s) = k_f / (s + k_f) I``
  (``k_f = None``: no filter, C = I, so ``d_check = d0``).

Timing
------
The control loop calls :meth:`DisturbanceEstimator.step` once per control sample
``t_k = k h`` (``h = control_dt``) with the measured state ``x_k``, the input ``u_{k-1}``
it *commanded* over ``[t_{k-1}, t_k)`` (the run contract, docs/run-contract.md: the
commanded input ``u_cmd``, not the delayed one the plant receives) and the learned value
``d_hat(x_k)`` (a controller with predictor feedback feeds the input the plant applied
instead, :mod:`decm_mj.controllers.predictor`). ``T = T_s`` is an
integer multiple ``N h``; sigma_hat is updated at the samples ``k = 0, N, 2N, ...``.

Exact propagation over one control step
---------------------------------------
Over ``[t_k, t_{k+1})`` the forcing ``c_k = f(x_k) + B u_k + sigma_hat`` is held constant
and the measured state is interpolated linearly between the two samples (its derivative is
``(x_{k+1} - x_k) / h``, known once ``x_{k+1}`` arrives). Then
``x_tilde' = -a x_tilde + c_k - (x_{k+1} - x_k)/h`` has a constant forcing term, and its exact
solution is ::

    x_tilde_{k+1} = e^{-a h} x_tilde_k + (1 - e^{-a h}) / a * (c_k - (x_{k+1} - x_k) / h).

Why the law's fixed point is ``e^{-aT} d``: for the true plant
``x' = f(x) + B(u + d)`` the drift cancels in ``x_tilde' = -a x_tilde + sigma_hat - B d``.
Over one sample period, ``x_tilde((i+1)T) = e^{-aT} x_tilde(iT) + (1 - e^{-aT})/a sigma_hat(iT)
- int_{iT}^{(i+1)T} e^{-a((i+1)T - tau)} B d(tau) dtau``, and the law's gain makes the first two
terms cancel exactly, so ::

    sigma_hat((i+1)T) = a / (e^{aT} - 1) int_{iT}^{(i+1)T} e^{-a((i+1)T - tau)} B d(tau) dtau,

a weighted mean of ``B d`` over the last period whose weights sum to
``a/(e^{aT} - 1) (1 - e^{-aT})/a = e^{-aT}``. For a constant d this is ``e^{-aT} B d`` and
``d0 = B^+ B e^{-aT} d = e^{-aT} d`` (B has full column rank): 2 % low at ``aT = 0.02``.
The discrete recursion above reproduces the same cancellation exactly (the geometric sum over
the N steps of a period is ``(1 - e^{-aT})/a``), so the fixed point is exact whenever the
drift is constant and the state moves linearly over each control step (for example a vehicle
at rest, or moving vertically under a constant force). Otherwise the difference between
``f(x_k)`` and the mean of ``f(x(t))`` over the step appears as a small estimated
"disturbance" of at most ``e^{-aT} (h/2) max |df/dt|`` per channel (before ``B^+``).

The low-pass filter is discretized exactly with its input ``e_k = d0_k - d_hat(x_k)`` held
over each control step: ``z_{k+1} = e^{-k_f h} z_k + (1 - e^{-k_f h}) e_k``, output
``d_check_k = d_hat(x_k) + z_k``, ``z_0 = 0``; its step response is ``1 - e^{-k_f t}`` at the
sample times.

EEB schedule (Lemma 3): ``b_d`` on the first sample period ``[0, T)``, the configured EEB
afterwards (default :data:`DEFAULT_EEB` = 0.1 N, the paper's empirical value).

Hot path: :func:`estimator_kernel_step` is a numba kernel working on a small float state
array (layout below) so that a numba controller can call it directly;
:func:`planar_estimator_step` adds the planar quadrotor's drift f(x). The class wraps them
and exposes the arrays a compiled caller needs (:attr:`DisturbanceEstimator.kernel_state`,
:attr:`~DisturbanceEstimator.kernel_constants`, :attr:`~DisturbanceEstimator.B_pinv`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation import DEFAULT_EEB
from decm_mj.params import (
    DEFAULT_TIME_STEPS,
    INPUT_DIM,
    STATE_DIM,
    DisturbanceBounds,
    whole_multiple,
)

# ----------------------------------------------------------------------------------------
# state-array layout of the functional form
# ----------------------------------------------------------------------------------------
#: first indices of the blocks of the estimator state array (float64, length STATE_SIZE)
X_TILDE_AT = 0        # prediction error x_hat - x at the last sample (6)
SIGMA_AT = 6          # sigma_hat currently held (6, units of x')
X_PREV_AT = 12        # state at the last sample (6, x0 after reset)
F_PREV_AT = 18        # f(x) at the last sample (6)
FILTER_AT = 24        # low-pass filter state z (2, N)
FILTER_INPUT_AT = 26  # filter input e = d0 - d_hat held since the last sample (2, N)
D_RAW_AT = 28         # raw estimate d0 = B^+ sigma_hat (2, N)
COUNT = 30            # number of samples processed since reset
STATE_SIZE = 31
#: the same blocks as slices
X_TILDE = slice(X_TILDE_AT, X_TILDE_AT + 6)
SIGMA = slice(SIGMA_AT, SIGMA_AT + 6)
X_PREV = slice(X_PREV_AT, X_PREV_AT + 6)
F_PREV = slice(F_PREV_AT, F_PREV_AT + 6)
FILTER = slice(FILTER_AT, FILTER_AT + 2)
FILTER_INPUT = slice(FILTER_INPUT_AT, FILTER_INPUT_AT + 2)
D_RAW = slice(D_RAW_AT, D_RAW_AT + 2)

#: indices of the constants array (:func:`make_estimator_constants`): e^{-a h}, the step
#: gain (1 - e^{-a h}) / a (s), 1 / h (1/s), the law gain -a / (e^{aT} - 1) (1/s), the
#: samples per update N, the filter decay e^{-k_f h} and 1.0 if there is a filter (else 0)
(CONST_EXP_AH, CONST_GAIN_AH, CONST_INV_H, CONST_LAW_GAIN, CONST_PER_UPDATE,
 CONST_FILTER_DECAY, CONST_HAS_FILTER) = range(7)
CONST_SIZE = 7


class EstimatorSettingsError(ValueError):
    """Invalid estimator settings (names the bad value)."""


def _finite_positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise EstimatorSettingsError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise EstimatorSettingsError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _finite_nonnegative(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise EstimatorSettingsError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise EstimatorSettingsError(
            f"{name} must be a non-negative finite number, got {value!r}")
    return v


@dataclass(frozen=True)
class EstimatorSettings:
    """Settings of the disturbance estimator.

    a: predictor gain a of eq:state-predictor (1/s), > 0;
    sample_time: estimation sampling time T = T_s (s), > 0;
    filter_kf: bandwidth k_f of C(s) = k_f/(s + k_f) (rad/s), > 0, or None for no filter;
    eeb: estimation error bound used after the first sample period (N), >= 0;
    initial_eeb: bound on the first sample period [0, T) (N), b_d by default.
    """

    a: float = 10.0
    sample_time: float = DEFAULT_TIME_STEPS.estimator_dt
    filter_kf: float | None = None
    eeb: float = DEFAULT_EEB
    initial_eeb: float = DisturbanceBounds().bound

    def __post_init__(self) -> None:
        _finite_positive("estimator gain a", self.a)
        _finite_positive("estimator sample time T_s", self.sample_time)
        if self.filter_kf is not None:
            _finite_positive("filter bandwidth k_f", self.filter_kf)
        _finite_nonnegative("EEB", self.eeb)
        _finite_nonnegative("initial EEB", self.initial_eeb)

    @property
    def law_gain(self) -> float:
        """-a / (e^{aT} - 1) of eq:estimation_law (1/s)."""
        return -self.a / math.expm1(self.a * self.sample_time)

    @property
    def fixed_point_factor(self) -> float:
        """e^{-aT}: the raw estimate of a constant d converges to this times d."""
        return math.exp(-self.a * self.sample_time)

    def eeb_at(self, t: float) -> float:
        """The EEB schedule at time t (s) since reset: initial_eeb on [0, T), eeb after (N)."""
        return self.initial_eeb if t < self.sample_time * (1.0 - 1e-9) else self.eeb


def samples_per_update(sample_time: float, control_dt: float) -> int:
    """N = T_s / control_dt as an integer; EstimatorSettingsError if not a whole multiple."""
    _finite_positive("control_dt", control_dt)
    _finite_positive("estimator sample time T_s", sample_time)
    try:
        return whole_multiple("estimator sample time T_s", sample_time, "control_dt",
                              control_dt)
    except ValueError as exc:
        raise EstimatorSettingsError(f"{exc} (ratio {sample_time / control_dt:.6g})") from None


def make_estimator_constants(settings: EstimatorSettings, control_dt: float) -> np.ndarray:
    """The constants array (CONST_SIZE,) of the kernel for these settings and control step."""
    n = samples_per_update(settings.sample_time, control_dt)
    a, h = settings.a, float(control_dt)
    c = np.zeros(CONST_SIZE)
    c[CONST_EXP_AH] = math.exp(-a * h)
    c[CONST_GAIN_AH] = -math.expm1(-a * h) / a
    c[CONST_INV_H] = 1.0 / h
    c[CONST_LAW_GAIN] = settings.law_gain
    c[CONST_PER_UPDATE] = n
    if settings.filter_kf is not None:
        c[CONST_FILTER_DECAY] = math.exp(-settings.filter_kf * h)
        c[CONST_HAS_FILTER] = 1.0
    return c


@numba.njit(cache=True)
def estimator_kernel_reset(state: np.ndarray, x0: np.ndarray) -> None:
    """Reset a state array (STATE_SIZE,) to x_hat(0) = x0 (6,). Numba kernel."""
    for i in range(state.shape[0]):
        state[i] = 0.0
    for i in range(6):
        state[X_PREV_AT + i] = x0[i]


@numba.njit(cache=True)
def estimator_kernel_step(state: np.ndarray, consts: np.ndarray, B: np.ndarray,
                          B_pinv: np.ndarray, x: np.ndarray, fx: np.ndarray, u_prev: np.ndarray,
                          d_hat: np.ndarray, d_check_out: np.ndarray,
                          d_raw_out: np.ndarray) -> bool:
    """One control sample of the estimator, in place. Numba kernel.

    state (STATE_SIZE,), consts (CONST_SIZE,) from :func:`make_estimator_constants`,
    B (6, 2), B_pinv (2, 6); x (6,) measured state, fx (6,) = f(x), u_prev (2,) the input
    commanded over the step that just ended (N, ignored on the first sample after reset),
    d_hat (2,) learned value d_hat(x) (N). Writes d_check_out (2,) and d_raw_out (2,) (N).
    Returns False (and changes nothing) if an input is not finite.
    """
    for i in range(6):
        if not (math.isfinite(x[i]) and math.isfinite(fx[i])):
            return False
    for j in range(2):
        if not (math.isfinite(u_prev[j]) and math.isfinite(d_hat[j])):
            return False
    count = state[COUNT]
    if count == 0.0:
        # first sample: x_tilde(0) = x_hat(0) - x(0)
        for i in range(6):
            state[X_TILDE_AT + i] = state[X_PREV_AT + i] - x[i]
    else:
        e_ah = consts[CONST_EXP_AH]
        g_ah = consts[CONST_GAIN_AH]
        inv_h = consts[CONST_INV_H]
        for i in range(6):
            c = (state[F_PREV_AT + i] + B[i, 0] * u_prev[0] + B[i, 1] * u_prev[1]
                 + state[SIGMA_AT + i])
            slope = (x[i] - state[X_PREV_AT + i]) * inv_h
            state[X_TILDE_AT + i] = e_ah * state[X_TILDE_AT + i] + g_ah * (c - slope)
        if consts[CONST_HAS_FILTER] != 0.0:
            decay = consts[CONST_FILTER_DECAY]
            for j in range(2):
                state[FILTER_AT + j] = (decay * state[FILTER_AT + j]
                                        + (1.0 - decay) * state[FILTER_INPUT_AT + j])
    per_update = consts[CONST_PER_UPDATE]
    if count - per_update * math.floor(count / per_update) == 0.0:
        gain = consts[CONST_LAW_GAIN]
        for i in range(6):
            state[SIGMA_AT + i] = gain * state[X_TILDE_AT + i]
        for j in range(2):
            s = 0.0
            for i in range(6):
                s += B_pinv[j, i] * state[SIGMA_AT + i]
            state[D_RAW_AT + j] = s
    for j in range(2):
        d_raw = state[D_RAW_AT + j]
        d_raw_out[j] = d_raw
        if consts[CONST_HAS_FILTER] != 0.0:
            state[FILTER_INPUT_AT + j] = d_raw - d_hat[j]
            d_check_out[j] = d_hat[j] + state[FILTER_AT + j]
        else:
            state[FILTER_INPUT_AT + j] = 0.0
            d_check_out[j] = d_raw
    for i in range(6):
        state[X_PREV_AT + i] = x[i]
        state[F_PREV_AT + i] = fx[i]
    state[COUNT] = count + 1.0
    return True


@numba.njit(cache=True)
def planar_drift_kernel(x: np.ndarray, gravity: float, out: np.ndarray) -> None:
    """f(x) (6,) of the planar quadrotor (same formula as PlanarQuadrotor.f). Numba kernel."""
    c = math.cos(x[2])
    s = math.sin(x[2])
    out[0] = x[3] * c - x[4] * s
    out[1] = x[3] * s + x[4] * c
    out[2] = x[5]
    out[3] = x[4] * x[5] - gravity * s
    out[4] = -x[3] * x[5] - gravity * c
    out[5] = 0.0


@numba.njit(cache=True)
def planar_estimator_step(state, consts, B, B_pinv, x, u_prev, d_hat, d_check_out, d_raw_out,
                          gravity, fx_work) -> bool:
    """One control sample of the estimator for the planar quadrotor, in place. Numba kernel.

    :func:`estimator_kernel_step` with f(x) from :func:`planar_drift_kernel`: the same
    arguments except fx, replaced by gravity (m/s^2) and the scratch fx_work (6,), which
    holds f(x) on return. state (STATE_SIZE,), consts (CONST_SIZE,), B (6, 2), B_pinv (2, 6),
    x (6,), u_prev (2,) N, d_hat (2,) N; writes d_check_out (2,) and d_raw_out (2,) (N).
    Returns False (the state unchanged) if an input is not finite.
    """
    planar_drift_kernel(x, gravity, fx_work)
    return estimator_kernel_step(state, consts, B, B_pinv, x, fx_work, u_prev, d_hat,
                                 d_check_out, d_raw_out)


def _shaped(name: str, value, size: int) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {v.shape}")
    return v


def _vector(name: str, value, size: int) -> np.ndarray:
    v = _shaped(name, value, size)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


class DisturbanceEstimator:
    """Stateful wrapper of the estimator kernel, driven by the control loop.

    settings: :class:`EstimatorSettings`; control_dt: the control sample time h (s), T_s must
    be a whole multiple of it; model: supplies f(x) and the constant B (default
    :class:`PlanarQuadrotor`). Call :meth:`reset` before a run, then :meth:`step` once per
    control sample.
    """

    def __init__(self, settings: EstimatorSettings | None = None,
                 control_dt: float = DEFAULT_TIME_STEPS.control_dt,
                 model: PlanarQuadrotor | None = None) -> None:
        self.settings = settings or EstimatorSettings()
        self.control_dt = float(control_dt)
        self.model = model or PlanarQuadrotor()
        self.samples_per_update = samples_per_update(self.settings.sample_time, control_dt)
        self._consts = make_estimator_constants(self.settings, control_dt)
        self._B = np.ascontiguousarray(self.model.B_const, dtype=float)
        self._B_pinv = np.ascontiguousarray(np.linalg.pinv(self._B))
        self._state = np.zeros(STATE_SIZE)
        self._d_check = np.zeros(INPUT_DIM)
        self._d_raw = np.zeros(INPUT_DIM)
        self._zeros2 = np.zeros(INPUT_DIM)
        self._fx_work = np.zeros(STATE_DIM)
        # f(x) in numba for the analytic model itself (not for subclasses that change f)
        self._fast_drift = type(self.model) is PlanarQuadrotor
        self._gravity = float(self.model.params.gravity)
        self._reset_done = False

    def __repr__(self) -> str:
        return f"DisturbanceEstimator({self.settings}, control_dt={self.control_dt})"

    @property
    def B_pinv(self) -> np.ndarray:
        """B^+ (2, 6), the pseudo-inverse of the constant input matrix B (6, 2): maps a
        vector in units of x' to N. A copy (the kernels' B_pinv argument)."""
        return self._B_pinv.copy()

    @property
    def kernel_constants(self) -> np.ndarray:
        """The kernel constants (CONST_SIZE,) float64 of these settings and control_dt
        (layout CONST_*, see :func:`make_estimator_constants`; mixed units: 1/s, s and
        counts). A read-only view, the consts argument of :func:`estimator_kernel_step`."""
        view = self._consts.view()
        view.setflags(write=False)
        return view

    @property
    def kernel_state(self) -> np.ndarray:
        """The live kernel state array (STATE_SIZE,) float64 (layout X_TILDE_AT ... COUNT:
        x_tilde and sigma_hat in units of x', states, the filter state and raw estimate in
        N, the sample count). Not a copy: a compiled caller passes it as the state argument
        of :func:`planar_estimator_step` to advance this estimator; only the kernels should
        write it. :attr:`state_array` gives a copy."""
        return self._state

    def reset(self, x0: np.ndarray) -> None:
        """Start a run: x_hat(0) = x0 (6,), sigma_hat = 0, filter state 0, time 0."""
        estimator_kernel_reset(self._state, _vector("x0", x0, STATE_DIM))
        self._d_check[:] = 0.0
        self._d_raw[:] = 0.0
        self._reset_done = True

    @property
    def sample_index(self) -> int:
        """Number of samples processed since reset (the next step is sample k = this)."""
        return int(self._state[COUNT])

    @property
    def time(self) -> float:
        """Time of the last processed sample (s); -control_dt before the first."""
        return (self.sample_index - 1) * self.control_dt

    @property
    def eeb(self) -> float:
        """EEB for the estimate of the last processed sample: initial_eeb before the first
        update after t = T_s, the configured eeb afterwards (N)."""
        k = self.sample_index - 1
        s = self.settings
        return s.initial_eeb if k < self.samples_per_update else s.eeb

    @property
    def prediction_error(self) -> np.ndarray:
        """x_tilde = x_hat - x at the last sample (6,)."""
        return self._state[X_TILDE].copy()

    @property
    def sigma_hat(self) -> np.ndarray:
        """sigma_hat currently held (6,), units of x'."""
        return self._state[SIGMA].copy()

    @property
    def state_array(self) -> np.ndarray:
        """A copy of the kernel state array (STATE_SIZE,)."""
        return self._state.copy()

    def step(self, x: np.ndarray, u_cmd: np.ndarray | None, d_hat: np.ndarray | None = None,
             f_x: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Process one control sample; returns (d_check, d_raw), each (2,) in N.

        x: measured state (6,); u_cmd: the input (2,) commanded over the control step that
        just ended (None allowed only on the first sample after reset); d_hat: learned value
        d_hat(x) (2,) (default zeros); f_x: f(x) (6,) if the caller already has it.
        The returned arrays are fresh copies. ValueError for wrong shapes or non-finite
        values (the estimator state is then unchanged).
        """
        if not self._reset_done:
            raise RuntimeError("DisturbanceEstimator.step called before reset(x0)")
        x = _shaped("state x", x, STATE_DIM)
        if u_cmd is None:
            if self._state[COUNT] != 0.0:
                raise ValueError("u_cmd is required after the first sample since reset")
            u = self._zeros2
        else:
            u = _shaped("commanded input u_cmd", u_cmd, INPUT_DIM)
        dh = self._zeros2 if d_hat is None else _shaped("learned value d_hat", d_hat, INPUT_DIM)
        if f_x is None and self._fast_drift:
            ok = planar_estimator_step(self._state, self._consts, self._B, self._B_pinv, x, u, dh,
                              self._d_check, self._d_raw, self._gravity, self._fx_work)
            fx = self._fx_work
        else:
            fx = self.model.f(x) if f_x is None else _shaped("f(x)", f_x, STATE_DIM)
            ok = estimator_kernel_step(self._state, self._consts, self._B, self._B_pinv, x, fx,
                                       u, dh, self._d_check, self._d_raw)
        if not ok:
            raise ValueError(
                f"estimator inputs must be finite: x = {x}, u_cmd = {u}, d_hat = {dh}, "
                f"f(x) = {fx}")
        return self._d_check.copy(), self._d_raw.copy()


def filter_step_response(filter_kf: float, t: np.ndarray) -> np.ndarray:
    """Continuous step response 1 - e^{-k_f t} of k_f/(s + k_f) at times t (s), same shape."""
    kf = _finite_positive("filter bandwidth k_f", filter_kf)
    return -np.expm1(-kf * np.asarray(t, dtype=float))


__all__ = [
    "CONST_EXP_AH", "CONST_FILTER_DECAY", "CONST_GAIN_AH", "CONST_HAS_FILTER", "CONST_INV_H",
    "CONST_LAW_GAIN", "CONST_PER_UPDATE", "CONST_SIZE", "COUNT", "DEFAULT_EEB", "D_RAW",
    "D_RAW_AT", "FILTER", "FILTER_AT", "FILTER_INPUT", "FILTER_INPUT_AT", "F_PREV",
    "F_PREV_AT", "SIGMA", "SIGMA_AT", "STATE_SIZE", "X_PREV", "X_PREV_AT", "X_TILDE",
    "X_TILDE_AT", "DisturbanceEstimator", "EstimatorSettings", "EstimatorSettingsError",
    "estimator_kernel_reset", "estimator_kernel_step", "filter_step_response",
    "make_estimator_constants", "planar_drift_kernel", "planar_estimator_step",
    "samples_per_update",
]
