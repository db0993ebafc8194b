"""Readable numpy reference of the geodesic solver, for tests and accuracy studies.

:func:`solve_geodesic_reference` runs a full damped Newton iteration with a backtracking
line search on the discretized energy of :mod:`decm_mj.geodesic.discretization`; the numba
hot path (:mod:`decm_mj.geodesic.kernels`, wrapped by
:class:`decm_mj.geodesic.solver.GeodesicSolver`) computes the same quantities.

Derivatives: W depends on (phi, v_x) = (gamma_2, gamma_3) only. Per node, with
g = gamma_t, y = gamma, one factorization of W, z = W^{-1} g and V = [W_phi z, W_vx z]:

    e = g^T M g,  de/dg = 2 z,  de/dy_i = -z^T W_i z   (dM = -M dW M),
    d2e/dg2 = 2 M,  d2e/dg dy_i = -2 M W_i z,
    d2e/dy_i dy_k = 2 (W_i z)^T M (W_k z) - z^T W_ik z.

Dropping the last term (second derivatives of W) leaves 2 [I, -V]^T M [I, -V], positive
semidefinite (the Gauss-Newton Hessian). Newton uses the exact Hessian; where it is
indefinite (far-apart endpoints), the exact Hessian plus the smallest sufficient multiple
of the identity. Convergence (Newton decrement g^T H^{-1} g <= tol E) is only declared
with an unmodified exact Hessian: a modified one can make the decrement small far from a
minimum.
"""

from __future__ import annotations

import numpy as np

from decm_mj.ccm.metric import Metric, evaluate_features
from decm_mj.geodesic.discretization import Discretization
from decm_mj.geodesic.solver import (
    DEFAULT_DEGREE,
    DEFAULT_MAX_ITER,
    DEFAULT_NODES,
    DEFAULT_SAMPLES,
    DEFAULT_TOL,
    Geodesic,
    check_endpoints,
    first_variation_tangents,
)
from decm_mj.params import STATE_DIM

_ARMIJO = 1e-4  # sufficient-decrease constant of the line search
_MAX_HALVINGS = 30


def metric_second_derivatives(metric: Metric, phi: np.ndarray, vx: np.ndarray):
    """d2W/dphi2, d2W/dphi dv_x, d2W/dv_x2 at arrays phi, v_x (...), each (..., 6, 6).

    Features h = p(phi) v_x^c with p = sin^a cos^b ("trig") or phi^a ("poly"), so
    h_pp = p'' v^c, h_pv = p' c v^(c-1), h_vv = p c (c-1) v^(c-2), and for trig
    p' = a s^(a-1) c^(b+1) - b s^(a+1) c^(b-1),
    p'' = a(a-1) s^(a-2) c^(b+2) - (a(b+1) + b(a+1)) s^a c^b + b(b-1) s^(a+2) c^(b-2).
    """
    phi = np.asarray(phi, float)[..., None]
    vx = np.asarray(vx, float)[..., None]
    ea, eb, ec = (metric.exponents[:, i] for i in range(3))

    def pw(base, e):  # base ** e for integer e; terms with e < 0 carry a zero factor
        return np.where(e >= 0, base ** np.maximum(e, 0), 0.0)

    if metric.feature_kind == "trig":
        s, c = np.sin(phi), np.cos(phi)
        p = pw(s, ea) * pw(c, eb)
        p_1 = ea * pw(s, ea - 1) * pw(c, eb + 1) - eb * pw(s, ea + 1) * pw(c, eb - 1)
        p_2 = (ea * (ea - 1) * pw(s, ea - 2) * pw(c, eb + 2)
               - (ea * (eb + 1) + eb * (ea + 1)) * p
               + eb * (eb - 1) * pw(s, ea + 2) * pw(c, eb - 2))
    else:
        p = pw(phi, ea)
        p_1 = ea * pw(phi, ea - 1)
        p_2 = ea * (ea - 1) * pw(phi, ea - 2)
    h_pp = p_2 * pw(vx, ec)
    h_pv = p_1 * ec * pw(vx, ec - 1)
    h_vv = p * ec * (ec - 1) * pw(vx, ec - 2)
    return tuple(np.einsum("...k,kij->...ij", h, metric.coeffs) for h in (h_pp, h_pv, h_vv))


