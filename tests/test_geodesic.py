"""Pseudospectral geodesic solver: quadrature, derivatives, exact solutions, accuracy
against an independent high-order reference, warm starts, failures and bad input."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from decm_mj.ccm.metric import Metric, feature_values, load_metric
from decm_mj.geodesic import energy_kernels as ek
from decm_mj.geodesic import kernels as gk
from decm_mj.geodesic import linalg_kernels as lk
from decm_mj.geodesic.discretization import (
    Discretization,
    chebyshev_coefficients,
    clenshaw_curtis,
    evaluate_curve,
    gauss_legendre,
)
from decm_mj.geodesic.reference import (
    endpoint_gradients,
    energy_terms,
    metric_second_derivatives,
    solve_geodesic_reference,
)
from decm_mj.geodesic.solver import GeodesicInputError, GeodesicSolver, solve_geodesic
from decm_mj.params import STATE_SET

# ----------------------------------------------------------------------------- metrics


def constant_metric(seed: int = 0) -> tuple[Metric, np.ndarray]:
    """A constant W (one feature h = 1) with eigenvalues 0.01..1.27; returns (metric, W)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    W = Q @ np.diag(np.geomspace(0.01, 1.27, 6)) @ Q.T
    return Metric("trig", np.zeros((1, 3), dtype=int), W[None], 0.8, 0.01, 1.27), W


def rotating_metric(strength: float = 0.2, seed: int = 0) -> Metric:
    """A trig-feature metric scaled like the real one (eigenvalues about 0.012..1.1 on X,
    condition number about 90) whose eigenvectors turn with phi:

        W = S(strength phi) (W0 + v_x W1 + v_x^2 W2) S^T + sin(phi) C3,

    S rotating the (p_x, p_z) and (v_x, phidot) planes. Products of sin, cos and v_x of
    degree <= 2 in (sin, cos) and v_x: represented exactly by the features
    s^a c^b v^c (a + b <= 2, c <= 2); the coefficients are fitted by least squares
    (residual at rounding level). With strength 0.2 its geodesics between random states of
    X are about as curved as the synthesized metric's (worst energy error of the default
    solver on 1,000 pairs 9e-7 against 6.5e-6 for the synthesized metric; at strength 0.3
    it is 2e-5: this test metric is then harder than the real one).
    """
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    W0 = Q @ np.diag(np.geomspace(0.0125, 1.1, 6)) @ Q.T

    def sym(A):
        return 0.5 * (A + A.T)

    W1 = sym(rng.normal(size=(6, 6))) * 0.002 * strength
    W2 = sym(rng.normal(size=(6, 6))) * 0.0008 * strength
    C3 = sym(rng.normal(size=(6, 6))) * 0.003 * strength

    def target(phi, vx):
        c, s = np.cos(strength * phi), np.sin(strength * phi)
        S = np.eye(6)
        S[0, 0], S[0, 1], S[1, 0], S[1, 1] = c, -s, s, c
        S[3, 3], S[3, 5], S[5, 3], S[5, 5] = c, -s, s, c
        return S @ (W0 + vx * W1 + vx**2 * W2) @ S.T + np.sin(phi) * C3

    exps = np.array([(a, b, c) for a in range(3) for b in range(3) for c in range(3)
                     if a + b <= 2])
    P, V = np.meshgrid(np.linspace(-1.2, 1.2, 15), np.linspace(-2.2, 2.2, 9), indexing="ij")
    P, V = P.ravel(), V.ravel()
    Y = np.array([target(p, v) for p, v in zip(P, V, strict=True)]).reshape(P.size, 36)
    s, c = np.sin(P)[:, None], np.cos(P)[:, None]
    F = s ** exps[:, 0] * c ** exps[:, 1] * V[:, None] ** exps[:, 2]
    coef, *_ = np.linalg.lstsq(F, Y, rcond=None)
    return Metric("trig", exps, coef.reshape(-1, 6, 6), 0.8, 0.01, 1.27)


@pytest.fixture(scope="module")
def metric() -> Metric:
    return rotating_metric()


def random_pairs(n: int, rng: np.random.Generator, max_offset: float = 2.0):
    """n endpoint pairs in X: x* uniform (positions in [2, 13]^2), x with independent
    uniform (phi, v_x, v_z, phidot) and a position offset uniform in the disc of radius
    max_offset (m)."""
    lo, hi = STATE_SET.lo, STATE_SET.hi
    xs = rng.uniform(lo, hi, size=(n, 6))
    xs[:, :2] = rng.uniform(2.0, 13.0, size=(n, 2))
    x = rng.uniform(lo, hi, size=(n, 6))
    r = max_offset * np.sqrt(rng.uniform(size=n))
    th = rng.uniform(0.0, 2 * np.pi, size=n)
    x[:, 0] = xs[:, 0] + r * np.cos(th)
    x[:, 1] = xs[:, 1] + r * np.sin(th)
    return xs, x


