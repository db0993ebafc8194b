"""Packed symmetric 6x6 linear algebra for the geodesic kernels (numba, allocation-free).

A symmetric 6x6 matrix is stored as its 21 upper-triangle entries, row by row (entry order
:data:`UPPER_I`, :data:`UPPER_J`), zero padded to :data:`SYM_STRIDE` = 24 entries (three
blocks of 8, which :func:`contract_packed` and :func:`quadratic_forms` sum in registers).
The metric W(x) = sum_k h_k(x) C_k is contracted on this layout; its LDL^T factorization
(:func:`ldl_packed`, :func:`ldl_solve`) gives M = W^{-1} products per quadrature node.
:func:`cholesky_inplace` and :func:`cholesky_solve` factor and solve the dense (6m, 6m)
energy Hessian. The caller owns every buffer.
"""

from __future__ import annotations

import numba
import numpy as np

#: Upper-triangle entry order of the packed symmetric 6x6 matrices (row by row).
UPPER_I = np.array([i for i in range(6) for j in range(i, 6)], dtype=np.int64)
UPPER_J = np.array([j for i in range(6) for j in range(i, 6)], dtype=np.int64)
N_SYM = 21
SYM_STRIDE = 24  # packed rows padded to 24 (three blocks of 8 for the contraction)

_FAST = {"contract", "reassoc"}  # only where a sum's order is left to the compiler on purpose


def pack_symmetric(coeffs: np.ndarray) -> np.ndarray:
    """(K, 6, 6) symmetric coefficients -> (K, 24): the 21 upper-triangle entries
    (UPPER_I, UPPER_J) of each, zero padded."""
    out = np.zeros((coeffs.shape[0], SYM_STRIDE))
    out[:, :N_SYM] = coeffs[:, UPPER_I, UPPER_J]
    return out



@numba.njit(cache=True)
def contract_packed(h, sym_coeffs, out) -> None:
    """out (24,) = sum_k h_k C_k on the packed entries, each sum in k order from 0.0 (IEEE,
    no fused multiply-add: the SIMD-lane energy computes the same floats). The 24 sums are
    kept in three blocks of 8 register accumulators (a plain k-outer loop would store and
    reload every partial sum: about 2x slower)."""
    K = h.shape[0]
    for e0 in range(0, SYM_STRIDE, 8):
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for k in range(K):
            hk = h[k]
            row = sym_coeffs[k]
            s0 += hk * row[e0]
            s1 += hk * row[e0 + 1]
            s2 += hk * row[e0 + 2]
            s3 += hk * row[e0 + 3]
            s4 += hk * row[e0 + 4]
            s5 += hk * row[e0 + 5]
            s6 += hk * row[e0 + 6]
            s7 += hk * row[e0 + 7]
        out[e0] = s0
        out[e0 + 1] = s1
        out[e0 + 2] = s2
        out[e0 + 3] = s3
        out[e0 + 4] = s4
        out[e0 + 5] = s5
        out[e0 + 6] = s6
        out[e0 + 7] = s7


@numba.njit(cache=True)
def quadratic_forms(sym_coeffs, zz, q) -> None:
    """q_k = z^T C_k z = sum_e C_k[e] zz[e] for all k, with zz the packed products
    z_i z_j (doubled off the diagonal, see :func:`outer_packed`): three partial sums of 8
    entries each, in entry order, then (a0 + a1) + a2 (IEEE, no fused multiply-add: the
    SIMD-lane energy computes the same floats)."""
    for k in range(sym_coeffs.shape[0]):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for e in range(8):
            a0 += sym_coeffs[k, e] * zz[e]
            a1 += sym_coeffs[k, e + 8] * zz[e + 8]
            a2 += sym_coeffs[k, e + 16] * zz[e + 16]
        q[k] = a0 + a1 + a2


@numba.njit(cache=True)
def outer_packed(z, zz) -> None:
    """zz[e] = z_i z_j for the packed (i, j), doubled off the diagonal; padding zeroed."""
    e = 0
    for i in range(6):
        zz[e] = z[i] * z[i]
        e += 1
        for j in range(i + 1, 6):
            zz[e] = 2.0 * z[i] * z[j]
            e += 1
    for e in range(N_SYM, SYM_STRIDE):
        zz[e] = 0.0