def energy_terms(metric: Metric, disc: Discretization, x_star: np.ndarray, x: np.ndarray,
                 a: np.ndarray, hessian: str = "exact"):
    """Discretized energy E, gradient dE/da (m, 6) and Hessian (6m, 6m) at coefficients a.

    hessian: "exact", "gauss-newton" (drops the second derivatives of W), or "none".
    Returns (E, grad, H) with H None for "none"; E is inf (and grad, H None) if W is not
    positive definite at some node.
    """
    a = np.asarray(a, dtype=float)
    m = disc.n_free
    half = 0.5 * (x - x_star)
    y = 0.5 * (x_star + x) + np.outer(disc.nodes, half) + disc.P @ a  # (N, 6)
    g = half + disc.Q @ a  # (N, 6)
    cw = 2.0 * disc.weights  # E = sum_j cw_j e_j
    h, hp, hv = evaluate_features(metric.feature_kind, metric.exponents, y[:, 2], y[:, 3])
    W = np.einsum("nk,kij->nij", h, metric.coeffs)
    dW = np.stack([np.einsum("nk,kij->nij", hq, metric.coeffs) for hq in (hp, hv)], 1)
    try:
        np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        return np.inf, None, None
    M = np.linalg.inv(W)
    z = np.einsum("nij,nj->ni", M, g)
    E = float(cw @ np.einsum("ni,ni->n", g, z))
    v = np.einsum("nqij,nj->nqi", dW, z)  # (N, 2, 6): W_i z for i = phi, v_x
    de_dg = 2.0 * z
    de_dy = np.zeros_like(y)
    de_dy[:, 2:4] = -np.einsum("nqi,ni->nq", v, z)
    grad = disc.Q.T @ (cw[:, None] * de_dg) + disc.P.T @ (cw[:, None] * de_dy)
    if hessian == "none":
        return E, grad, None
    # per-node Hessian of e in (g, y): blocks on the 6 + 6 variables
    u = np.einsum("nij,nqj->nqi", M, v)  # M W_i z
    Hgg = 2.0 * M
    Hgy = np.zeros((y.shape[0], 6, 6))
    Hgy[:, :, 2:4] = -2.0 * u.transpose(0, 2, 1)
    Hyy = np.zeros((y.shape[0], 6, 6))
    Hyy[:, 2:4, 2:4] = 2.0 * np.einsum("nqi,nri->nqr", v, u)
    if hessian == "exact":
        Wpp, Wpv, Wvv = metric_second_derivatives(metric, y[:, 2], y[:, 3])
        Hyy[:, 2, 2] -= np.einsum("ni,nij,nj->n", z, Wpp, z)
        Hyy[:, 2, 3] -= np.einsum("ni,nij,nj->n", z, Wpv, z)
        Hyy[:, 3, 2] = Hyy[:, 2, 3]
        Hyy[:, 3, 3] -= np.einsum("ni,nij,nj->n", z, Wvv, z)
    elif hessian != "gauss-newton":
        raise ValueError(f"unknown hessian {hessian!r}; valid: exact, gauss-newton, none")
    H = (np.einsum("n,nk,nl,nab->kalb", cw, disc.Q, disc.Q, Hgg)
         + np.einsum("n,nk,nl,nab->kalb", cw, disc.Q, disc.P, Hgy)
         + np.einsum("n,nk,nl,nba->kalb", cw, disc.P, disc.Q, Hgy)
         + np.einsum("n,nk,nl,nab->kalb", cw, disc.P, disc.P, Hyy))
    return E, grad, H.reshape(6 * m, 6 * m)


