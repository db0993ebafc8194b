"""The discretized energy and its gradient with the quadrature nodes in SIMD lanes.

:func:`energy_and_gradient_lanes` computes what
:func:`decm_mj.geodesic.energy_kernels.energy_and_derivatives` computes without the Hessian
(E, dE/da and the endpoint partials), bitwise the same. The per-node work of that kernel
(the curve point and tangent, the feature power tables, the features and their first
derivatives, the metric contraction W = sum_k h_k C_k, the LDL^T factorization of W, the
solve z = W^{-1} g and the quadratic forms z^T C_k z with their sums against the feature
derivatives) is a chain of
dependent scalar operations per node; here each quantity is held for all nodes at once
(rows of one (rows, 16) array: up to 16 nodes, the unused lanes copies of the last node;
constant row offsets, so the compiler sees which rows a loop touches) and every loop's
innermost index is the node, so the compiler runs 4 or 8 nodes per vector instruction.
Each node gets exactly the operations of the per-node kernel in the same order (IEEE
arithmetic is elementwise; these loops carry no fast-math flags), so each node's values are
the same floats. What sums over nodes (E, the gradient) stays per node, in node order, with
the per-node kernel's own code (``node_gradient_terms``).

The scratch (:func:`lanes_scratch_size` floats) is passed by the caller: the solver hands
over its Hessian buffers, which a gradient-only evaluation does not use.
"""

from __future__ import annotations

import numba
import numpy as np

from decm_mj.geodesic.energy_kernels import TABLE_SIZE, node_gradient_terms
from decm_mj.geodesic.linalg_kernels import N_SYM, SYM_INDEX, SYM_STRIDE

#: Power-table entries per node (energy_kernels.TABLE_SIZE: exponents up to 12).
_TABLE = TABLE_SIZE
#: Lanes: the nodes of one evaluation (more nodes take the per-node kernel).
LANES = 16
# rows of the lane array (each LANES floats): the curve point y and tangent g, sin and cos,
# the three power tables, W (packed), L (6 x 6, row 6 i + j), 1/d, z, e, the node's t, the
# products z_i z_j, the forms' partial sums, de/dphi and de/dv_x; then the features h, hp,
# hv (K rows each) and the basis P, Q (m rows each)
R_Y, R_G, R_SN, R_CS = 0, 6, 12, 13
R_S = 14
R_C = R_S + _TABLE
R_V = R_C + _TABLE
R_W = R_V + _TABLE
R_L = R_W + SYM_STRIDE
R_DINV = R_L + 36
R_Z = R_DINV + 6
R_E = R_Z + 6
R_T = R_E + 1
R_ZZ = R_T + 1  # the packed products z_i z_j (outer_packed), 24 rows
R_ACC = R_ZZ + SYM_STRIDE  # the quadratic forms' three partial sums
R_DY = R_ACC + 3  # de/dphi, de/dv_x
R_FIXED = R_DY + 2


@numba.njit(cache=True)
def lanes_scratch_size(n_features: int, n_free: int) -> int:
    """Floats of scratch :func:`energy_and_gradient_lanes` needs for K features and m free
    coefficient vectors."""
    return (R_FIXED + 3 * n_features + 2 * n_free) * LANES + 6


@numba.njit(cache=True)
def lanes_fit(n_features: int, n_free: int, n_nodes: int, size: int) -> bool:
    """Whether :func:`energy_and_gradient_lanes` takes these sizes: at most LANES nodes and
    ``size`` floats of scratch."""
    return n_nodes <= LANES and lanes_scratch_size(n_features, n_free) <= size


@numba.njit(cache=True)
def _curve(T, disc, mid, half, a, K):
    """Rows R_Y, R_G: the curve point and its t-derivative at every node (the per-node
    kernel's loop: y = mid + half t, g = half, then + P_k a_k, Q_k a_k in k order); the
    node parameters and the basis transposed into the lanes first."""
    N = disc.shape[0]
    m = a.shape[0]
    rp = R_FIXED + 3 * K
    rq = rp + m
    for jn in range(LANES):
        src = jn if jn < N else N - 1
        T[R_T, jn] = disc[src, 0]
        for k in range(m):
            T[rp + k, jn] = disc[src, 2 + k]
            T[rq + k, jn] = disc[src, 2 + m + k]
    for al in range(6):
        for jn in range(LANES):
            T[R_Y + al, jn] = mid[al] + half[al] * T[R_T, jn]
            T[R_G + al, jn] = half[al]
    for k in range(m):
        for al in range(6):
            ak = a[k, al]
            for jn in range(LANES):
                T[R_Y + al, jn] += T[rp + k, jn] * ak
                T[R_G + al, jn] += T[rq + k, jn] * ak


