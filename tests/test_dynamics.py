"""The analytic model: f, B, df/dx (central finite differences), xdot, hover equilibrium."""

from __future__ import annotations

import numpy as np
import pytest

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_SET, QuadrotorParams, input_set

MODEL = PlanarQuadrotor()
P = MODEL.params


def random_states(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(STATE_SET.lo, STATE_SET.hi, (n, 6))


def test_f_matches_the_paper_equations_at_a_hand_state():
    phi, vx, vz, w = 0.4, 1.2, -0.7, 0.3
    x = np.array([1.0, 2.0, phi, vx, vz, w])
    c, s, g = np.cos(phi), np.sin(phi), P.gravity
    expected = [vx * c - vz * s, vx * s + vz * c, w, vz * w - g * s, -vx * w - g * c, 0.0]
    np.testing.assert_allclose(MODEL.f(x), expected, rtol=0, atol=1e-15)


def test_B_maps_thrusts_to_vertical_and_roll_accelerations():
    B = MODEL.B(np.zeros(6))
    expected = np.zeros((6, 2))
    expected[4] = 1.0 / P.mass
    expected[5] = [P.arm / P.inertia, -P.arm / P.inertia]
    np.testing.assert_array_equal(B, expected)
    # u1 (rotor at body +x) increases phidot, u2 decreases it
    assert B[5, 0] > 0 > B[5, 1]


def test_f_and_B_are_batched_over_leading_dimensions():
    x = random_states(24, 1).reshape(2, 3, 4, 6)
    assert MODEL.f(x).shape == (2, 3, 4, 6)
    assert MODEL.B(x).shape == (2, 3, 4, 6, 2)
    np.testing.assert_array_equal(MODEL.f(x)[1, 2, 3], MODEL.f(x[1, 2, 3]))


def test_dfdx_matches_central_finite_differences_at_1000_states():
    x = random_states(1000, 2)
    h = 1e-6
    fd = np.empty((1000, 6, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        fd[:, :, j] = (MODEL.f(x + e) - MODEL.f(x - e)) / (2 * h)
    err = np.abs(MODEL.dfdx(x) - fd).max()
    assert err < 1e-6, err


def test_xdot_is_f_plus_B_times_input_plus_disturbance():
    rng = np.random.default_rng(3)
    x = random_states(50, 3)
    box = input_set()
    u = rng.uniform(box.lo, box.hi, (50, 2))
    d = rng.normal(size=(50, 2))
    expected = MODEL.f(x) + np.einsum("nij,nj->ni", MODEL.B(x), u + d)
    np.testing.assert_allclose(MODEL.xdot(x, u, d), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(MODEL.xdot(x, u), MODEL.f(x) + u @ MODEL.B_const.T, atol=1e-12)


def test_hover_input_is_an_equilibrium_of_the_level_vehicle_at_rest():
    x = np.array([4.0, 5.0, 0, 0, 0, 0])
    np.testing.assert_allclose(MODEL.xdot(x, MODEL.hover_input()), 0.0, atol=1e-14)


def test_scaled_parameters_change_B_accordingly():
    model = PlanarQuadrotor(QuadrotorParams().scaled(mass=2.0, inertia=3.0, arm=0.5))
    assert model.B_const[4, 0] == pytest.approx(1.0 / (2.0 * P.mass))
    assert model.B_const[5, 0] == pytest.approx(0.5 * P.arm / (3.0 * P.inertia))


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 7))])
def test_wrong_state_shape_is_a_value_error(bad):
    with pytest.raises(ValueError, match="shape"):
        MODEL.f(bad)