def line_energy_exact(metric: Metric, x_star, x, n: int = 64) -> float:
    """Energy of the straight line by n-point Gauss-Legendre: dx^T (int M ds) dx."""
    t, w = np.polynomial.legendre.leggauss(n)
    s = 0.5 * (t + 1.0)
    dx = x - x_star
    M = metric.M(x_star + s[:, None] * dx)
    return float(0.5 * np.einsum("n,i,nij,j->", w, dx, M, dx))


def rel(u, v) -> float:
    return float(np.linalg.norm(np.asarray(u) - v) / np.linalg.norm(v))


# ----------------------------------------------------------------------------- quadrature


@pytest.mark.parametrize("n_nodes", [3, 4, 9, 10])
def test_clenshaw_curtis_is_exact_up_to_degree_n_minus_1(n_nodes):
    t, w = clenshaw_curtis(n_nodes)
    assert t[0] == -1.0 and t[-1] == 1.0 and np.all(np.diff(t) > 0)
    for k in range(n_nodes):
        exact = (1.0 - (-1.0) ** (k + 1)) / (k + 1)  # int_{-1}^{1} t^k dt
        assert w @ t**k == pytest.approx(exact, abs=1e-14)


def test_gauss_legendre_is_exact_up_to_degree_2n_minus_1():
    t, w = gauss_legendre(7)
    for k in range(14):
        assert w @ t**k == pytest.approx((1.0 - (-1.0) ** (k + 1)) / (k + 1), abs=1e-14)


def test_basis_vanishes_at_endpoints_and_derivatives_match_chebyshev():
    disc = Discretization.build(6, 9)
    a = np.random.default_rng(0).normal(size=(5, 6))
    x_star, x = np.arange(6.0), np.arange(6.0)[::-1] + 1.0
    c = chebyshev_coefficients(x_star, x, a)
    gamma, gamma_s = evaluate_curve(c, np.array([0.0, 1.0]))
    np.testing.assert_allclose(gamma[0], x_star, atol=1e-13)
    np.testing.assert_allclose(gamma[1], x, atol=1e-13)
    half = 0.5 * (x - x_star)
    np.testing.assert_allclose(gamma_s[0], 2 * (half + disc.Q_end[0] @ a), atol=1e-12)
    np.testing.assert_allclose(gamma_s[1], 2 * (half + disc.Q_end[1] @ a), atol=1e-12)
    # nodes: P, Q against direct evaluation of the curve
    s_nodes = 0.5 * (disc.nodes + 1.0)
    g_nodes, gs_nodes = evaluate_curve(c, s_nodes)
    mid = 0.5 * (x + x_star)
    np.testing.assert_allclose(g_nodes, mid + np.outer(disc.nodes, half) + disc.P @ a,
                               atol=1e-12)
    np.testing.assert_allclose(gs_nodes, 2 * (half + disc.Q @ a), atol=1e-12)
    # a = 0 is the straight line
    line = evaluate_curve(chebyshev_coefficients(x_star, x, 0 * a), s_nodes)[0]
    np.testing.assert_allclose(line, x_star + s_nodes[:, None] * (x - x_star), atol=1e-12)


def test_discretization_rejects_bad_settings():
    with pytest.raises(ValueError, match="degree"):
        Discretization.build(1, 9)
    with pytest.raises(ValueError, match="n_nodes"):
        Discretization.build(6, 5)
    with pytest.raises(ValueError, match="quadrature"):
        Discretization.build(3, 9, "simpson")


# ----------------------------------------------------------------------------- derivatives