@numba.njit(cache=True)
def _features(T, kind, exps):
    """Rows of h, hp, hv: the features and first derivatives at every node's (phi, v_x)
    (features_with_derivatives without the second derivatives: the same tables and
    products)."""
    K = exps.shape[0]
    rh = R_FIXED
    top = 0
    for k in range(K):
        for i in range(3):
            top = max(top, exps[k, i])
    top += 5
    for jn in range(LANES):
        if kind == 0:
            T[R_SN, jn] = np.sin(T[R_Y + 2, jn])
            T[R_CS, jn] = np.cos(T[R_Y + 2, jn])
        else:
            T[R_SN, jn] = T[R_Y + 2, jn]
    for jn in range(LANES):
        for r in (R_S, R_C, R_V):
            T[r, jn] = 0.0
            T[r + 1, jn] = 0.0
            T[r + 2, jn] = 1.0
    for i in range(3, top):
        for jn in range(LANES):
            T[R_S + i, jn] = T[R_S + i - 1, jn] * T[R_SN, jn]
            T[R_V + i, jn] = T[R_V + i - 1, jn] * T[R_Y + 3, jn]
        if kind == 0:
            for jn in range(LANES):
                T[R_C + i, jn] = T[R_C + i - 1, jn] * T[R_CS, jn]
    for k in range(K):
        a = exps[k, 0]
        b = exps[k, 1]
        c = exps[k, 2]
        for jn in range(LANES):
            v0 = T[R_V + c + 2, jn]
            v1 = c * T[R_V + c + 1, jn]
            if kind == 0:
                p = T[R_S + a + 2, jn] * T[R_C + b + 2, jn]
                p1 = (a * T[R_S + a + 1, jn] * T[R_C + b + 3, jn]
                      - b * T[R_S + a + 3, jn] * T[R_C + b + 1, jn])
            else:
                p = T[R_S + a + 2, jn]
                p1 = a * T[R_S + a + 1, jn]
            T[rh + k, jn] = p * v0
            T[rh + K + k, jn] = p1 * v0
            T[rh + 2 * K + k, jn] = p * v1


@numba.njit(cache=True)
def _ldl_solve(T) -> bool:
    """At every node: the LDL^T factorization of the packed W (ldl_packed: L's strict lower
    triangle, L D's rows in the upper one, D on the diagonal), z = W^{-1} g and
    e = g^T W^{-1} g (ldl_solve). False if W is not positive definite at some node.
    Each pivot, entry and solution component is accumulated in its own row, one term at a
    time over k (the per-node kernel's order), with the node loop innermost: every loop
    is a vector operation over the nodes."""
    for j in range(6):
        for k in range(j):
            for jn in range(LANES):
                T[R_L + 6 * k + j, jn] = T[R_L + 6 * j + k, jn] * T[R_L + 7 * k, jn]
        for jn in range(LANES):
            T[R_L + 7 * j, jn] = T[R_W + SYM_INDEX[j, j], jn]
        for k in range(j):
            for jn in range(LANES):
                T[R_L + 7 * j, jn] -= T[R_L + 6 * j + k, jn] * T[R_L + 6 * k + j, jn]
        ok = True
        for jn in range(LANES):
            d = T[R_L + 7 * j, jn]
            if not d > 0.0:  # also catches NaN
                ok = False
            # only a positive pivot is inverted: a zero one would raise ZeroDivisionError
            # inside the compiled step (the per-node ldl_packed returns before dividing)
            T[R_DINV + j, jn] = 1.0 / d if d > 0.0 else 0.0
        if not ok:
            return False
        for i in range(j + 1, 6):
            for jn in range(LANES):
                T[R_L + 6 * i + j, jn] = T[R_W + SYM_INDEX[i, j], jn]
            for k in range(j):
                for jn in range(LANES):
                    T[R_L + 6 * i + j, jn] -= T[R_L + 6 * i + k, jn] * T[R_L + 6 * k + j, jn]
            for jn in range(LANES):
                T[R_L + 6 * i + j, jn] *= T[R_DINV + j, jn]
    for i in range(6):
        for jn in range(LANES):
            T[R_Z + i, jn] = T[R_G + i, jn]
        for k in range(i):
            for jn in range(LANES):
                T[R_Z + i, jn] -= T[R_L + 6 * i + k, jn] * T[R_Z + k, jn]
    for jn in range(LANES):
        T[R_E, jn] = 0.0
    for i in range(6):
        for jn in range(LANES):
            T[R_E, jn] += T[R_Z + i, jn] * T[R_Z + i, jn] * T[R_DINV + i, jn]
            T[R_Z + i, jn] *= T[R_DINV + i, jn]
    for i in range(5, -1, -1):
        for k in range(i + 1, 6):
            for jn in range(LANES):
                T[R_Z + i, jn] -= T[R_L + 6 * k + i, jn] * T[R_Z + k, jn]
    return True


