"""Curve basis and quadrature of the pseudospectral geodesic energy.

With t = 2 s - 1 in [-1, 1] the curve from gamma(0) = x* to gamma(1) = x is

    gamma(t) = (x* + x)/2 + (x - x*)/2 t + sum_{k=2}^{D} a_k (T_k(t) - T_{k mod 2}(t)),

a_k in R^6. The basis T_k - T_{k mod 2} vanishes at t = +-1, so the endpoint constraints
are eliminated and a = 0 is the straight line. Since gamma_s = 2 gamma_t and ds = dt / 2,
E = 2 int_{-1}^{1} gamma_t^T M gamma_t dt, discretized with a quadrature rule (nodes t_j,
weights w_j): the solver uses Chebyshev-Gauss-Lobatto nodes with Clenshaw-Curtis weights
(exact for polynomials of degree n_nodes - 1); tests use Gauss-Legendre as an independent
reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as cheb
from numpy.polynomial import legendre

from decm_mj.params import STATE_DIM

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



__all__ = [
    "QUADRATURES", "Discretization", "chebyshev_coefficients", "clenshaw_curtis",
    "evaluate_curve", "gauss_legendre",
]