#: SYM_INDEX[i, j]: position of entry (i, j) of a symmetric 6x6 matrix in the packed layout.
SYM_INDEX = np.zeros((6, 6), dtype=np.int64)
SYM_INDEX[UPPER_I, UPPER_J] = np.arange(N_SYM)
SYM_INDEX[UPPER_J, UPPER_I] = np.arange(N_SYM)
SYM_INDEX.setflags(write=False)


@numba.njit(cache=True)
def _sym_index(i: int, j: int) -> int:
    """Position of entry (i, j) of a symmetric 6x6 matrix in the packed layout."""
    return SYM_INDEX[i, j]


@numba.njit(cache=True)
def sym_matvec(S, x, out) -> None:
    """out = S x for a packed symmetric 6x6 S."""
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += S[_sym_index(i, j)] * x[j]
        out[i] = acc


@numba.njit(cache=True)
def ldl_packed(A, L, dinv) -> bool:
    """LDL^T factorization of the packed symmetric positive definite 6x6 A: unit lower L in
    the strict lower triangle of L (6, 6), D on its diagonal, dinv = 1 / diag(D).
    False if A is not positive definite."""
    for j in range(6):
        for k in range(j):  # row j of L D, kept in the upper triangle (unused otherwise)
            L[k, j] = L[j, k] * L[k, k]
        d = A[_sym_index(j, j)]
        for k in range(j):
            d -= L[j, k] * L[k, j]
        if not d > 0.0:  # also catches NaN
            return False
        L[j, j] = d
        dinv[j] = 1.0 / d
        for i in range(j + 1, 6):
            acc = A[_sym_index(i, j)]
            for k in range(j):
                acc -= L[i, k] * L[k, j]
            L[i, j] = acc * dinv[j]
    return True


@numba.njit(cache=True)
def ldl_solve(L, dinv, b, out) -> float:
    """out = A^{-1} b with A = L D L^T (from :func:`ldl_packed`); returns b^T A^{-1} b.
    out may alias b."""
    for i in range(6):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * out[k]
        out[i] = acc
    quad = 0.0
    for i in range(6):
        quad += out[i] * out[i] * dinv[i]
        out[i] *= dinv[i]
    for i in range(5, -1, -1):
        acc = out[i]
        for k in range(i + 1, 6):
            acc -= L[k, i] * out[k]
        out[i] = acc
    return quad


@numba.njit(cache=True)
def cholesky_inplace(A: np.ndarray) -> bool:
    """Overwrite the lower triangle of the symmetric (n, n) A with its Cholesky factor L
    (A = L L^T); the strict upper triangle is left untouched. False if A is not
    (numerically) positive definite."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:  # also catches NaN
            return False
        d = np.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= A[i, k] * A[j, k]
            A[i, j] = acc / d
    return True


@numba.njit(cache=True)
def cholesky_solve(L: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = (L L^T)^{-1} b with the lower factor L (n, n); out may alias b. Both
    substitutions walk rows of L (contiguous): the backward one in axpy form."""
    n = L.shape[0]
    for i in range(n):
        acc = b[i]
        row = L[i]
        for k in range(i):
            acc -= row[k] * out[k]
        out[i] = acc / row[i]
    for i in range(n - 1, -1, -1):
        row = L[i]
        xi = out[i] / row[i]
        out[i] = xi
        for k in range(i):
            out[k] -= row[k] * xi


@numba.njit(cache=True)
def lower_reciprocals(L: np.ndarray, recip: np.ndarray) -> None:
    """recip[i] = 1 / L[i, i] for the (n, n) factor L (multiplications in the
    substitutions instead of divisions)."""
    for i in range(L.shape[0]):
        recip[i] = 1.0 / L[i, i]


@numba.njit(cache=True, fastmath=_FAST)
def dot_prefix(row: np.ndarray, y: np.ndarray, i: int) -> float:
    """sum_{k < i} row[k] y[k]: the dot product of a forward substitution, summed in SIMD
    lanes (reassociation and fused multiply-adds allowed: the order is the compiler's, the
    same on every call of one build on one CPU)."""
    acc = 0.0
    for k in range(i):
        acc += row[k] * y[k]
    return acc


__all__ = [
    "N_SYM", "SYM_INDEX", "SYM_STRIDE", "UPPER_I", "UPPER_J", "cholesky_inplace",
    "cholesky_solve", "contract_packed", "dot_prefix", "ldl_packed", "ldl_solve",
    "lower_reciprocals", "outer_packed",
    "pack_symmetric", "quadratic_forms", "sym_matvec",
]
