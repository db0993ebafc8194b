"""Polynomials in (s, c, v) = (sin phi, cos phi, v_x) reduced modulo s^2 + c^2 = 1.

On the circle s^2 + c^2 = 1 every polynomial in (s, c, v) has a unique *normal form* in the
monomials s^a c^b v^k with b in {0, 1} (replace c^2 by 1 - s^2 until no c^2 is left). These
monomials are linearly independent as functions of (phi, v_x), so two polynomials agree on
the circle exactly when their normal forms agree coefficient by coefficient: matching normal
form coefficients is the exact way to write an identity on the variety, with no multiplier
for the equality constraint. Reduction never raises the total degree a + b + k.

A monomial is an exponent triple (a, b, k); a polynomial is a dict {triple: coefficient}.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

Exponent = tuple[int, int, int]
Poly = dict[Exponent, float]


def normal_monomials(degree: int) -> list[Exponent]:
    """Normal-form monomials s^a c^b v^k with b <= 1 and a + b + k <= degree, by degree."""
    if not (isinstance(degree, (int, np.integer)) and degree >= 0):
        raise ValueError(f"degree must be a non-negative integer, got {degree!r}")
    out = []
    for total in range(int(degree) + 1):
        for b in (0, 1):
            for a in range(total - b, -1, -1):
                k = total - b - a
                if k >= 0:
                    out.append((a, b, k))
    return out


def reduce_monomial(a: int, b: int, k: int) -> Poly:
    """Normal form of s^a c^b v^k for any b >= 0 (c^2 -> 1 - s^2)."""
    terms: Poly = {}
    stack = [((a, b, k), 1.0)]
    while stack:
        (ea, eb, ek), coef = stack.pop()
        if eb <= 1:
            terms[(ea, eb, ek)] = terms.get((ea, eb, ek), 0.0) + coef
        else:
            stack.append(((ea, eb - 2, ek), coef))
            stack.append(((ea + 2, eb - 2, ek), -coef))
    return {e: c for e, c in terms.items() if c != 0.0}


def multiply(p: Poly, q: Poly) -> Poly:
    """Normal form of the product p q."""
    out: Poly = {}
    for (a1, b1, k1), c1 in p.items():
        for (a2, b2, k2), c2 in q.items():
            for e, c in reduce_monomial(a1 + a2, b1 + b2, k1 + k2).items():
                out[e] = out.get(e, 0.0) + c1 * c2 * c
    return {e: c for e, c in out.items() if c != 0.0}


def degree_of(p: Poly) -> int:
    """Total degree of a polynomial (0 for the zero polynomial)."""
    return max((sum(e) for e in p), default=0)


def monomial_values(monomials: Iterable[Exponent], phi: np.ndarray,
                    vx: np.ndarray) -> np.ndarray:
    """Values of the monomials at (phi, v_x), (..., n)."""
    phi = np.asarray(phi, float)[..., None]
    vx = np.asarray(vx, float)[..., None]
    e = np.asarray(list(monomials), dtype=np.int64).reshape(-1, 3)
    return np.sin(phi) ** e[:, 0] * np.cos(phi) ** e[:, 1] * vx ** e[:, 2]


def fit_normal_form(values_fn, monomials: list[Exponent], vx_scale: float = 2.0,
                    seed: int = 0) -> tuple[np.ndarray, float]:
    """Normal-form coefficients of a function known to be such a polynomial.

    values_fn(phi (N,), vx (N,)) -> (N, ...) values; monomials: the normal-form monomials
    the polynomial is known to lie in. Returns coefficients (n, ...) with
    values = sum_m coef[m] m(phi, v_x), and the largest residual relative to the largest
    value on fresh random points (a check that the polynomial lies in that span; it is at
    rounding level when it does).
    """
    n = len(monomials)
    degree = max(sum(e) for e in monomials)
    n_phi, n_v = 4 * degree + 4, 2 * degree + 2
    phi_nodes = np.linspace(-np.pi, np.pi, n_phi, endpoint=False) + 0.1
    v_nodes = vx_scale * np.cos(np.pi * (np.arange(n_v) + 0.5) / n_v)
    P, V = np.meshgrid(phi_nodes, v_nodes, indexing="ij")
    phi, vx = P.ravel(), V.ravel()
    basis = monomial_values(monomials, phi, vx)
    values = np.asarray(values_fn(phi, vx), float)
    shape = values.shape[1:]
    coef, *_ = np.linalg.lstsq(basis, values.reshape(phi.size, -1), rcond=None)
    rng = np.random.default_rng(seed)
    phi_t = rng.uniform(-np.pi, np.pi, 3 * n)
    v_t = rng.uniform(-vx_scale, vx_scale, 3 * n)
    test = np.asarray(values_fn(phi_t, v_t), float).reshape(phi_t.size, -1)
    scale = max(float(np.abs(test).max()), 1e-300)
    residual = float(np.abs(monomial_values(monomials, phi_t, v_t) @ coef - test).max()) / scale
    return coef.reshape(n, *shape), residual