def test_kernel_features_match_metric_module(metric):
    K = metric.exponents.shape[0]
    tables = np.zeros(3 * ek.TABLE_SIZE)
    mine = [np.zeros(K) for _ in range(6)]
    ref = [np.zeros(K) for _ in range(3)]
    for phi, vx in [(0.3, -0.7), (-1.0, 1.9), (0.0, 0.0)]:
        ek.features_with_derivatives(metric.kind_code, metric.exponents, phi, vx, tables,
                                     *mine, True)
        feature_values(metric.kind_code, metric.exponents, phi, vx, *ref)
        for a, b in zip(mine[:3], ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
        W = np.zeros(lk.SYM_STRIDE)
        lk.contract_packed(mine[0], lk.pack_symmetric(metric.coeffs), W)
        full = metric.W(np.array([0, 0, phi, vx, 0, 0.0]))
        np.testing.assert_allclose(W[:21], full[lk.UPPER_I, lk.UPPER_J], atol=1e-15)


@pytest.mark.parametrize("kind", ["trig", "poly"])
def test_second_derivatives_of_W_match_finite_differences(kind):
    rng = np.random.default_rng(1)
    exps = np.array([(a, b, c) for a in range(4) for b in range(3 if kind == "trig" else 1)
                     for c in range(4)])
    coeffs = rng.normal(size=(exps.shape[0], 6, 6))
    metric = Metric(kind, exps, coeffs, 0.8, 0.01, 1.0)
    phi, vx, h = 0.37, -0.81, 1e-5

    def dW(p, v):
        d = metric.dW_dx(np.array([0, 0, p, v, 0, 0.0]))
        return d[2], d[3]

    pp, pv, vv = metric_second_derivatives(metric, phi, vx)
    scale = np.abs(pp).max() + np.abs(vv).max()
    np.testing.assert_allclose(pp, (dW(phi + h, vx)[0] - dW(phi - h, vx)[0]) / (2 * h),
                               atol=1e-8 * scale)
    np.testing.assert_allclose(pv, (dW(phi, vx + h)[0] - dW(phi, vx - h)[0]) / (2 * h),
                               atol=1e-8 * scale)
    np.testing.assert_allclose(vv, (dW(phi, vx + h)[1] - dW(phi, vx - h)[1]) / (2 * h),
                               atol=1e-8 * scale)
    # the kernel's second-derivative features give the same matrices
    K = exps.shape[0]
    tables = np.zeros(3 * ek.TABLE_SIZE)
    f = [np.zeros(K) for _ in range(6)]
    ek.features_with_derivatives(metric.kind_code, metric.exponents, phi, vx, tables, *f, True)
    for hk, ref in zip(f[3:], (pp, pv, vv), strict=True):
        np.testing.assert_allclose(np.einsum("k,kij->ij", hk, metric.coeffs), ref,
                                   atol=1e-12 * scale)


def test_energy_gradient_and_hessian_match_finite_differences(metric):
    disc = Discretization.build(5, 9)
    rng = np.random.default_rng(2)
    x_star = np.array([3.0, 4.0, 0.2, 0.5, -0.3, 0.1])
    x = np.array([4.5, 3.2, -0.6, 1.5, 0.8, -0.9])
    a = 0.1 * rng.normal(size=(4, 6))
    _, grad, H = energy_terms(metric, disc, x_star, x, a)
    h = 1e-6
    fd_grad = np.zeros(a.size)
    fd_hess = np.zeros(H.shape)
    for i in range(a.size):
        da = np.zeros(a.size)
        da[i] = h
        da = da.reshape(a.shape)
        Ep, gp, _ = energy_terms(metric, disc, x_star, x, a + da)
        Em, gm, _ = energy_terms(metric, disc, x_star, x, a - da)
        fd_grad[i] = (Ep - Em) / (2 * h)
        fd_hess[:, i] = (gp - gm).ravel() / (2 * h)
    np.testing.assert_allclose(grad.ravel(), fd_grad, atol=1e-7 * np.abs(grad).max())
    np.testing.assert_allclose(H, fd_hess, atol=1e-7 * np.abs(H).max())
    # the Gauss-Newton Hessian is positive semidefinite and differs only in the y-y terms
    H_gn = energy_terms(metric, disc, x_star, x, a, "gauss-newton")[2]
    assert np.linalg.eigvalsh(H_gn).min() > 0
    diff = (H - H_gn).reshape(4, 6, 4, 6).transpose(1, 3, 0, 2)  # (alpha, beta, k, l)
    mask = np.zeros((6, 6), bool)
    mask[2:4, 2:4] = True
    assert np.all(diff[~mask] == 0) and np.abs(diff).max() > 0


def test_kernel_energy_gradient_hessian_match_numpy(metric):
    disc = Discretization.build(5, 9)
    rng = np.random.default_rng(3)
    x_star, x = random_pairs(1, rng)
    x_star, x = x_star[0], x[0]
    a = 0.2 * rng.normal(size=(4, 6))
    E, grad, H = energy_terms(metric, disc, x_star, x, a)
    n = 24
    g_k, H_gn, H_c = np.zeros(n + 12), np.zeros((n, n)), np.zeros((n, n))
    work = np.zeros(gk.work_size(metric.exponents.shape[0], 4))
    E_k = ek.energy_and_derivatives(metric.kind_code, metric.exponents,
                                    lk.pack_symmetric(metric.coeffs), disc.packed(),
                                    0.5 * (x_star + x), 0.5 * (x - x_star), a, g_k, True,
                                    H_gn, H_c, work)
    assert E_k == pytest.approx(E, rel=1e-13)
    np.testing.assert_allclose(g_k[:n], grad.ravel(), atol=1e-12 * np.abs(grad).max())
    # the kernel fills the lower block triangle (all the Cholesky factorization reads)
    lower = np.kron(np.tril(np.ones((4, 4))), np.ones((6, 6))).astype(bool)
    np.testing.assert_allclose((H_gn + H_c)[lower], H[lower], atol=1e-12 * np.abs(H).max())
    assert np.all(H_gn[~lower] == 0) and np.all(H_c[~lower] == 0)
    ends = np.concatenate(endpoint_gradients(metric, disc, x_star, x, a))
    np.testing.assert_allclose(g_k[n:], ends, atol=1e-12 * np.abs(ends).max())


def test_endpoint_gradients_match_finite_differences(metric):
    disc = Discretization.build(5, 9)
    rng = np.random.default_rng(10)
    x_star, x = (v[0] for v in random_pairs(1, rng))
    a = 0.2 * rng.normal(size=(4, 6))
    d_star, d_x = endpoint_gradients(metric, disc, x_star, x, a)
    h = 1e-6
    for i in range(6):
        e = np.zeros(6)
        e[i] = h

        def E(xs, xx):
            return energy_terms(metric, disc, xs, xx, a, "none")[0]

        assert (E(x_star + e, x) - E(x_star - e, x)) / (2 * h) == pytest.approx(
            d_star[i], abs=1e-7 * np.abs(d_star).max())
        assert (E(x_star, x + e) - E(x_star, x - e)) / (2 * h) == pytest.approx(
            d_x[i], abs=1e-7 * np.abs(d_x).max())


# ----------------------------------------------------------------------------- exact cases


def test_constant_metric_gives_the_straight_line_with_the_quadratic_form():
    metric, W = constant_metric()
    M = np.linalg.inv(W)
    rng = np.random.default_rng(4)
    solver = GeodesicSolver(metric)
    for x_star, x in zip(*random_pairs(20, rng), strict=True):
        dx = x - x_star
        E_exact = dx @ M @ dx
        for geo in (solve_geodesic(metric, x_star, x),
                    solve_geodesic_reference(metric, x_star, x)):
            assert geo.converged and geo.iterations == 0
            assert abs(geo.energy - E_exact) <= 1e-10 * E_exact
            np.testing.assert_allclose(geo.gamma_s0, dx, atol=1e-12)
            np.testing.assert_allclose(geo.gamma_s1, dx, atol=1e-12)
            line = x_star + geo.s[:, None] * dx
            np.testing.assert_allclose(geo.samples, line, atol=1e-12)
        # warm-started from the previous pair's curve (a = 0 too) and the stale factor
        assert solver.solve(x_star, x)
        assert abs(solver.energy - E_exact) <= 1e-10 * E_exact
    # a warm start away from the line: one Newton step lands on it (quadratic energy)
    solver.coef[:] = rng.normal(size=solver.coef.shape)
    solver.istate[gk.IST_HAS_FACTOR] = 0
    assert solver.solve(x_star, x)
    assert abs(solver.energy - E_exact) <= 1e-10 * E_exact
    np.testing.assert_allclose(solver.coef, 0.0, atol=1e-9)


def minimal_energy_differences(metric, x_star, x, which: int, h: float = 1e-5):
    """Central differences (6,) of the minimal energy with respect to x* (which = 0) or x
    (which = 1), re-solved from a cold start at each displaced endpoint."""
    fd = np.zeros(6)
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        pair_p = (x_star + e, x) if which == 0 else (x_star, x + e)
        pair_m = (x_star - e, x) if which == 0 else (x_star, x - e)
        fd[i] = (solve_geodesic(metric, *pair_p, tol=1e-14).energy
                 - solve_geodesic(metric, *pair_m, tol=1e-14).energy) / (2 * h)
    return fd


def test_tangents_are_the_endpoint_derivatives_of_the_energy(metric):
    """First variation: dE/dx = 2 M(x) gamma_s(1), dE/dx* = -2 M(x*) gamma_s(0), checked
    against central differences of the minimal (discrete) energy, re-solved per step."""
    x_star = np.array([4.0, 6.0, 0.3, -0.8, 0.4, -0.2])
    x = np.array([5.2, 5.1, -0.5, 0.9, -0.3, 0.6])
    geo = solve_geodesic(metric, x_star, x, tol=1e-14)
    for which, end, tangent, sign in ((0, x_star, geo.gamma_s0, -1.0),
                                      (1, x, geo.gamma_s1, 1.0)):
        fd = minimal_energy_differences(metric, x_star, x, which)
        expected = sign * 2.0 * np.linalg.solve(metric.W(end), tangent)
        np.testing.assert_allclose(fd, expected, atol=1e-6 * np.abs(expected).max())
    # the numpy reference computes the same tangents (to its coefficient accuracy: the
    # decrement 1e-14 E leaves relative coefficient errors of order 1e-7)
    slow = solve_geodesic_reference(metric, x_star, x, tol=1e-14)
    np.testing.assert_allclose(slow.gamma_s0, geo.gamma_s0, rtol=1e-6)
    np.testing.assert_allclose(slow.gamma_s1, geo.gamma_s1, rtol=1e-6)


def test_endpoint_partials_against_differences_and_the_tangents(metric):
    """The solver's endpoint partials are the derivatives of the minimal energy (central
    differences, re-solved per step) and give M(x) gamma_s(1) = dE/dx / 2, M(x*)
    gamma_s(0) = -dE/dx* / 2: what the control law uses instead of two metric solves."""
    x_star = np.array([4.0, 6.0, 0.3, -0.8, 0.4, -0.2])
    x = np.array([5.2, 5.1, -0.5, 0.9, -0.3, 0.6])
    solver = GeodesicSolver(metric, tol=1e-14)
    assert solver.solve(x_star, x)
    dE_dx_star, dE_dx = (v.copy() for v in solver.endpoint_partials)
    for which, partial in ((0, dE_dx_star), (1, dE_dx)):
        fd = minimal_energy_differences(metric, x_star, x, which)
        np.testing.assert_allclose(partial, fd, atol=1e-6 * np.abs(fd).max())
    np.testing.assert_allclose(0.5 * dE_dx, metric.M(x) @ solver.gamma_s1,
                               rtol=1e-10, atol=1e-12 * np.abs(dE_dx).max())
    np.testing.assert_allclose(-0.5 * dE_dx_star, metric.M(x_star) @ solver.gamma_s0,
                               rtol=1e-10, atol=1e-12 * np.abs(dE_dx_star).max())


def test_core_solve_leaves_the_tangents_to_be_filled_bitwise(metric):
    """solve_geodesic_core stops before the tangents (nan in out); the solver's gamma_s0,
    gamma_s1 fill them from the stored partials: the floats of solve_geodesic_kernel."""
    rng = np.random.default_rng(2)
    full, core = GeodesicSolver(metric), GeodesicSolver(metric)
    for _ in range(5):
        x_star = np.array([4.0, 6.0, 0.1, 0.5, 0.0, 0.1]) + rng.normal(0, 0.05, 6)
        x = x_star + rng.normal(0, 0.2, 6) * [1, 1, 0.3, 1, 1, 1]
        assert full.solve(x_star, x)
        args = core.kernel_args
        assert gk.solve_geodesic_core(args[0], args[1], args[2], args[3], x_star, x,
                                      core.tol, core.max_iter, core.max_factor_age,
                                      core.line_check, core.coef, core.factor, core.work,
                                      core.out, core.istate) == gk.CODE_CONVERGED
        tangents = core.out[gk.OUT_GAMMA_S0:gk.OUT_GAMMA_S0 + 12]
        assert np.all(np.isnan(tangents))
        np.testing.assert_array_equal(core.gamma_s0, full.gamma_s0)
        np.testing.assert_array_equal(core.gamma_s1, full.gamma_s1)
        np.testing.assert_array_equal(core.out, full.out)  # filled in place, the rest equal


def test_both_tangent_estimates_converge_to_the_same_limit(metric):
    """First-variation tangents and the polynomial's own end derivatives agree in the limit;
    the first-variation ones are closer at low degree."""
    x_star = np.array([4.0, 6.0, 0.9, -1.8, 0.4, -0.2])
    x = np.array([5.5, 4.8, -0.9, 1.5, -0.3, 0.6])
    ref = high_order_reference(metric)
    assert ref.solve(x_star, x)
    errors = []
    for degree in (4, 8, 12):
        geo = solve_geodesic(metric, x_star, x, degree=degree, n_nodes=degree + 3, tol=1e-13)
        _, ends = evaluate_curve(geo.coefficients, np.array([0.0, 1.0]))
        errors.append((rel(geo.gamma_s1, ref.gamma_s1), rel(ends[1], ref.gamma_s1)))
    errors = np.array(errors)
    assert np.all(np.diff(errors, axis=0) < 0)  # both decrease with the degree
    assert np.all(errors[:, 0] < errors[:, 1])  # first variation is the better estimate
    assert errors[-1, 1] < 1e-2


def test_identical_endpoints_give_zero_energy(metric):
    x = np.array([5.0, 5.0, 0.3, -1.0, 0.2, 0.1])
    geo = solve_geodesic(metric, x, x)
    assert geo.converged and geo.energy == 0.0
    assert np.all(geo.gamma_s0 == 0.0) and np.all(geo.gamma_s1 == 0.0)


# ----------------------------------------------------------------------------- accuracy


def poly_metric() -> Metric:
    """A "poly" metric: W = W0 + phi C1 + v_x C2 + phi^2 C3 + phi v_x C4, PD on X."""
    _, W0 = constant_metric(3)
    rng = np.random.default_rng(13)
    C = [0.5 * (A + A.T) for A in 0.0015 * rng.normal(size=(4, 6, 6))]
    exps = np.array([(0, 0, 0), (1, 0, 0), (0, 0, 1), (2, 0, 0), (1, 0, 1)])
    return Metric("poly", exps, np.stack([W0 + 0.003 * np.eye(6), *C]), 0.8, 0.01, 1.3)


@pytest.mark.parametrize("kind", ["trig", "poly"])
def test_numba_solver_matches_numpy_reference(metric, kind):
    if kind == "poly":
        metric = poly_metric()
        assert np.linalg.eigvalsh(metric.W(random_pairs(200, np.random.default_rng(0))[0])
                                  ).min() > 0
    rng = np.random.default_rng(5)
    for x_star, x in zip(*random_pairs(15, rng), strict=True):
        fast = solve_geodesic(metric, x_star, x, tol=1e-13)
        slow = solve_geodesic_reference(metric, x_star, x, tol=1e-13)
        assert fast.converged and slow.converged
        assert fast.energy == pytest.approx(slow.energy, rel=1e-11)
        assert rel(fast.gamma_s0, slow.gamma_s0) < 1e-5
        assert rel(fast.gamma_s1, slow.gamma_s1) < 1e-5


REF_DEGREE, REF_NODES = 18, 36


def high_order_reference(metric: Metric) -> GeodesicSolver:
    """Degree 18 on 36 Gauss-Legendre nodes (not the solver's rule), tight tolerance.
    Its own error (against degree 28 on 56 nodes, synthesized-like metric, 200 pairs):
    energy < 1e-9, tangents < 2e-4 relative."""
    return GeodesicSolver(metric, degree=REF_DEGREE, n_nodes=REF_NODES, tol=1e-13,
                          max_iter=200, quadrature="gauss-legendre")


def test_high_order_reference_agrees_with_numpy_path(metric):
    """The reference runs on the numba kernel; check it against the numpy implementation
    (independent code) and its energy against a direct 64-point evaluation of the curve."""
    rng = np.random.default_rng(6)
    ref = high_order_reference(metric)
    for x_star, x in zip(*random_pairs(3, rng), strict=True):
        ref.reset()
        assert ref.solve(x_star, x)
        slow = solve_geodesic_reference(metric, x_star, x, degree=REF_DEGREE,
                                        n_nodes=REF_NODES, quadrature="gauss-legendre",
                                        tol=1e-13, max_iter=200)
        assert ref.energy == pytest.approx(slow.energy, rel=1e-11)
        assert rel(ref.gamma_s1, slow.gamma_s1) < 1e-6
        t, w = np.polynomial.legendre.leggauss(64)
        gamma, gamma_s = evaluate_curve(ref.coefficients(), 0.5 * (t + 1.0))
        E_direct = 0.5 * np.einsum("n,ni,nij,nj->", w, gamma_s, metric.M(gamma), gamma_s)
        assert E_direct == pytest.approx(ref.energy, rel=1e-9)


def check_accuracy(metric: Metric, n_pairs: int, seed: int) -> dict:
    """The geodesic accuracy requirement: n_pairs random pairs in X (offsets up to 2 m),
    default solver from a cold start against the high-order reference.

    Far-apart states can have several local geodesics, and two methods started from the
    same line may settle in different ones. The reference is therefore the lower-energy
    of two high-order solves: from the straight line, and from the solver's curve. A
    solver stuck in a worse geodesic than the line-started reference still fails."""
    rng = np.random.default_rng(seed)
    solver = GeodesicSolver(metric)
    ref = high_order_reference(metric)
    worst = {"energy": 0.0, "gamma_s0": 0.0, "gamma_s1": 0.0, "above_line": -np.inf}
    for x_star, x in zip(*random_pairs(n_pairs, rng), strict=True):
        solver.reset()
        ref.reset()
        assert solver.solve(x_star, x), (x_star, x)
        assert ref.solve(x_star, x), (x_star, x)
        best = (ref.energy, ref.gamma_s0.copy(), ref.gamma_s1.copy())
        ref.warm_start(solver.coefficients())
        if ref.solve(x_star, x) and ref.energy < best[0]:
            best = (ref.energy, ref.gamma_s0.copy(), ref.gamma_s1.copy())
        E_ref, g0, g1 = best
        worst["energy"] = max(worst["energy"], abs(solver.energy - E_ref) / E_ref)
        worst["gamma_s0"] = max(worst["gamma_s0"], rel(solver.gamma_s0, g0))
        worst["gamma_s1"] = max(worst["gamma_s1"], rel(solver.gamma_s1, g1))
        line = line_energy_exact(metric, x_star, x)
        worst["above_line"] = max(worst["above_line"], (solver.energy - line) / line,
                                  (E_ref - line) / line)
    return worst


def assert_accuracy(worst: dict) -> None:
    assert worst["energy"] <= 1e-5, worst
    assert worst["gamma_s0"] <= 1e-2, worst
    assert worst["gamma_s1"] <= 1e-2, worst
    assert worst["above_line"] <= 0.0, worst


def test_accuracy_on_1000_random_pairs(metric):
    assert_accuracy(check_accuracy(metric, 1000, seed=7))


def test_accuracy_on_1000_random_pairs_with_the_synthesized_metric():
    assert_accuracy(check_accuracy(load_metric(), 1000, seed=8))


def closed_loop_sequence(duration: float, dt: float):
    """A smooth reference x*(t) inside X and an actual state converging to it from an
    offset of about 0.8 m (positions), sampled every dt (s): (T, 6) each."""
    t = np.arange(0.0, duration, dt)[:, None]
    x_star = np.hstack([5 + 3 * np.sin(0.3 * t), 5 + 2 * np.sin(0.5 * t),
                        0.4 * np.sin(0.7 * t), 1.5 * np.sin(0.4 * t),
                        0.8 * np.sin(0.6 * t), 0.8 * np.cos(0.9 * t)])
    e0 = np.array([0.6, -0.5, 0.3, 0.5, -0.4, 0.5])
    freq = np.array([1.0, 1.3, 2.0, 1.7, 2.3, 2.9])
    err = e0 * np.exp(-0.8 * t) * np.cos(freq * t) + 0.01 * np.sin(3.0 * t)
    return x_star, x_star + err


def test_warm_started_sequence_matches_cold_solves(metric):
    """Warm starts with reused factors stay as accurate as cold solves at the same
    discretization (tight cold solves as the reference)."""
    x_star, x = closed_loop_sequence(2.0, 2e-4)
    solver = GeodesicSolver(metric)
    cold = GeodesicSolver(metric, tol=1e-14)
    iterations, factorizations = [], []
    for i in range(len(x)):
        assert solver.solve(x_star[i], x[i])
        iterations.append(solver.iterations)
        factorizations.append(solver.factorizations)
        if i % 1000 == 0:
            cold.reset()
            assert cold.solve(x_star[i], x[i])
            assert abs(solver.energy - cold.energy) <= 1e-6 * cold.energy
            assert rel(solver.gamma_s0, cold.gamma_s0) <= 5e-3
            assert rel(solver.gamma_s1, cold.gamma_s1) <= 5e-3
    # warm starts: few steps, the Hessian factor mostly reused
    assert np.mean(iterations) < 1.0
    assert np.sum(factorizations) < 0.05 * len(x)


def test_line_check_restarts_from_the_line_when_the_warm_start_is_worse(metric):
    rng = np.random.default_rng(11)
    x_star, x = (v[0] for v in random_pairs(1, rng, max_offset=0.5))
    disc = Discretization.build(12, 15)
    E_line = energy_terms(metric, disc, x_star, x, np.zeros((11, 6)), "none")[0]
    cold = solve_geodesic(metric, x_star, x)
    for line_check in (False, True):
        solver = GeodesicSolver(metric, line_check=line_check)
        wiggle = np.zeros((8, 6))
        wiggle[2:, 0] = 0.3 * rng.normal(size=6)  # a far-off curve of finite energy
        solver.warm_start(wiggle)
        E_start = energy_terms(metric, disc, x_star, x, solver.coef, "none")[0]
        assert np.isfinite(E_start) and E_start > E_line
        solver.max_iter = 1
        solver.solve(x_star, x)
        if line_check:  # started from the line: one step below it
            assert solver.energy < E_line
        else:  # one step from the wiggle: still above the line
            assert solver.energy > E_line
    solver.max_iter = 50
    assert solver.solve(x_star, x)
    assert solver.energy == pytest.approx(cold.energy, rel=1e-8)


def test_warm_start_from_a_converged_curve_needs_no_step(metric):
    rng = np.random.default_rng(12)
    x_star, x = (v[0] for v in random_pairs(1, rng))
    geo = solve_geodesic(metric, x_star, x, degree=14, n_nodes=17, tol=1e-12)
    solver = GeodesicSolver(metric, tol=1e-6)
    solver.warm_start(geo.coefficients)  # degree 14 -> 12: the tail is dropped
    assert solver.solve(x_star, x)
    assert solver.iterations <= 1 and solver.factorizations == 1
    with pytest.raises(ValueError, match="coefficients"):
        solver.warm_start(np.zeros((5, 4)))


def test_old_factors_are_recomputed(metric):
    x_star, x = closed_loop_sequence(0.01, 2e-4)
    solver = GeodesicSolver(metric, max_factor_age=10)
    total = 0
    for a, b in zip(x_star, x, strict=True):
        assert solver.solve(a, b)
        total += solver.factorizations
    assert total >= len(x) // 11


def test_decrement_and_newton_step_match_a_dense_solve():
    """The solver's convergence test uses only the forward substitution: the decrement
    |L^{-1} g|^2 and, when a step is taken, the step -L^{-T} L^{-1} g; both against numpy's
    dense solve on a badly scaled 66 x 66 Hessian."""
    rng = np.random.default_rng(7)
    n = 66
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    H = (Q * np.logspace(-4, 3, n)) @ Q.T
    H = 0.5 * (H + H.T)
    g = rng.standard_normal(n)
    factor = H.copy()
    assert lk.cholesky_inplace(factor)
    recip = np.empty(n)
    lk.lower_reciprocals(factor, recip)
    np.testing.assert_array_equal(recip, 1.0 / np.diag(factor))
    y = np.empty(n)
    dec = gk._decrement(factor, recip, g, y)
    exact = np.linalg.solve(H, g)
    assert dec == pytest.approx(g @ exact, rel=1e-9)
    np.testing.assert_allclose(y, np.linalg.solve(np.tril(factor), g), rtol=1e-10, atol=1e-12)
    gk._newton_step(factor, recip, y)
    np.testing.assert_allclose(y, -exact, rtol=1e-8, atol=1e-8 * np.abs(exact).max())
    for i in (0, 1, 17, n):
        assert lk.dot_prefix(factor[min(i, n - 1)], g, i) == pytest.approx(
            factor[min(i, n - 1), :i] @ g[:i], rel=1e-12, abs=1e-15)


@numba.njit(cache=True)
def _solve_sequence(args, x_star, x, tol, max_iter, max_age, coef, factor, work, out,
                    istate, energies):
    for i in range(x.shape[0]):
        gk.solve_geodesic_kernel(args[0], args[1], args[2], args[3], x_star[i], x[i], tol,
                                 max_iter, max_age, False, coef, factor, work, out, istate)
        energies[i] = out[gk.OUT_ENERGY]


def test_kernel_called_from_compiled_code_matches_the_python_wrapper(metric):
    x_star, x = closed_loop_sequence(0.02, 2e-4)
    solver = GeodesicSolver(metric)
    expected = []
    for a, b in zip(x_star, x, strict=True):
        solver.solve(a, b)
        expected.append(solver.energy)
    solver.reset()
    energies = np.zeros(len(x))
    _solve_sequence(solver.kernel_args, x_star, x, solver.tol, solver.max_iter,
                    solver.max_factor_age, solver.coef, solver.factor, solver.work,
                    solver.out, solver.istate, energies)
    np.testing.assert_array_equal(energies, expected)


# ----------------------------------------------------------------------------- failures


def test_nan_endpoints_raise_naming_them(metric):
    good = np.array([5.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    bad = good.copy()
    bad[3] = np.nan
    with pytest.raises(GeodesicInputError, match=r"x_star .*indices \[3\]"):
        solve_geodesic(metric, bad, good)
    with pytest.raises(GeodesicInputError, match=r"endpoint x .*indices \[3\]"):
        solve_geodesic(metric, good, bad)
    solver = GeodesicSolver(metric)
    with pytest.raises(ValueError, match=r"endpoint x .*nan"):
        solver.solve(good, bad)
    bad[0] = np.inf
    with pytest.raises(ValueError, match=r"x_star .*indices \[0, 3\]"):
        solver.solve(bad, good)
    with pytest.raises(ValueError, match="shape"):
        solver.solve(good[:5], good)


def test_unconverged_solve_is_reported_with_its_best_iterate(metric):
    rng = np.random.default_rng(9)
    x_star, x = random_pairs(1, rng)
    x_star, x = x_star[0], x[0]
    line = energy_terms(metric, Discretization.build(5, 9), x_star, x, np.zeros((4, 6)),
                        "none")[0]
    full = solve_geodesic(metric, x_star, x)
    assert full.converged and full.iterations >= 2
    one = solve_geodesic(metric, x_star, x, max_iter=1)
    assert not one.converged and one.iterations == 1
    assert full.energy < one.energy < line  # a descent step, but not the minimum
    ref = solve_geodesic_reference(metric, x_star, x, max_iter=1)
    assert not ref.converged and ref.energy < line


def test_metric_not_positive_definite_along_the_line_is_not_converged():
    W = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    dW = np.zeros((6, 6))
    dW[0, 0] = -2.0  # W_00 = 1 - 2 v_x: not PD for v_x > 0.5
    metric = Metric("trig", np.array([[0, 0, 0], [0, 0, 1]]), np.stack([W, dW]), 0.8,
                    0.01, 1.0)
    x_star = np.array([5.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    x = np.array([6.0, 5.0, 0.0, 1.0, 0.0, 0.0])
    geo = solve_geodesic(metric, x_star, x)
    assert not geo.converged and geo.energy == np.inf
    assert not solve_geodesic_reference(metric, x_star, x).converged


def test_solver_settings_are_validated(metric):
    with pytest.raises(ValueError, match="tol"):
        GeodesicSolver(metric, tol=0.0)
    with pytest.raises(ValueError, match="max_iter"):
        GeodesicSolver(metric, max_iter=0)
    with pytest.raises(ValueError, match="n_nodes"):
        GeodesicSolver(metric, degree=8, n_nodes=7)


def test_public_api_is_exported():
    import decm_mj

    assert decm_mj.solve_geodesic is solve_geodesic
