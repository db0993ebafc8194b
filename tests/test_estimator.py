"""Tests of the piecewise-constant disturbance estimator and its low-pass filter.

The plant trajectories are exact (analytic) or integrated with a fine RK4, and the expected
values are the law's closed forms derived in decm_mj/estimation/estimator.py.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation.estimator import (
    STATE_SIZE,
    DisturbanceEstimator,
    EstimatorSettings,
    EstimatorSettingsError,
    estimator_kernel_reset,
    estimator_kernel_step,
    filter_step_response,
    make_estimator_constants,
    samples_per_update,
)

MODEL = PlanarQuadrotor()
MASS = MODEL.params.mass
HOVER = MODEL.hover_input()
X_REST = np.array([5.0, 5.0, 0.0, 0.0, 0.0, 0.0])


def drive(est: DisturbanceEstimator, xs: np.ndarray, us: np.ndarray,
          d_hats: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run the estimator over samples xs (K, 6); us[k] (2,) is the input commanded on
    [t_k, t_{k+1}). Returns d_check, d_raw (K, 2)."""
    est.reset(xs[0])
    K = xs.shape[0]
    dc, dr = np.empty((K, 2)), np.empty((K, 2))
    for k in range(K):
        dh = None if d_hats is None else d_hats[k]
        dc[k], dr[k] = est.step(xs[k], None if k == 0 else us[k - 1], dh)
    return dc, dr


def vertical_constant_force(d: float, t: np.ndarray) -> np.ndarray:
    """Exact motion from X_REST under hover thrust plus d (N) on each rotor: level, vertical."""
    acc = 2.0 * d / MASS
    x = np.repeat(X_REST[None], t.size, axis=0)
    x[:, 1] += 0.5 * acc * t ** 2
    x[:, 4] = acc * t
    return x


# ----------------------------------------------------------------------------------------
# the law's exact fixed point
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("a, Ts, h", [(10.0, 0.002, 0.0002), (10.0, 0.005, 0.00025),
                                      (30.0, 0.001, 0.0001)])
def test_constant_vertical_force_gives_exp_minus_aT_after_first_sample(a, Ts, h):
    d = 0.7
    settings = EstimatorSettings(a=a, sample_time=Ts)
    est = DisturbanceEstimator(settings, control_dt=h)
    N = est.samples_per_update
    t = np.arange(12 * N) * h
    xs = vertical_constant_force(d, t)
    _, d_raw = drive(est, xs, np.repeat(HOVER[None], t.size, 0))
    assert np.all(d_raw[:N] == 0.0)                   # sigma_hat(0) = 0 on [0, T)
    expected = math.exp(-a * Ts) * d
    assert np.max(np.abs(d_raw[N:] - expected)) < 1e-9
    assert abs(settings.fixed_point_factor - math.exp(-a * Ts)) < 1e-15


def test_unequal_constant_force_at_compensated_hover_is_exact():
    # the commanded input u = hover - d holds the plant exactly at rest under d; the
    # estimator sees x' = f + B(u_cmd + d) with x constant
    d = np.array([0.4, -0.25])
    est = DisturbanceEstimator(control_dt=0.0002)
    t = np.arange(200) * 0.0002
    xs = np.repeat(X_REST[None], t.size, 0)
    _, d_raw = drive(est, xs, np.repeat((HOVER - d)[None], t.size, 0))
    N = est.samples_per_update
    assert np.max(np.abs(d_raw[N:] - math.exp(-10 * 0.002) * d)) < 1e-9
    assert np.max(np.abs(d_raw[N:] - d)) > 0.019 * np.abs(d).max()  # 2 % low, not d


def test_no_disturbance_at_hover_stays_zero_with_and_without_filter():
    t = np.arange(5000) * 0.0002                      # 1 s
    xs = np.repeat(X_REST[None], t.size, 0)
    us = np.repeat(HOVER[None], t.size, 0)
    for kf in (None, 30.0):
        est = DisturbanceEstimator(EstimatorSettings(filter_kf=kf), control_dt=0.0002)
        d_check, d_raw = drive(est, xs, us)
        assert np.max(np.abs(d_raw)) < 1e-9
        assert np.max(np.abs(d_check)) < 1e-9


