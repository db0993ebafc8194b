"""Minimal-energy curves (geodesics) of the contraction metric M(x) = W(x)^{-1}.

The geodesic gamma(s), s in [0, 1], joins the desired state gamma(0) = x* to the actual
state gamma(1) = x and minimizes the Riemann energy

    E = int_0^1 gamma_s^T M(gamma) gamma_s ds.

Method: Chebyshev pseudospectral (Leung & Manchester 2017). With t = 2 s - 1 in [-1, 1],

    gamma(t) = (x* + x)/2 + (x - x*)/2 t + sum_{k=2}^{D} a_k (T_k(t) - T_{k mod 2}(t)),

a_k in R^6. The basis T_k - T_{k mod 2} vanishes at t = +-1, so the endpoint constraints
are eliminated and a = 0 is the straight line. Since gamma_s = 2 gamma_t and ds = dt / 2,
E = 2 int_{-1}^{1} gamma_t^T M gamma_t dt, discretized with a quadrature rule (nodes t_j,
weights w_j): the solver uses Chebyshev-Gauss-Lobatto nodes with Clenshaw-Curtis weights
(exact for polynomials of degree n_nodes - 1); tests use Gauss-Legendre as an independent
reference.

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

Tangents: the control law needs gamma_s(0) and gamma_s(1). They are computed from the
first variation of the energy, dE/dx = 2 M(x) gamma_s(1) and dE/dx* = -2 M(x*) gamma_s(0),
with the endpoint derivatives of the discrete energy at the optimal coefficients (the
envelope theorem makes them the exact derivatives of the computed E). They converge much
faster with the degree than the polynomial's derivative at s = 0, 1 (at degree 8, worst
relative error 1.6e-2 against 4e-1 on random pairs), and they are consistent with E, which
is what the energy condition of the controller differentiates.

Defaults (benchmarks/bench_geodesic.py, synthesized metric, random pairs of X with position
offsets up to 2 m): degree 12 on 15 CGL nodes is the lowest setting whose worst energy
error over 3 x 1,000 pairs stays below 1e-5 (6.5e-6 on the hardest pair, whose geodesic
swings to phi = 1.3 rad; typically < 1e-7), with tangents within 4e-4. The energy, not the
tangents, sets the degree here. Warm-started solves 0.2 ms apart cost about one energy
evaluation plus one triangular solve pair.

Domain: W is certified positive definite on X only (the synthesized one turns indefinite
near |v_x| = 2.4). Far-apart endpoints can have geodesics that leave X; a trial curve
through a node where W is not positive definite has infinite energy and is rejected.

This module holds the public API and a plain numpy reference implementation (readable,
full Newton with a backtracking line search). The numba hot path with warm starts and
chord Newton is :mod:`decm_mj.geodesic_kernels`, wrapped by :class:`GeodesicSolver`.

Fallback when a solve does not converge (iteration limit, failed line search, W not
positive definite along a trial curve): the best iterate found (lowest energy; the solver
is monotone, so never above its starting curve) is returned with ``converged=False``. The
caller decides (DESIGN.md section 3: the run reuses the previous sample's curve and counts
the failure). If even the starting curve has no finite energy, ``energy`` is ``inf`` and
the tangents are nan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as cheb
from numpy.polynomial import legendre

from . import geodesic_kernels as gk
from .metric import Metric, evaluate_features
from .params import STATE_DIM

#: Default settings, chosen by the accuracy/speed study in benchmarks/bench_geodesic.py.
DEFAULT_DEGREE = 12
DEFAULT_NODES = 15
DEFAULT_TOL = 1e-8
DEFAULT_MAX_ITER = 50
#: Solves after which a reused Hessian factor is recomputed regardless (0.1 s at 0.2 ms).
DEFAULT_MAX_FACTOR_AGE = 500
DEFAULT_SAMPLES = 17

_ARMIJO = 1e-4  # sufficient-decrease constant of the line search
_MAX_HALVINGS = 30


class GeodesicInputError(ValueError):
    """Geodesic endpoints that are not finite states of shape (6,)."""


def check_endpoints(x_star: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate the endpoints: float arrays (6,), all finite; GeodesicInputError otherwise."""
    out = []
    for name, v in (("x_star", x_star), ("x", x)):
        arr = np.asarray(v, dtype=float)
        if arr.shape != (STATE_DIM,):
            raise GeodesicInputError(
                f"geodesic endpoint {name} must have shape (6,), got {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise GeodesicInputError(
                f"geodesic endpoint {name} has non-finite entries at indices "
                f"{bad.tolist()}: {arr.tolist()}")
        out.append(arr)
    return out[0], out[1]


