"""Closed-loop checks of the contraction controllers in MuJoCo (geodesic solver and energy
decay requirements).

The reference is exactly feasible for the nominal model (integrated under a smooth input),
so with zero disturbance the CCM energy condition must make E decay at least as fast as
E(0) exp(-2 lambda t), up to the sampled-data error of a 0.2 ms law.
"""

import numpy as np
import pytest

from decm_mj.controllers.contraction import (
    ContractionSettings,
    ad_ccm_regressor,
    make_controller,
)
from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.planning.reference import climb_and_turn_reference
from decm_mj.simulation.loop import simulate

OFFSET = np.array([0.5, -0.4, 0.0, 0.0, 0.0, 0.0])  # 0.64 m start offset


@pytest.fixture(scope="module")
def reference():
    return climb_and_turn_reference(duration=6.0)


def _fly(metric, reference, kind, disturbance=None, duration=6.0, **kw):
    ctrl = make_controller(kind, metric, reference, **kw)
    x0 = reference.sample(np.array([reference.t0]))[0][0] + OFFSET
    ro = simulate(ctrl, reference=reference, x0=x0, disturbance=disturbance,
                  duration=duration, estimator_dt=ctrl.estimator_dt)
    return ctrl, ro


@pytest.fixture(scope="module")
def ccm_run(metric, reference):
    return _fly(metric, reference, "ccm")


def test_ccm_energy_decays_at_the_contraction_rate_without_disturbance(ccm_run):
    _, ro = ccm_run
    s = ro.summary
    assert s["status"] == "ok"
    assert s["geodesic_failures"] == 0
    # energy_bound_ratio_max of the run contract (docs/run-contract.md: relative floor,
    # unsaturated converged samples) <= 1.05
    assert s["energy_bound_ratio_max"] <= 1.05
    assert s["energy_initial"] > 0.5  # the offset is real


def test_ccm_tracking_error_decays(ccm_run):
    _, ro = ccm_run
    err = np.linalg.norm(ro.x[:, :2] - ro.x_ref[:, :2], axis=1)
    assert err[0] == pytest.approx(np.linalg.norm(OFFSET[:2]), rel=1e-6)
    late = err[ro.t > ro.t[-1] - 1.0]
    assert late.max() < 0.05 * err[0]
    # monotone-ish decay of the energy: every second, the energy drops by e^{-2 lambda}
    for t in (1.0, 2.0, 3.0):
        i = np.searchsorted(ro.t, t)
        assert ro.energy[i] <= ro.energy[0] * (np.exp(-2 * 0.8 * t) + 1e-4) * 1.05


def test_de_ccm_estimates_the_paper_disturbance_within_the_eeb(metric, reference):
    """Along a flight with the paper's d(x), |d_est - d_true| <= 0.1 after the first
    sample (T_s = 2 ms, no filter), and DE-CCM keeps the energy bound."""
    _, ro = _fly(metric, reference, "de-ccm", disturbance=PaperDisturbance(-1.0))
    s = ro.summary
    assert s["status"] == "ok"
    after = ro.t >= 2e-3 + 1e-9
    err = np.abs(ro.d_est[after] - ro.d_true[after]).max()
    assert err <= 0.1
    assert s["eeb_violations"] == 0
    assert s["energy_bound_ratio_max"] <= 1.05


def test_rccm_uses_the_disturbance_bound_and_zero_estimate(metric, reference):
    ctrl, ro = _fly(metric, reference, "rccm", disturbance=PaperDisturbance(-1.0),
                    duration=1.0)
    assert np.all(ro.eeb == pytest.approx(ctrl.settings.rccm_eeb))
    assert np.all(ro.d_est == 0.0)


def test_ad_ccm_true_regressor_learns_the_disturbance_parameter(metric):
    """With the true regressor Phi = [1;1] rho (v_x^2 + v_z^2), d = Phi theta with
    theta = sign / 2 = -0.5. Task 1's plan crosses the high-intensity region around (5, 5),
    a persistently exciting flight: from theta_hat(0) = 0 and the planned start, theta_hat
    must end within 0.1 of the true value (measured: -0.482 with the default Gamma = 1,
    -0.427 with Gamma = 100)."""
    from decm_mj.planning.cache import cached_plan

    reference = cached_plan("task1")[0].trajectory
    ctrl = make_controller("ad-ccm", metric, reference)
    x0 = reference.sample(np.array([reference.t0]))[0][0]
    ro = simulate(ctrl, reference=reference, x0=x0, disturbance=PaperDisturbance(-1.0),
                  duration=reference.t_final - reference.t0)
    assert ro.summary["status"] == "ok"
    assert abs(float(ctrl.theta[0]) - (-0.5)) < 0.1
    x = np.array([5.0, 5.0, 0.0, 1.0, 0.5, 0.0])
    np.testing.assert_allclose(ad_ccm_regressor("true", x) @ np.array([-0.5]),
                               PaperDisturbance(-1.0).batch(x), rtol=1e-14)


def test_the_default_adaptation_gain_is_defined_once():
    from decm_mj.cli import build_parser
    from decm_mj.controllers import DEFAULT_ADAPTATION_GAIN
    from decm_mj.experiments.settings import RunSettings

    args = build_parser().parse_args(["run", "--out", "x"])
    assert DEFAULT_ADAPTATION_GAIN == 1.0  # the sweep of docs/findings.md
    assert (ContractionSettings().adaptation_gain == RunSettings().adaptation_gain
            == args.adaptation_gain == DEFAULT_ADAPTATION_GAIN)


def test_bad_controller_settings_are_named():
    with pytest.raises(ValueError, match="'pid'"):
        ContractionSettings(kind="pid")
    with pytest.raises(ValueError, match="-1"):
        ContractionSettings(rate=-1.0)
    with pytest.raises(ValueError, match="regressor"):
        ContractionSettings(regressor="cubic")


def test_last_geodesic_samples_are_the_solver_curve(metric, reference):
    """The controller calls the geodesic kernel directly; its curve samples and energy are
    those of a GeodesicSolver solving the same endpoints."""
    from decm_mj.geodesic.discretization import chebyshev_coefficients, evaluate_curve
    from decm_mj.geodesic.solver import GeodesicSolver

    ctrl = make_controller("ccm", metric, reference)
    x_star = reference.sample(np.array([0.0]))[0][0]
    x = x_star + OFFSET
    ctrl.reset(reference.t0, x, 2e-4)
    out = ctrl.command(0.0, x)
    s = np.linspace(0, 1, 9)
    expected = evaluate_curve(chebyshev_coefficients(x_star, x, ctrl.solver.coef), s)[0]
    np.testing.assert_allclose(ctrl.last_geodesic, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl.last_geodesic[[0, -1]], [x_star, x], atol=1e-12)
    reference_solver = GeodesicSolver(metric)
    assert reference_solver.solve(x_star, x)
    assert out.energy == pytest.approx(reference_solver.energy, rel=1e-12)


def test_non_finite_state_is_a_clear_error(metric, reference):
    ctrl = make_controller("de-ccm", metric, reference)
    x = reference.sample(np.array([0.0]))[0][0]
    ctrl.reset(reference.t0, x, 2e-4)
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="nan"):
        ctrl.command(0.0, bad)