def test_prediction_error_starts_from_reset_state():
    est = DisturbanceEstimator()
    x0 = X_REST.copy()
    est.reset(x0)
    x_meas = x0 + np.array([0, 0, 0, 0, 0.01, 0])
    est.step(x_meas, None)
    error = x0 - x_meas
    np.testing.assert_array_equal(est.prediction_error, error)
    # the piecewise-constant law's defining property: held over the next period T, the
    # estimate drives the prediction error x~' = -a x~ + sigma from x~(0) to zero at T
    a, T = 10.0, 0.002
    at_T = math.exp(-a * T) * error + (1.0 - math.exp(-a * T)) / a * est.sigma_hat
    np.testing.assert_allclose(at_T, 0.0, atol=1e-15)
    assert np.all(np.sign(est.sigma_hat[error != 0]) == -np.sign(error[error != 0]))


# ----------------------------------------------------------------------------------------
# low-pass filter
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kf", [30.0, 200.0])
def test_filter_step_response_matches_continuous_at_sample_times(kf):
    # at rest without disturbance d0 = 0; a constant learned value d_hat = -1 makes the
    # filter input d0 - d_hat a unit step from t = 0
    est = DisturbanceEstimator(EstimatorSettings(filter_kf=kf), control_dt=0.0002)
    t = np.arange(3000) * 0.0002
    xs = np.repeat(X_REST[None], t.size, 0)
    d_hat = np.full((t.size, 2), -1.0)
    d_check, _ = drive(est, xs, np.repeat(HOVER[None], t.size, 0), d_hat)
    response = d_check - d_hat
    expected = 1.0 - np.exp(-kf * t)
    assert np.max(np.abs(response - expected[:, None])) < 1e-12
    np.testing.assert_allclose(filter_step_response(kf, t), expected, atol=1e-15)


def test_filter_of_raw_estimate_is_delayed_first_order_response():
    d = np.array([0.5, 0.2])
    kf = 30.0
    est = DisturbanceEstimator(EstimatorSettings(filter_kf=kf), control_dt=0.0002)
    t = np.arange(2000) * 0.0002
    xs = np.repeat(X_REST[None], t.size, 0)
    d_check, d_raw = drive(est, xs, np.repeat((HOVER - d)[None], t.size, 0))
    T = 0.002
    N = est.samples_per_update
    expected = np.zeros((t.size, 2))
    expected[N:] = math.exp(-10 * T) * d[None] * (1.0 - np.exp(-kf * (t[N:] - T)))[:, None]
    assert np.max(np.abs(d_check - expected)) < 1e-12
    assert np.max(np.abs(d_raw[N:] - math.exp(-10 * T) * d)) < 1e-12


# ----------------------------------------------------------------------------------------
# slowly varying force and the sampled-data error
# ----------------------------------------------------------------------------------------
def test_slowly_varying_vertical_force_matches_continuous_time_law():
    a, T, h = 10.0, 0.002, 0.0002
    d0, amp, w = 0.3, 0.5, 2 * math.pi * 1.0          # N, N, rad/s
    t = np.arange(int(2.0 / h)) * h
    # exact motion under hover thrust + d(t) on each rotor (level, vertical)
    x = np.repeat(X_REST[None], t.size, 0)
    x[:, 4] = 2.0 / MASS * (d0 * t + amp * (1 - np.cos(w * t)) / w)
    x[:, 1] += 2.0 / MASS * (0.5 * d0 * t ** 2 + amp * (t - np.sin(w * t) / w) / w)
    est = DisturbanceEstimator(EstimatorSettings(a=a, sample_time=T), control_dt=h)
    _, d_raw = drive(est, x, np.repeat(HOVER[None], t.size, 0))
    N = est.samples_per_update
    idx = np.arange(N, t.size, N)                     # update samples t = iT, i >= 1
    t1 = t[idx]
    t0 = t1 - T

    def F(tau):                                        # antiderivative of e^{a tau} sin(w tau)
        return np.exp(a * (tau - t1)) * (a * np.sin(w * tau) - w * np.cos(w * tau)) / (
            a * a + w * w)

    weighted = d0 * (-math.expm1(-a * T)) / a + amp * (F(t1) - F(t0))
    closed_form = a / math.expm1(a * T) * weighted    # continuous-time sigma, in N per rotor
    err = np.abs(d_raw[idx] - closed_form[:, None]).max()
    # first-order-hold error of the state: per step <= a h^3/4 max|g'|, g = 2 d / m
    bound = a / math.expm1(a * T) * N * amp * w * a * h ** 3 / 4
    assert err <= bound
    # the estimate lags d by at most (1 - e^{-aT}) |d| + T max|d'|
    d_true = d0 + amp * np.sin(w * t1)
    lag = np.abs(d_raw[idx, 0] - d_true)
    assert np.all(lag <= -math.expm1(-a * T) * np.abs(d_true) + T * amp * w + 1e-12)
    # and is held between updates
    assert np.all(d_raw[idx[0]:idx[0] + N] == d_raw[idx[0]])


