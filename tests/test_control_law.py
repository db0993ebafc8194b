"""The min-norm law of eq:qp-robust: equality when active, zero when inactive, optimality."""

import numpy as np
import pytest

from decm_mj.controllers.law import clip_to_box, min_norm_correction, min_norm_law, rre_terms
from decm_mj.dynamics.model import PlanarQuadrotor


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(7)


def test_active_constraint_holds_with_equality(rng):
    for _ in range(200):
        phi0 = rng.uniform(0.01, 10.0)
        phi1 = rng.normal(size=2)
        k = min_norm_correction(phi0, phi1)
        assert phi0 + phi1 @ k == pytest.approx(0.0, abs=1e-12 * max(1.0, phi0))


def test_inactive_constraint_gives_zero_correction(rng):
    for _ in range(100):
        k = min_norm_correction(-rng.uniform(0.0, 10.0), rng.normal(size=2))
        assert np.all(k == 0.0)


def test_correction_is_the_minimum_norm_feasible_point(rng):
    """Any other feasible k (on the constraint line) has a larger norm."""
    for _ in range(100):
        phi0, phi1 = rng.uniform(0.1, 5.0), rng.normal(size=2)
        k = min_norm_correction(phi0, phi1)
        perp = np.array([-phi1[1], phi1[0]])
        for s in rng.normal(size=5):
            other = k + s * perp  # also satisfies phi0 + phi1.k = 0
            assert np.linalg.norm(other) >= np.linalg.norm(k) - 1e-12


def test_rre_terms_match_the_paper_formula(rng):
    plant = PlanarQuadrotor()
    B = plant.B_const.copy()
    for _ in range(50):
        Mgs1, Mgs0 = rng.normal(size=6), rng.normal(size=6)
        x, xs = rng.normal(size=6), rng.normal(size=6)
        u_ref, d_check, d_hat_xs = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        eeb, rate, energy = 0.1, 0.8, abs(rng.normal())
        xdot_ref = plant.xdot(xs, u_ref, d_hat_xs)
        phi0, phi1 = rre_terms(Mgs1, Mgs0, plant.f(x), B, u_ref, d_check, xdot_ref, eeb,
                               rate, energy)
        expected_phi1 = B.T @ Mgs1
        expected_phi0 = (Mgs1 @ plant.xdot(x, u_ref, d_check)
                         + np.linalg.norm(expected_phi1) * eeb
                         - Mgs0 @ plant.xdot(xs, u_ref, d_hat_xs) + rate * energy)
        np.testing.assert_allclose(phi1, expected_phi1, rtol=1e-14, atol=1e-14)
        assert phi0 == pytest.approx(expected_phi0, rel=1e-12, abs=1e-12)


def test_clipping_reports_saturation_and_condition():
    u, clipped = clip_to_box(np.array([-1.0, 3.0]), np.zeros(2), np.full(2, 7.0))
    assert clipped and np.array_equal(u, [0.0, 3.0])
    u, clipped = clip_to_box(np.array([1.0, 3.0]), np.zeros(2), np.full(2, 7.0))
    assert not clipped and np.array_equal(u, [1.0, 3.0])
    # a large correction that U cannot deliver: the condition is then reported violated
    u, saturated, satisfied = min_norm_law(100.0, np.array([1.0, 0.0]), np.array([2.0, 2.0]),
                                           np.zeros(2), np.full(2, 7.0))
    assert saturated and not satisfied
    u, saturated, satisfied = min_norm_law(0.5, np.array([1.0, 0.0]), np.array([2.0, 2.0]),
                                           np.zeros(2), np.full(2, 7.0))
    assert not saturated and satisfied and u[0] == pytest.approx(1.5)
