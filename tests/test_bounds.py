"""Tests of the bound calculator (Lemmas 3-5, Theorem 1's conditions) against analytic values."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from decm_mj.ccm.metric import Metric, check_positive_definite
from decm_mj.commands.bounds import format_reference_bounds, reference_bounds
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation.bounds import (
    PAPER_PHI,
    PAPER_SAMPLE_TIME_FOR_EEB,
    BoundsError,
    alpha,
    estimation_bound_constants,
    filter_l1_norms,
    filtered_eeb,
    l1_norm_state_space,
    paper_phi_reproduction,
    raw_eeb,
    raw_eeb_after_first_sample,
    sample_time_for_eeb,
    state_grid,
)
from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.estimation.theorem import (
    check_theorem1,
    control_effort_bound,
    control_effort_gain,
    energy_rate_matrix,
    metric_bounds,
    shrink_box,
    straight_line_length,
)
from decm_mj.params import STATE_SET, DisturbanceBounds, QuadrotorParams, input_set

P = QuadrotorParams()
MODEL = PlanarQuadrotor()
UMAX = 1.5 * P.mass * P.gravity
BD = 2.5 * math.sqrt(2)
SMALL_GRID = (1, 1, 5, 5, 5, 5)


@pytest.fixture(scope="module")
def constants():
    return estimation_bound_constants(counts=SMALL_GRID)


def identity_metric(rate: float = 0.8) -> Metric:
    return Metric("poly", np.array([[0, 0, 0]]), np.eye(6)[None], rate, 1.0, 1.0)


def pd_test_metric(rate: float = 0.8) -> Metric:
    """A positive-definite, state-dependent dual metric in (phi, v_x)."""
    rng = np.random.default_rng(3)
    S = rng.normal(size=(6, 6))
    C0 = np.diag([1.0, 1.2, 0.6, 0.9, 1.1, 0.7]) + 0.05 * (S + S.T)
    R1 = rng.normal(size=(6, 6))
    C_phi2 = 0.1 * R1 @ R1.T / 6
    R2 = rng.normal(size=(6, 6))
    C_phivx = 0.04 * (R2 + R2.T)
    C_vx2 = 0.05 * np.eye(6)
    exps = np.array([[0, 0, 0], [2, 0, 0], [1, 0, 1], [0, 0, 2]])
    return Metric("poly", exps, np.stack([C0, C_phi2, C_phivx, C_vx2]), rate, 0.3, 2.0)




# ----------------------------------------------------------------------------------------
# Lemma 3
# ----------------------------------------------------------------------------------------
def test_norms_of_B_are_analytic(constants):
    assert constants.max_B_norm == pytest.approx(math.sqrt(2) * P.arm / P.inertia, rel=1e-13)
    assert constants.max_B_pinv_norm == pytest.approx(P.mass / math.sqrt(2), rel=1e-13)


def test_phi_maximum_is_the_analytic_corner_and_within_2_percent(constants):
    # maximizer: phi = -pi/3, v_x = -2, v_z = 1, phidot = pi/3, u = (0, umax)
    s, c = math.sin(-math.pi / 3), math.cos(-math.pi / 3)
    w = math.pi / 3
    xdot = np.array([
        -2 * c - 1 * s, -2 * s + 1 * c, w, 1 * w - P.gravity * s,
        2 * w - P.gravity * c + UMAX / P.mass, -P.arm / P.inertia * UMAX])
    assert constants.max_dynamics_norm == pytest.approx(np.linalg.norm(xdot), rel=1e-12)
    phi = np.linalg.norm(xdot) + BD * math.sqrt(2) * P.arm / P.inertia
    assert constants.phi == pytest.approx(phi, rel=1e-12)
    assert abs(constants.phi / PAPER_PHI - 1) < 0.02
    # a finer grid does not find more
    fine = estimation_bound_constants(counts=(1, 1, 9, 9, 9, 9), refine=False)
    assert fine.max_dynamics_norm <= constants.max_dynamics_norm * (1 + 1e-12)


def test_paper_phi_comes_from_half_newton_input_grid():
    cp = paper_phi_reproduction()
    assert round(cp.phi, 2) == PAPER_PHI
    assert cp.argmax_input == (0.0, 7.0) or cp.argmax_input == (7.0, 0.0)


def test_alpha_and_the_sample_time_for_an_eeb(constants):
    """Lemma 3's alpha(T) vanishes with the sample period and grows with it (linearly for
    small T); the raw EEB is b_d on the first period, then alpha(T) max ||B^+||; the sample
    time for an EEB inverts it and, with the paper's phi, is the paper's T_s."""
    c = constants
    T = 0.002
    values = [alpha(t, c) for t in (1e-7, 1e-6, 1e-4, 1e-3, T, 4 * T)]
    assert values[0] < 1e-4 * values[-1]
    assert all(a < b for a, b in itertools.pairwise(values))
    assert alpha(2e-6, c) / alpha(1e-6, c) == pytest.approx(2.0, rel=1e-4)  # linear near 0
    assert raw_eeb(0.0, T, c) == BD and raw_eeb(0.0019, T, c) == BD
    assert raw_eeb(T, T, c) == pytest.approx(alpha(T, c) * c.max_B_pinv_norm, rel=1e-14)
    Ts = sample_time_for_eeb(0.1, c)
    assert raw_eeb_after_first_sample(Ts, c) == pytest.approx(0.1, rel=1e-11)
    assert abs(Ts / PAPER_SAMPLE_TIME_FOR_EEB - 1) < 0.02
    # with the paper's phi the paper's T_s follows (so max ||B^+|| is included)
    from dataclasses import replace
    cp = replace(c, max_dynamics_norm=PAPER_PHI - c.bound_d * c.max_B_norm)
    assert float(f"{sample_time_for_eeb(0.1, cp):.3g}") == PAPER_SAMPLE_TIME_FOR_EEB


def test_sample_time_for_eeb_rejects_nonpositive(constants):
    with pytest.raises(BoundsError, match=r"-0\.1"):
        sample_time_for_eeb(-0.1, constants)
    with pytest.raises(BoundsError, match="0"):
        sample_time_for_eeb(0.0, constants)


# ----------------------------------------------------------------------------------------
# Lemma 4 and L1 norms
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kf", [1.0, 30.0, 200.0])
def test_filter_l1_norms_from_impulse_response(kf):
    nc, ni = filter_l1_norms(kf)
    assert nc == pytest.approx(1.0, abs=1e-9)
    assert ni == pytest.approx(2.0, abs=1e-9)


def test_l1_norm_of_oscillatory_impulse_response():
    # impulse response e^{-t} sin t; int_0^inf e^{-t}|sin t| dt = coth(pi/2)/2
    A = np.array([[-1.0, 1.0], [-1.0, -1.0]])
    value = l1_norm_state_space(A, [0.0, 1.0], [1.0, 0.0], 0.0)
    assert value == pytest.approx(0.5 / math.tanh(math.pi / 2), rel=1e-9)
    with pytest.raises(BoundsError, match="stable"):
        l1_norm_state_space([[0.5]], [1.0], [1.0], 0.0)


def test_filtered_eeb_lemma4_with_corrected_norm(constants):
    c, T, kf, dt = constants, 0.002, 30.0, 0.4
    psi2 = BD * (1 - math.exp(-kf * T))
    assert filtered_eeb(0.0, T, c, kf, dt) == pytest.approx(psi2 + 2 * math.sqrt(2) * dt,
                                                            rel=1e-9)
    after = psi2 + raw_eeb(T, T, c) + 2 * math.sqrt(2) * dt
    assert filtered_eeb(0.01, T, c, kf, dt) == pytest.approx(after, rel=1e-9)
    # diagonal filter with two bandwidths: k_max / k_min factors
    k1, k2 = 20.0, 40.0
    psi2 = BD * 2.0 * (1 - math.exp(-k1 * T))
    assert filtered_eeb(0.0, T, c, (k1, k2), dt) == pytest.approx(
        psi2 + 2 * math.sqrt(2) * dt, rel=1e-9)
    # no filter: Lemma 3
    assert filtered_eeb(0.01, T, c, None, dt) == raw_eeb(0.01, T, c)
    with pytest.raises(BoundsError, match="k_f"):
        filter_l1_norms(0.0)


# ----------------------------------------------------------------------------------------
# Lemma 5
# ----------------------------------------------------------------------------------------
def test_control_effort_gain_identity_metric_at_hover_is_analytic():
    lam = 0.8
    g = P.gravity
    # A + A^T at x = 0: blocks {p_z, v_z} (eigenvalues +-1) and the weighted path
    # p_x - v_x - phi - phidot with weights 1, -g, 1: lambda^2 = ((2+g^2) +- sqrt(...))/2
    q = 2 + g * g
    lam_max = math.sqrt((q + math.sqrt(q * q - 4)) / 2)
    expected = (lam_max + 2 * lam) / (math.sqrt(2) / P.mass)
    res = control_effort_gain(identity_metric(lam), states=np.zeros((1, 6)))
    assert res.gain == pytest.approx(expected, rel=1e-12)
    assert res.min_denominator == pytest.approx(math.sqrt(2) / P.mass, rel=1e-12)


def test_dual_form_equals_paper_form_with_symmetric_square_root():
    metric = pd_test_metric()
    lam = metric.rate
    check_positive_definite(metric)
    rng = np.random.default_rng(0)
    x = STATE_SET.lo + rng.random((8, 6)) * (STATE_SET.hi - STATE_SET.lo)
    Cdual = energy_rate_matrix(metric, x, lam)
    eps = 1e-6
    for k in range(x.shape[0]):
        xk = x[k]
        W = metric.W(xk)
        M = np.linalg.inv(W)
        A = MODEL.dfdx(xk)
        f = MODEL.f(xk)
        dM = (metric.M(xk + eps * f) - metric.M(xk - eps * f)) / (2 * eps)
        G = M @ A + A.T @ M + dM + 2 * lam * M          # paper's G_hat (nominal drift)
        ev, V = np.linalg.eigh(W)
        L = V @ np.diag(np.sqrt(ev)) @ V.T               # W = L L^T, L symmetric
        paper = np.linalg.eigvalsh(L.T @ G @ L)
        Lc = np.linalg.cholesky(W)
        Li = np.linalg.inv(Lc)
        ours = np.linalg.eigvalsh(Li @ Cdual[k] @ Li.T)
        np.testing.assert_allclose(ours, paper, rtol=1e-6, atol=1e-6 * np.abs(paper).max())
        sv_paper = np.linalg.svd(MODEL.B_const.T @ np.linalg.inv(L), compute_uv=False)
        sv_ours = np.linalg.svd(Li @ MODEL.B_const, compute_uv=False)
        np.testing.assert_allclose(sv_ours, sv_paper, rtol=1e-10)
        # (a Cholesky factor in the printed B^T L^{-1} would give a different, factor-
        # dependent number)
        sv_wrong = np.linalg.svd(MODEL.B_const.T @ Li, compute_uv=False)
        assert not np.allclose(sv_wrong, sv_paper, rtol=1e-3)


def test_learned_drift_uses_jacobian_of_d_hat():
    metric = pd_test_metric()
    K = np.zeros((2, 6))
    K[0, 3], K[1, 4], K[0, 2] = 0.3, -0.2, 0.5

    def d_hat(x):
        return np.asarray(x) @ K.T

    class LearnedDrift(PlanarQuadrotor):
        def f(self, x):
            return super().f(x) + (np.asarray(x) @ K.T) @ self.B_const.T

        def dfdx(self, x):
            return super().dfdx(x) + self.B_const @ K

    x = state_grid(STATE_SET, (2, 2, 3, 3, 3, 3))
    a = control_effort_gain(metric, d_hat=d_hat, states=x)
    b = control_effort_gain(metric, model=LearnedDrift(), states=x)
    n = control_effort_gain(metric, states=x)
    assert a.gain == pytest.approx(b.gain, rel=1e-7)
    assert a.learned and not b.learned
    assert abs(a.gain - n.gain) > 1e-3 * n.gain


def test_control_effort_bound_and_distance():
    assert control_effort_bound(2.0, 3.0, 0.5, 0.1) == pytest.approx(3.0 + 0.5 + 0.2)
    with pytest.raises(BoundsError, match="-1"):
        control_effort_bound(-1.0, 3.0, 0.5, 0.1)
    metric = identity_metric()
    xa, xb = np.zeros(6), np.array([2.0, -1.0, 0, 0, 0, 0])
    assert straight_line_length(metric, xa, xb) == pytest.approx(math.sqrt(5), rel=1e-14)
    assert metric_bounds(metric) == (1.0, 1.0)


# ----------------------------------------------------------------------------------------
# Theorem 1
# ----------------------------------------------------------------------------------------
def test_input_tightening_excludes_hover():
    UD = shrink_box(input_set(), BD)
    assert UD.lo[0] == pytest.approx(BD) and UD.hi[0] == pytest.approx(UMAX - BD)
    assert round(UD.lo[0], 3) == 3.536 and round(UD.hi[0], 3) == 3.616
    assert not UD.contains(np.full(2, P.hover_thrust))
    assert shrink_box(input_set(), UMAX / 2 + 1e-9) is None


def _plan(u_value, n=101, x=(2.0, 1.0)):
    t = np.linspace(0.0, 1.0, n)
    xs = np.zeros((n, 6))
    xs[:, 0], xs[:, 1] = x
    return t, xs, np.full((n, 2), u_value)


def test_theorem1_fails_at_hover_and_holds_where_it_should():
    metric = identity_metric(0.8)
    t, xs, us = _plan(P.hover_thrust)
    res = check_theorem1(t, xs, us, xs[0], metric)
    assert res.by_label("eq:u-traj-condition-for-feasibility").holds is False
    # without learning delta_u^L >= b_d + 2 EEB > U/2
    assert res.by_label("eq:ustar-bardeltauL-condition").holds is False
    assert not res.all_hold
    # a (fictitious) plan at mid-thrust with a learned model of small error satisfies both
    mid = UMAX / 2
    t, xs, us = _plan(mid)
    settings = EstimatorSettings(eeb=0.1, initial_eeb=0.1)
    zero_model = lambda x: np.zeros((len(x), 2))  # noqa: E731
    gain = control_effort_gain(metric, d_hat=zero_model, counts=(2, 2, 5, 5, 3, 5))
    ok = check_theorem1(t, xs, us, xs[0], metric, d_hat=zero_model, model_error_bound=0.1,
                        settings=settings, gain=gain)
    assert ok.by_label("eq:u-traj-condition-for-feasibility").holds is True
    assert ok.by_label("eq:ustar-bardeltauL-condition").holds is True
    assert ok.by_label("eq:xstar0-x0-condition (tube)").holds is True
    assert ok.by_label("eq:xstar0-x0-condition (as printed)").holds is False
    # an actual start 2 m away: the tube leaves X
    x0 = xs[0] + np.array([-2.0, 0, 0, 0, 0, 0])
    far = check_theorem1(t, xs, us, x0, metric, d_hat=zero_model, model_error_bound=0.1,
                         settings=settings, gain=gain)
    assert far.by_label("x(0) in X").holds is True
    assert far.by_label("eq:xstar0-x0-condition (tube)").holds is False
    with pytest.raises(BoundsError, match="model_error_bound"):
        check_theorem1(t, xs, us, xs[0], metric, d_hat=zero_model)


def test_theorem1_without_metric_leaves_effort_condition_unevaluated():
    t, xs, us = _plan(P.hover_thrust)
    res = check_theorem1(t, xs, us, xs[0])
    assert res.by_label("eq:ustar-bardeltauL-condition").holds is None
    assert "needs a metric" in res.format()


def test_reference_report_contains_the_numbers():
    r = reference_bounds(identity_metric())
    text = format_reference_bounds(r)
    assert abs(r.constants.phi / PAPER_PHI - 1) < 0.02
    assert r.filter_l1_I_minus_C == pytest.approx(2.0, abs=1e-9)
    assert "3.536, 3.616" in text and "OUTSIDE" in text
    assert r.theorem1_hover is not None and not r.theorem1_hover.all_hold
    assert DisturbanceBounds().bound == pytest.approx(BD)


def test_grid_errors():
    with pytest.raises(BoundsError, match="0"):
        state_grid(STATE_SET, (1, 1, 0, 3, 3, 3))
    with pytest.raises(BoundsError, match="one entry per axis"):
        state_grid(STATE_SET, (3, 3))