def _rk4_flight(x0, us, h, substeps):
    """Integrate x' = f + B u (d = 0) with u held per control step; returns samples."""
    xs = np.empty((us.shape[0] + 1, 6))
    xs[0] = x0
    x = x0.copy()
    dt = h / substeps
    for k, u in enumerate(us):
        for _ in range(substeps):
            k1 = MODEL.xdot(x, u)
            k2 = MODEL.xdot(x + 0.5 * dt * k1, u)
            k3 = MODEL.xdot(x + 0.5 * dt * k2, u)
            k4 = MODEL.xdot(x + dt * k3, u)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[k + 1] = x
    return xs


def test_zero_disturbance_maneuver_error_is_bounded_by_drift_variation():
    # rolling and climbing without disturbance: the only estimate is the sampled-data error,
    # a weighted mean (weights summing to e^{-aT}) of f(x_k) - mean of f over each step
    h, T, a = 0.0002, 0.002, 10.0
    K = 600
    t = np.arange(K) * h
    us = HOVER[None] + np.stack([0.4 + 0.3 * np.sin(2 * np.pi * 3 * t),
                                 0.4 - 0.3 * np.sin(2 * np.pi * 3 * t)], axis=-1)
    x0 = np.array([5.0, 5.0, 0.2, 0.5, -0.3, 0.5])
    xs = _rk4_flight(x0, us, h, 20)
    est = DisturbanceEstimator(EstimatorSettings(a=a, sample_time=T), control_dt=h)
    _, d_raw = drive(est, xs[:K], us)
    B = MODEL.B_const
    f_k = MODEL.f(xs[:K - 1])
    f_mean = (xs[1:K] - xs[:K - 1]) / h - us[:K - 1] @ B.T
    e = np.abs(f_k - f_mean)                           # (K-1, 6)
    N = est.samples_per_update
    Bp = np.abs(np.linalg.pinv(B))
    worst = 0.0
    for i in range(1, K // N):
        k = i * N
        sigma_bound = math.exp(-a * T) * e[k - N:k].max(axis=0)
        bound = Bp @ sigma_bound
        assert np.all(np.abs(d_raw[k]) <= bound * (1 + 1e-6) + 1e-10)
        worst = max(worst, np.abs(d_raw[k]).max() / bound.max())
    assert worst > 0.3                                 # the bound is not vacuous
    assert np.abs(d_raw).max() > 1e-5                  # the maneuver does excite the error


# ----------------------------------------------------------------------------------------
# schedule, settings, functional form
# ----------------------------------------------------------------------------------------
def test_eeb_schedule_is_bd_on_first_sample_period_then_configured():
    s = EstimatorSettings(eeb=0.1)
    est = DisturbanceEstimator(s, control_dt=0.0002)
    est.reset(X_REST)
    eebs = []
    for k in range(25):
        est.step(X_REST, None if k == 0 else HOVER)
        eebs.append(est.eeb)
    N = est.samples_per_update
    assert eebs[:N] == [s.initial_eeb] * N
    assert eebs[N:] == [0.1] * (25 - N)
    assert s.initial_eeb == pytest.approx(2.5 * math.sqrt(2), rel=1e-15)
    assert s.eeb_at(0.0) == s.initial_eeb and s.eeb_at(0.0019999) == s.initial_eeb
    assert s.eeb_at(0.002) == 0.1
    assert est.time == pytest.approx(24 * 0.0002)


@pytest.mark.parametrize("kwargs, fragment", [
    ({"a": 0.0}, "0.0"), ({"a": -3.0}, "-3.0"), ({"a": float("nan")}, "nan"),
    ({"sample_time": 0.0}, "0.0"), ({"sample_time": -0.002}, "-0.002"),
    ({"filter_kf": 0.0}, "k_f"), ({"filter_kf": -30.0}, "-30.0"),
    ({"eeb": -0.1}, "-0.1"), ({"a": "ten"}, "ten"),
])
def test_bad_settings_raise_naming_the_value(kwargs, fragment):
    with pytest.raises(EstimatorSettingsError) as info:
        EstimatorSettings(**kwargs)
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)