def endpoint_gradients(metric: Metric, disc: Discretization, x_star: np.ndarray,
                       x: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Partial derivatives of the discretized energy with respect to x* and x at fixed
    coefficients a, (6,) each: gamma = mid + half t + P a moves with (1 - t)/2 and
    (1 + t)/2, gamma_t = half + Q a with -1/2 and +1/2."""
    t = disc.nodes
    half = 0.5 * (x - x_star)
    y = 0.5 * (x_star + x) + np.outer(t, half) + disc.P @ a
    g = half + disc.Q @ a
    cw = 2.0 * disc.weights
    h, hp, hv = evaluate_features(metric.feature_kind, metric.exponents, y[:, 2], y[:, 3])
    W = np.einsum("nk,kij->nij", h, metric.coeffs)
    z = np.linalg.solve(W, g[..., None])[..., 0]  # de/dg = 2 z
    de_dy = np.zeros_like(y)
    for i, hq in ((2, hp), (3, hv)):
        de_dy[:, i] = -np.einsum("ni,nij,nj->n", z, np.einsum("nk,kij->nij", hq,
                                                              metric.coeffs), z)
    dE_dx_star = cw @ (0.5 * (1.0 - t)[:, None] * de_dy - z)
    dE_dx = cw @ (0.5 * (1.0 + t)[:, None] * de_dy + z)
    return dE_dx_star, dE_dx


def _modified_cholesky(H: np.ndarray, gauss_newton) -> tuple[np.ndarray, bool]:
    """Cholesky factor of H, else of H + mu I (mu = 1e-6 s, 1e-5 s, ..., 10 s with s the
    mean diagonal of the Gauss-Newton Hessian ``gauss_newton()``), else of that Hessian
    (+ 1e-10 s I). Returns (L, H was unmodified)."""
    try:
        return np.linalg.cholesky(H), True
    except np.linalg.LinAlgError:
        pass
    H_gn = gauss_newton()
    scale = float(np.mean(np.diag(H_gn)))
    eye = np.eye(H.shape[0])
    for k in range(-6, 2):
        try:
            return np.linalg.cholesky(H + scale * 10.0**k * eye), False
        except np.linalg.LinAlgError:
            pass
    return np.linalg.cholesky(H_gn + 1e-10 * scale * eye), False


def solve_geodesic_reference(metric: Metric, x_star: np.ndarray, x: np.ndarray, *,
                             degree: int = DEFAULT_DEGREE, n_nodes: int = DEFAULT_NODES,
                             quadrature: str = "cgl", tol: float = DEFAULT_TOL,
                             max_iter: int = DEFAULT_MAX_ITER, a0: np.ndarray | None = None,
                             hessian: str = "exact",
                             n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
    """Readable numpy reference: damped Newton from ``a0`` (default: the straight line).

    Each iteration uses the exact Hessian (``hessian="exact"``; shifted by a multiple of
    the identity where it is indefinite) or the Gauss-Newton one, a backtracking Armijo
    line search, and stops when the Newton decrement g^T H^{-1} g <= tol * E with an
    unmodified Hessian. Slow; for tests and studies.
    """
    x_star, x = check_endpoints(x_star, x)
    disc = Discretization.build(degree, n_nodes, quadrature)
    a = np.zeros((disc.n_free, STATE_DIM)) if a0 is None else np.array(a0, dtype=float)
    E, grad, H = energy_terms(metric, disc, x_star, x, a, hessian)
    if not np.isfinite(E) and a0 is not None:
        a = np.zeros_like(a)
        E, grad, H = energy_terms(metric, disc, x_star, x, a, hessian)
    converged, iterations, dec = False, 0, np.inf
    while np.isfinite(E):
        L, exact = _modified_cholesky(
            H, lambda a=a: energy_terms(metric, disc, x_star, x, a, "gauss-newton")[2])
        step = -np.linalg.solve(L.T, np.linalg.solve(L, grad.ravel())).reshape(a.shape)
        dec = float(-(grad * step).sum())
        if dec <= tol * E and exact:
            converged = True
            break
        if iterations >= max_iter:
            break
        alpha = 1.0
        for _ in range(_MAX_HALVINGS):
            E_trial = energy_terms(metric, disc, x_star, x, a + alpha * step, "none")[0]
            if E_trial <= E - _ARMIJO * alpha * dec:
                break
            alpha *= 0.5
        else:
            break  # no sufficient decrease: return the best iterate, not converged
        a = a + alpha * step
        E, grad, H = energy_terms(metric, disc, x_star, x, a, hessian)
        iterations += 1
    if np.isfinite(E):
        tangents = first_variation_tangents(metric, x_star, x,
                                            *endpoint_gradients(metric, disc, x_star, x, a))
    else:
        tangents = (np.full(STATE_DIM, np.nan), np.full(STATE_DIM, np.nan))
    return Geodesic.from_solution(x_star, x, a, E, tangents, converged, iterations, dec,
                                  n_samples)



__all__ = [
    "endpoint_gradients", "energy_terms", "metric_second_derivatives",
    "solve_geodesic_reference",
]