# --------------------------------------------------------------------------- quadrature

def clenshaw_curtis(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev-Gauss-Lobatto nodes t_j = -cos(pi j / N), j = 0..N (increasing, N + 1 =
    n_nodes, endpoints included) and Clenshaw-Curtis weights on [-1, 1] (sum 2)."""
    if n_nodes < 2:
        raise ValueError(f"Clenshaw-Curtis needs at least 2 nodes, got {n_nodes}")
    N = n_nodes - 1
    theta = np.pi * np.arange(N + 1) / N
    w = np.zeros(N + 1)
    inner = np.arange(1, N)
    v = np.ones(N - 1)
    if N % 2 == 0:
        w[0] = w[N] = 1.0 / (N * N - 1)
        for k in range(1, N // 2):
            v -= 2.0 * np.cos(2 * k * theta[inner]) / (4 * k * k - 1)
        v -= np.cos(N * theta[inner]) / (N * N - 1)
    else:
        w[0] = w[N] = 1.0 / (N * N)
        for k in range(1, (N - 1) // 2 + 1):
            v -= 2.0 * np.cos(2 * k * theta[inner]) / (4 * k * k - 1)
    w[inner] = 2.0 * v / N
    return -np.cos(theta), w  # weights are symmetric, so reversing the order is free


def gauss_legendre(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes (increasing, endpoints excluded) and weights on [-1, 1]."""
    if n_nodes < 1:
        raise ValueError(f"Gauss-Legendre needs at least 1 node, got {n_nodes}")
    return legendre.leggauss(n_nodes)


QUADRATURES = {"cgl": clenshaw_curtis, "gauss-legendre": gauss_legendre}


@dataclass(frozen=True)
class Discretization:
    """Curve basis and quadrature of the pseudospectral energy.

    degree D (>= 2): curve degree, m = D - 1 free coefficient vectors a_k (k = 2..D);
    nodes t (N,) in [-1, 1] and weights w (N,); P (N, m) = T_k(t_j) - T_{k mod 2}(t_j) and
    Q (N, m) its t-derivative; Q_end (2, m) the t-derivative at t = -1 and t = +1.
    """

    degree: int
    quadrature: str
    nodes: np.ndarray
    weights: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    Q_end: np.ndarray

    @classmethod
    def build(cls, degree: int, n_nodes: int, quadrature: str = "cgl") -> Discretization:
        """Basis matrices for curve degree ``degree`` on ``n_nodes`` nodes of ``quadrature``
        ("cgl": Clenshaw-Curtis, "gauss-legendre")."""
        if not isinstance(degree, (int, np.integer)) or degree < 2:
            raise ValueError(f"geodesic degree must be an integer >= 2, got {degree!r}")
        if quadrature not in QUADRATURES:
            raise ValueError(
                f"unknown quadrature {quadrature!r}; valid: {sorted(QUADRATURES)}")
        if not isinstance(n_nodes, (int, np.integer)) or n_nodes < degree:
            # the discretized energy of the straight line must be exact for a constant
            # metric: gradient sum_j w_j b_k'(t_j) = 0 needs exactness for degree D - 1
            raise ValueError(
                f"n_nodes must be an integer >= degree ({degree}), got {n_nodes!r}")
        t, w = QUADRATURES[quadrature](int(n_nodes))
        ends = np.array([-1.0, 1.0])
        m = degree - 1
        P = np.empty((t.size, m))
        Q = np.empty((t.size, m))
        Q_end = np.empty((2, m))
        for i, k in enumerate(range(2, degree + 1)):
            c = np.zeros(k + 1)
            c[k] = 1.0
            c[k % 2] -= 1.0
            dc = cheb.chebder(c)
            P[:, i] = cheb.chebval(t, c)
            Q[:, i] = cheb.chebval(t, dc)
            Q_end[:, i] = cheb.chebval(ends, dc)
        arrays = [np.ascontiguousarray(a) for a in (t, w, P, Q, Q_end)]
        for a in arrays:
            a.setflags(write=False)
        return cls(int(degree), quadrature, *arrays)

    @property
    def n_free(self) -> int:
        """Number of free coefficient vectors m = D - 1."""
        return self.degree - 1

    def packed(self) -> np.ndarray:
        """The layout the numba kernel reads, (N, 2 + 2 m): row j holds
        [t_j, 2 w_j, P_j (m), Q_j (m)]. The factor 2 makes E = sum_j (2 w_j) g_j^T M g_j."""
        N, m = self.nodes.size, self.n_free
        out = np.zeros((N, 2 + 2 * m))
        out[:, 0] = self.nodes
        out[:, 1] = 2.0 * self.weights
        out[:, 2:2 + m] = self.P
        out[:, 2 + m:] = self.Q
        return out


# --------------------------------------------------------------------------- curves

def chebyshev_coefficients(x_star: np.ndarray, x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Chebyshev coefficients (D + 1, 6) of gamma(t), t = 2 s - 1, from the free
    coefficients a (D - 1, 6)."""
    a = np.asarray(a, dtype=float)
    D = a.shape[0] + 1
    c = np.zeros((D + 1, STATE_DIM))
    c[0] = 0.5 * (x_star + x)
    c[1] = 0.5 * (x - x_star)
    c[2:] = a
    c[0] -= a[0::2].sum(axis=0)  # k = 2, 4, ... subtract T_0
    c[1] -= a[1::2].sum(axis=0)  # k = 3, 5, ... subtract T_1
    return c


def evaluate_curve(coefficients: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """gamma(s) and gamma_s(s), each (S, 6), from Chebyshev coefficients (D + 1, 6)."""
    t = 2.0 * np.asarray(s, dtype=float) - 1.0
    gamma = cheb.chebval(t, coefficients).T
    gamma_s = 2.0 * cheb.chebval(t, cheb.chebder(coefficients)).T
    return np.atleast_2d(gamma), np.atleast_2d(gamma_s)


@dataclass(frozen=True)
class Geodesic:
    """A solved geodesic from x* (s = 0) to x (s = 1).

    energy: Riemann energy E (discretized), metric units (inf if no curve of finite energy
    was found); gamma_s0, gamma_s1: tangents d gamma / ds at s = 0 and s = 1, (6,), from
    the first variation of the energy (:func:`first_variation_tangents`; nan if the
    energy is not finite); converged: whether the Newton decrement fell below tol * E
    (False: the best iterate); iterations: accepted Newton steps; s (S,) and samples
    (S, 6): the curve at uniform s; coefficients: Chebyshev coefficients (D + 1, 6) of
    gamma(2 s - 1) (``evaluate_curve(coefficients, [0, 1])`` gives the polynomial's own end
    tangents, which converge more slowly); decrement: the last Newton decrement
    g^T H^{-1} g (units of E).
    """

    energy: float
    gamma_s0: np.ndarray
    gamma_s1: np.ndarray
    converged: bool
    iterations: int
    s: np.ndarray
    samples: np.ndarray
    coefficients: np.ndarray
    decrement: float

    @classmethod
    def from_solution(cls, x_star, x, a, energy, tangents, converged, iterations, decrement,
                      n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
        """Assemble the result from the free coefficients a (D - 1, 6) and the tangents
        (gamma_s0, gamma_s1)."""
        c = chebyshev_coefficients(x_star, x, a)
        s = np.linspace(0.0, 1.0, n_samples)
        samples, _ = evaluate_curve(c, s)
        g0, g1 = (np.array(v, dtype=float) for v in tangents)
        return cls(float(energy), g0, g1, bool(converged), int(iterations), s, samples, c,
                   float(decrement))


def first_variation_tangents(metric: Metric, x_star: np.ndarray, x: np.ndarray,
                             dE_dx_star: np.ndarray, dE_dx: np.ndarray):
    """Tangents from the endpoint derivatives of the energy (first variation):
    dE/dx = 2 M(x) gamma_s(1) and dE/dx* = -2 M(x*) gamma_s(0), so
    gamma_s(1) = W(x) dE/dx / 2 and gamma_s(0) = -W(x*) dE/dx* / 2.

    For the discrete minimizer, dE/dx at fixed coefficients is the total derivative of the
    computed energy (dE/da = 0, envelope theorem); these tangents converge much faster with
    the degree than the polynomial's derivative at the ends (benchmarks/bench_geodesic.py
    measures both). Returns (gamma_s0, gamma_s1), (6,) each.
    """
    return -0.5 * metric.W(x_star) @ dE_dx_star, 0.5 * metric.W(x) @ dE_dx


# --------------------------------------------------------------------------- numpy reference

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


# --------------------------------------------------------------------------- numba solver

class GeodesicSolver:
    """Stateful, allocation-free geodesic solver for the control loop (numba hot path).

    Each :meth:`solve` warm-starts from the previous solution and reuses the previous
    Hessian factor (chord Newton, refactored only when a step fails or stops contracting;
    see :mod:`decm_mj.geodesic_kernels`). The first solve, and the first after
    :meth:`reset`, starts from the straight line. Results are read without creating
    Python objects from :attr:`out` (``out[OUT_ENERGY]``; tangents are the views
    :attr:`gamma_s0`, :attr:`gamma_s1`) or through the properties below; :meth:`result`
    returns a :class:`Geodesic` (a copy). Compiled callers use :attr:`kernel_args`.

    Parameters: degree D of the curve (>= 2); n_nodes quadrature nodes (>= D); tol the
    relative Newton-decrement tolerance (stop when g^T H^{-1} g <= tol * E); max_iter the
    step limit per solve; max_factor_age the number of solves after which a reused Hessian
    factor is recomputed; quadrature "cgl" (Clenshaw-Curtis, the solver's rule) or
    "gauss-legendre" (used by the tests for an independent high-order reference);
    line_check: compare each warm start with the straight line and start from the lower
    (costs one energy evaluation per solve; off by default: a cold start is the line, so
    E <= E_line always holds then, and along a tracked trajectory the warm start is the
    continuation of such a solution).

    Accuracy of reused factors: the decrement is measured with the factored Hessian H_f,
    so the energy excess over the discrete optimum is about (1/2) g^T H^{-1} g
    <= (kappa / 2) tol E with kappa = lambda_max(H_f H^{-1}), bounded by the metric's
    condition number when the 2 Q^T M Q term dominates H.
    """

    def __init__(self, metric: Metric, degree: int = DEFAULT_DEGREE,
                 n_nodes: int = DEFAULT_NODES, tol: float = DEFAULT_TOL,
                 max_iter: int = DEFAULT_MAX_ITER,
                 max_factor_age: int = DEFAULT_MAX_FACTOR_AGE,
                 quadrature: str = "cgl", line_check: bool = False) -> None:
        if not (isinstance(tol, (int, float)) and 0.0 < tol < 1.0):
            raise ValueError(f"tol must be a number in (0, 1), got {tol!r}")
        for name, v in (("max_iter", max_iter), ("max_factor_age", max_factor_age)):
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if int(metric.exponents.max(initial=0)) > gk.MAX_EXPONENT:
            raise ValueError(
                f"metric feature exponents up to {gk.MAX_EXPONENT} are supported, got "
                f"{int(metric.exponents.max())}")
        self.metric = metric
        self.discretization = Discretization.build(degree, n_nodes, quadrature)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.max_factor_age = int(max_factor_age)
        self.line_check = bool(line_check)
        m = self.discretization.n_free
        n = STATE_DIM * m
        self.coef = np.zeros((m, STATE_DIM))
        self.factor = np.zeros((n, n))
        self.work = np.zeros(gk.work_size(metric.exponents.shape[0], m))
        self.out = np.full(gk.OUT_SIZE, np.nan)
        self.istate = np.zeros(gk.ISTATE_SIZE, dtype=np.int64)
        self._disc = self.discretization.packed()
        self._sym_coeffs = gk.pack_symmetric(metric.coeffs)
        self.gamma_s0 = self.out[gk.OUT_GAMMA_S0:gk.OUT_GAMMA_S0 + STATE_DIM]
        self.gamma_s1 = self.out[gk.OUT_GAMMA_S1:gk.OUT_GAMMA_S1 + STATE_DIM]
        self.kernel_args = (metric.kind_code, metric.exponents, self._sym_coeffs, self._disc)
        """(kind, exps, sym_coeffs, disc): the leading constant arguments of
        :func:`~decm_mj.geodesic_kernels.solve_geodesic_kernel`, followed by x_star, x,
        tol, max_iter, max_factor_age, line_check and the state
        (coef, factor, work, out, istate)."""

    def reset(self) -> None:
        """Forget the warm start and the Hessian factor (next solve starts straight)."""
        self.coef[:] = 0.0
        self.istate[:] = 0
        self.out[:] = np.nan

    def warm_start(self, coefficients: np.ndarray) -> None:
        """Start the next solve from a curve given by its Chebyshev coefficients
        (D' + 1, 6) of any degree D' (e.g. another solver's :meth:`coefficients`): the
        coefficients of degree 2..D are kept (missing ones zero, higher ones dropped); the
        endpoints of the next solve replace degrees 0 and 1. The Hessian factor is dropped.
        """
        c = np.asarray(coefficients, dtype=float)
        if c.ndim != 2 or c.shape[1] != STATE_DIM or not np.all(np.isfinite(c)):
            raise ValueError(f"coefficients must be finite with shape (D + 1, 6), got {c.shape}")
        self.coef[:] = 0.0
        k = min(self.coef.shape[0], max(c.shape[0] - 2, 0))
        self.coef[:k] = c[2:2 + k]
        self.istate[gk.IST_HAS_FACTOR] = 0

    def solve(self, x_star: np.ndarray, x: np.ndarray) -> bool:
        """Solve from x_star (s = 0) to x (s = 1), float arrays (6,); returns converged.

        Raises GeodesicInputError for non-finite endpoints or a wrong shape.
        """
        if not (type(x_star) is np.ndarray and x_star.dtype == np.float64
                and x_star.flags.c_contiguous):
            x_star = np.ascontiguousarray(x_star, dtype=float)
        if not (type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous):
            x = np.ascontiguousarray(x, dtype=float)
        code = gk.solve_geodesic_kernel(
            self.kernel_args[0], self.kernel_args[1], self._sym_coeffs, self._disc, x_star,
            x, self.tol, self.max_iter, self.max_factor_age, self.line_check, self.coef,
            self.factor, self.work, self.out, self.istate)
        if code == gk.CODE_BAD_ENDPOINT:
            check_endpoints(x_star, x)  # raises with the offending values
            raise GeodesicInputError(f"bad geodesic endpoints {x_star!r}, {x!r}")
        return code == gk.CODE_CONVERGED

    @property
    def energy(self) -> float:
        """Riemann energy of the last solve (inf if no finite-energy curve was found)."""
        return float(self.out[gk.OUT_ENERGY])

    @property
    def converged(self) -> bool:
        return bool(self.istate[gk.IST_CONVERGED])

    @property
    def iterations(self) -> int:
        return int(self.istate[gk.IST_ITERATIONS])

    @property
    def factorizations(self) -> int:
        """Hessian evaluations in the last solve."""
        return int(self.istate[gk.IST_FACTORIZATIONS])

    @property
    def decrement(self) -> float:
        return float(self.out[gk.OUT_DECREMENT])

    @property
    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """(x_star, x) of the last solve (views into :attr:`out`)."""
        return (self.out[gk.OUT_X_STAR:gk.OUT_X_STAR + STATE_DIM],
                self.out[gk.OUT_X:gk.OUT_X + STATE_DIM])

    def coefficients(self) -> np.ndarray:
        """Chebyshev coefficients (D + 1, 6) of the last curve gamma(2 s - 1)."""
        return chebyshev_coefficients(*self.endpoints, self.coef)

    def curve(self, s: np.ndarray) -> np.ndarray:
        """The last curve at parameters s (S,) in [0, 1], (S, 6)."""
        return evaluate_curve(self.coefficients(), s)[0]

    def result(self, n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
        """The last solve as a :class:`Geodesic` (copies)."""
        return Geodesic.from_solution(
            *self.endpoints, self.coef, self.energy, (self.gamma_s0, self.gamma_s1),
            self.converged, self.iterations, self.decrement, n_samples)


def solve_geodesic(metric: Metric, x_star: np.ndarray, x: np.ndarray, *,
                   degree: int = DEFAULT_DEGREE, n_nodes: int = DEFAULT_NODES,
                   tol: float = DEFAULT_TOL, max_iter: int = DEFAULT_MAX_ITER,
                   n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
    """The geodesic of ``metric`` from the desired state x_star (s = 0) to the actual state
    x (s = 1), each (6,), from a cold start (the straight line).

    Returns a :class:`Geodesic` with .energy, .gamma_s0, .gamma_s1, .converged,
    .iterations, .samples (n_samples, 6) at uniform s. Raises GeodesicInputError (a
    ValueError) naming non-finite endpoints. For repeated solves use
    :class:`GeodesicSolver` (warm starts).
    """
    x_star, x = check_endpoints(x_star, x)
    solver = GeodesicSolver(metric, degree, n_nodes, tol, max_iter)
    solver.solve(x_star, x)
    return solver.result(n_samples)