@numba.njit(cache=True)
def _contract(T, sym_coeffs, K) -> None:
    """Rows W: W = sum_k h_k C_k at every node, each packed entry summed in k order from
    0.0 (contract_packed's operations, so the same floats)."""
    rh = R_FIXED
    for r in range(SYM_STRIDE):
        for jn in range(LANES):
            T[R_W + r, jn] = 0.0
        for k in range(K):
            c = sym_coeffs[k, r]
            for jn in range(LANES):
                T[R_W + r, jn] += T[rh + k, jn] * c


@numba.njit(cache=True)
def _form_derivatives(T, sym_coeffs, K) -> None:
    """Rows DY: de/dphi = -sum_k hp_k z^T C_k z and de/dv_x = -sum_k hv_k z^T C_k z at
    every node, with outer_packed's products and quadratic_forms' partial sums (the same
    operations in the same order, so the same floats as the per-node kernel)."""
    rh = R_FIXED
    e = 0
    for i in range(6):
        for jn in range(LANES):
            T[R_ZZ + e, jn] = T[R_Z + i, jn] * T[R_Z + i, jn]
        e += 1
        for j in range(i + 1, 6):
            for jn in range(LANES):
                T[R_ZZ + e, jn] = 2.0 * T[R_Z + i, jn] * T[R_Z + j, jn]
            e += 1
    for e in range(N_SYM, SYM_STRIDE):
        for jn in range(LANES):
            T[R_ZZ + e, jn] = 0.0
    for jn in range(LANES):
        T[R_DY, jn] = 0.0
        T[R_DY + 1, jn] = 0.0
    for k in range(K):
        for jn in range(LANES):
            T[R_ACC, jn] = 0.0
            T[R_ACC + 1, jn] = 0.0
            T[R_ACC + 2, jn] = 0.0
        for e in range(8):
            c0 = sym_coeffs[k, e]
            c1 = sym_coeffs[k, e + 8]
            c2 = sym_coeffs[k, e + 16]
            for jn in range(LANES):
                T[R_ACC, jn] += c0 * T[R_ZZ + e, jn]
                T[R_ACC + 1, jn] += c1 * T[R_ZZ + e + 8, jn]
                T[R_ACC + 2, jn] += c2 * T[R_ZZ + e + 16, jn]
        for jn in range(LANES):
            q = T[R_ACC, jn] + T[R_ACC + 1, jn] + T[R_ACC + 2, jn]
            T[R_DY, jn] -= T[rh + K + k, jn] * q
            T[R_DY + 1, jn] -= T[rh + 2 * K + k, jn] * q


@numba.njit(cache=True)
def energy_and_gradient_lanes(kind, exps, sym_coeffs, disc, mid, half, a, grad,
                              scratch) -> float:
    """E at coefficients a (m, 6) and grad (6 m + 12,) = dE/da, dE/dx*, dE/dx, as
    energy_and_derivatives(..., want_hessian=False, ...) (see the module docstring); inf
    if W is not positive definite at a node (grad is then undefined). At most LANES
    nodes; scratch: at least :func:`lanes_scratch_size` floats."""
    K = exps.shape[0]
    N = disc.shape[0]
    m = a.shape[0]
    n = 6 * m
    rows = R_FIXED + 3 * K + 2 * m
    T = scratch[:rows * LANES].reshape((rows, LANES))
    zk = scratch[rows * LANES:rows * LANES + 6]  # one node's z, contiguous

    for i in range(n + 12):
        grad[i] = 0.0
    _curve(T, disc, mid, half, a, K)
    _features(T, kind, exps)
    _contract(T, sym_coeffs, K)
    if not _ldl_solve(T):
        return np.inf
    _form_derivatives(T, sym_coeffs, K)
    E = 0.0
    for jn in range(N):  # node order: the sums over nodes as the per-node kernel does them
        cw = disc[jn, 1]
        E += cw * T[R_E, jn]
        for r in range(6):
            zk[r] = T[R_Z + r, jn]
        node_gradient_terms(disc, jn, m, cw, disc[jn, 0], T[R_DY, jn], T[R_DY + 1, jn], zk,
                            grad)
    return E


__all__ = ["LANES", "energy_and_gradient_lanes", "lanes_fit", "lanes_scratch_size"]