def test_sample_time_must_be_whole_multiple_of_control_dt():
    assert samples_per_update(0.002, 0.0002) == 10
    assert samples_per_update(0.005, 0.0002) == 25
    with pytest.raises(ValueError, match=r"0\.0003"):
        DisturbanceEstimator(EstimatorSettings(sample_time=0.002), control_dt=0.0003)
    with pytest.raises(ValueError, match=r"0\.004"):
        DisturbanceEstimator(EstimatorSettings(sample_time=0.002), control_dt=0.004)


def test_bad_step_inputs():
    est = DisturbanceEstimator()
    with pytest.raises(RuntimeError, match="reset"):
        est.step(X_REST, None)
    est.reset(X_REST)
    with pytest.raises(ValueError, match=r"\(6,\)"):
        est.step(np.zeros(5), None)
    est.step(X_REST, None)
    with pytest.raises(ValueError, match="u_cmd"):
        est.step(X_REST, None)
    with pytest.raises(ValueError, match="finite"):
        est.step(X_REST, np.array([np.nan, 1.0]))


def test_given_drift_equals_model_drift():
    t = np.arange(60) * 0.0002
    xs = vertical_constant_force(0.5, t)
    xs[:, 3] = 0.3                                     # some v_x so that f is non-trivial
    a, b = DisturbanceEstimator(), DisturbanceEstimator()
    a.reset(xs[0])
    b.reset(xs[0])
    for k in range(t.size):
        u = None if k == 0 else HOVER
        ra = a.step(xs[k], u)
        rb = b.step(xs[k], u, f_x=MODEL.f(xs[k]))
        np.testing.assert_array_equal(ra[1], rb[1])


@numba.njit(cache=False)
def _run_kernel(state, consts, B, B_pinv, xs, fxs, u, out):
    d_check = np.empty(2)
    d_raw = np.empty(2)
    d_hat = np.zeros(2)
    estimator_kernel_reset(state, xs[0])
    for k in range(xs.shape[0]):
        estimator_kernel_step(state, consts, B, B_pinv, xs[k], fxs[k], u, d_hat, d_check, d_raw)
        out[k, 0] = d_raw[0]
        out[k, 1] = d_raw[1]


def test_kernel_is_callable_from_numba_and_matches_class():
    t = np.arange(50) * 0.0002
    xs = vertical_constant_force(0.6, t)
    est = DisturbanceEstimator()
    _, d_raw = drive(est, xs, np.repeat(HOVER[None], t.size, 0))
    out = np.empty((t.size, 2))
    B = np.ascontiguousarray(MODEL.B_const)
    _run_kernel(np.zeros(STATE_SIZE), make_estimator_constants(EstimatorSettings(), 0.0002), B,
                np.linalg.pinv(B), xs, MODEL.f(xs), HOVER.copy(), out)
    np.testing.assert_array_equal(out, d_raw)


def test_numba_drift_equals_model_drift():
    from decm_mj.estimation.estimator import planar_drift_kernel

    rng = np.random.default_rng(1)
    out = np.empty(6)
    for x in rng.normal(size=(50, 6)) * 2:
        planar_drift_kernel(x, MODEL.params.gravity, out)
        np.testing.assert_allclose(out, MODEL.f(x), rtol=1e-14, atol=1e-14)


def test_non_finite_input_leaves_state_unchanged():
    est = DisturbanceEstimator()
    est.reset(X_REST)
    est.step(X_REST, None)
    before = est.state_array
    bad = X_REST.copy()
    bad[4] = np.inf
    with pytest.raises(ValueError, match="inf"):
        est.step(bad, HOVER)
    with pytest.raises(ValueError, match="nan"):
        est.step(X_REST, HOVER, d_hat=np.array([0.0, np.nan]))
    np.testing.assert_array_equal(est.state_array, before)
