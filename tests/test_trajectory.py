"""The Hermite-Simpson trajectory: exact polynomial reproduction, derivatives, holding,
energy integral, file round trip, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from decm_mj.planning.trajectory import Trajectory
from decm_mj.types import Reference

RNG = np.random.default_rng(7)


def _cubic_reference(t_knots: np.ndarray):
    """A random cubic state polynomial and quadratic input polynomial over the whole span:
    the piecewise Hermite cubic / Lagrange quadratic must reproduce them exactly."""
    cx = RNG.normal(size=(4, 6))  # x(t) = sum_j cx[j] t^j
    cu = RNG.normal(size=(3, 2))

    def x(t):
        t = np.asarray(t)[:, None]
        return cx[0] + cx[1] * t + cx[2] * t**2 + cx[3] * t**3

    def xdot(t):
        t = np.asarray(t)[:, None]
        return cx[1] + 2 * cx[2] * t + 3 * cx[3] * t**2

    def u(t):
        t = np.asarray(t)[:, None]
        return cu[0] + cu[1] * t + cu[2] * t**2

    mids = 0.5 * (t_knots[:-1] + t_knots[1:])
    traj = Trajectory(t=t_knots, x=x(t_knots), u=u(t_knots), xdot=xdot(t_knots),
                      u_mid=u(mids))
    return traj, x, xdot, u, cu


@pytest.fixture
def nonuniform_knots():
    return np.concatenate([[0.0], np.cumsum(RNG.uniform(0.05, 0.4, size=12))])


def test_reproduces_cubic_states_and_quadratic_inputs_exactly(nonuniform_knots):
    traj, x, _, u, _ = _cubic_reference(nonuniform_knots)
    t = RNG.uniform(traj.t0, traj.t_final, size=500)
    xs, us = traj.sample(t)
    np.testing.assert_allclose(xs, x(t), rtol=0, atol=1e-11)
    np.testing.assert_allclose(us, u(t), rtol=0, atol=1e-11)


def test_not_linear_interpolation(nonuniform_knots):
    traj, x, _, _, _ = _cubic_reference(nonuniform_knots)
    mids = 0.5 * (traj.t[:-1] + traj.t[1:])
    linear = 0.5 * (traj.x[:-1] + traj.x[1:])
    xs, _ = traj.sample(mids)
    # a random cubic bends between knots: the sample differs from the chord midpoint ...
    assert np.max(np.abs(xs - linear)) > 1e-3
    # ... and equals the Hermite-Simpson midpoint formula (and the true cubic)
    np.testing.assert_allclose(xs, traj.x_mid, atol=1e-12)
    np.testing.assert_allclose(xs, x(mids), atol=1e-11)


def test_knots_are_interpolated(nonuniform_knots):
    traj, _, _, _, _ = _cubic_reference(nonuniform_knots)
    xs, us = traj.sample(traj.t)
    np.testing.assert_allclose(xs, traj.x, atol=1e-12)
    np.testing.assert_allclose(us, traj.u, atol=1e-12)


def test_sample_xdot_matches_analytic_and_finite_differences(nonuniform_knots):
    traj, _, xdot, _, _ = _cubic_reference(nonuniform_knots)
    t = RNG.uniform(traj.t0 + 1e-3, traj.t_final - 1e-3, size=200)
    np.testing.assert_allclose(traj.sample_xdot(t), xdot(t), atol=1e-10)
    h = 1e-6
    fd = (traj.sample(t + h)[0] - traj.sample(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(traj.sample_xdot(t), fd, atol=1e-6)


def test_slope_continuous_at_knots_for_piecewise_data():
    """Independent data per knot (not one global polynomial): still C1 at the knots."""
    t = np.linspace(0.0, 2.0, 6)
    traj = Trajectory(t=t, x=RNG.normal(size=(6, 6)), u=RNG.normal(size=(6, 2)),
                      xdot=RNG.normal(size=(6, 6)), u_mid=RNG.normal(size=(5, 2)))
    eps = 1e-7
    inner = t[1:-1]
    left = traj.sample_xdot(inner - eps)
    right = traj.sample_xdot(inner + eps)
    np.testing.assert_allclose(left, right, atol=1e-4)
    np.testing.assert_allclose(right, traj.xdot[1:-1], atol=1e-4)


def test_holds_first_and_last_values_outside_the_span(nonuniform_knots):
    traj, _, _, _, _ = _cubic_reference(nonuniform_knots)
    xs, us = traj.sample(np.array([traj.t_final + 0.5, traj.t_final + 100.0, -1.0]))
    np.testing.assert_array_equal(xs[0], traj.x[-1])
    np.testing.assert_array_equal(xs[1], traj.x[-1])
    np.testing.assert_array_equal(us[1], traj.u[-1])
    np.testing.assert_array_equal(xs[2], traj.x[0])
    np.testing.assert_array_equal(traj.sample_xdot(np.array([traj.t_final + 1.0])), 0.0)


def test_shapes_and_reference_protocol(nonuniform_knots):
    traj, _, _, _, _ = _cubic_reference(nonuniform_knots)
    assert isinstance(traj, Reference)
    x, u = traj.sample(0.3)
    assert x.shape == (6,) and u.shape == (2,)
    x, u = traj.sample(np.linspace(0, 1, 7))
    assert x.shape == (7, 6) and u.shape == (7, 2)


def test_input_energy_is_the_exact_integral():
    t = np.linspace(0.0, 3.0, 7)
    traj, _, _, _, cu = _cubic_reference(t)
    # int_0^3 ||cu0 + cu1 t + cu2 t^2||^2 dt, analytically via the polynomial's square
    total = 0.0
    for i in range(2):
        sq = np.polynomial.polynomial.polymul(cu[:, i], cu[:, i])
        anti = np.polynomial.polynomial.polyint(sq)
        total += np.polynomial.polynomial.polyval(3.0, anti)
    assert traj.input_energy() == pytest.approx(total, rel=1e-12)


def test_dense_grid_includes_final_time(nonuniform_knots):
    traj, _, _, _, _ = _cubic_reference(nonuniform_knots)
    t, x, u = traj.dense(1e-3)
    assert t[0] == traj.t0 and t[-1] == pytest.approx(traj.t_final, abs=1e-12)
    assert np.all(np.diff(t) <= 1e-3 + 1e-12) and np.all(np.diff(t) > 0)
    assert x.shape == (t.size, 6) and u.shape == (t.size, 2)


def test_save_load_round_trip(tmp_path, nonuniform_knots):
    traj, _, _, _, _ = _cubic_reference(nonuniform_knots)
    path = traj.save(tmp_path / "traj.npz")
    back = Trajectory.load(path)
    for name, arr in traj.arrays().items():
        np.testing.assert_array_equal(getattr(back, name), arr)
    t = np.linspace(-1, traj.t_final + 1, 101)
    np.testing.assert_array_equal(back.sample(t)[0], traj.sample(t)[0])


def test_load_rejects_other_files(tmp_path):
    np.savez(tmp_path / "other.npz", t=np.arange(3.0))
    with pytest.raises(ValueError, match="not a Hermite-Simpson trajectory"):
        Trajectory.load(tmp_path / "other.npz")


def test_bad_input_is_named():
    t = np.array([0.0, 1.0, 1.0])
    ok = {"x": np.zeros((3, 6)), "u": np.zeros((3, 2)), "xdot": np.zeros((3, 6)),
          "u_mid": np.zeros((2, 2))}
    with pytest.raises(ValueError, match="strictly increasing"):
        Trajectory(t=t, **ok)
    with pytest.raises(ValueError, match="u_mid has shape"):
        Trajectory(t=np.array([0.0, 1.0, 2.0]), **{**ok, "u_mid": np.zeros((3, 2))})
    with pytest.raises(ValueError, match="non-finite"):
        Trajectory(t=np.array([0.0, 1.0, 2.0]), **{**ok, "x": np.full((3, 6), np.nan)})
    good = Trajectory(t=np.array([0.0, 1.0, 2.0]), **ok)
    with pytest.raises(ValueError, match="NaN"):
        good.sample(np.array([0.5, np.nan]))
    with pytest.raises(ValueError, match="positive"):
        good.dense(0.0)


def test_arrays_are_read_only(nonuniform_knots):
    traj, _, _, _, _ = _cubic_reference(nonuniform_knots)
    with pytest.raises(ValueError):
        traj.x[0, 0] = 1.0
