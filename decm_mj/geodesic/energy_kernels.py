"""Numba kernels of the discretized geodesic energy: features, E, dE/da, the Hessian and
the first-variation tangents (allocation-free; the caller owns every buffer).

The arguments ``kind``, ``exps``, ``sym_coeffs``, ``disc`` and ``work`` are the "solver
arrays" described in :mod:`decm_mj.geodesic.kernels`. The features are evaluated by
:func:`features_with_derivatives` from power tables (the same basis as
:func:`decm_mj.ccm.metric.feature_values`, tested against it; that kernel allocates three
arrays per call and has no second derivatives, which the exact Hessian needs).

Per node the energy needs one LDL^T factorization of W (6x6), z = W^{-1} gamma_t and the
K quadratic forms q_k = z^T C_k z: every derivative of W the gradient and the Hessian use
enters as sum_k (d h_k) q_k, so dW/dx and M = W^{-1} are never formed for the gradient.
The per-node derivative formulas are those of :mod:`decm_mj.geodesic.reference`.
"""

from __future__ import annotations

import numba
import numpy as np

from decm_mj.geodesic.linalg_kernels import (
    SYM_STRIDE,
    contract_packed,
    ldl_packed,
    ldl_solve,
    outer_packed,
    quadratic_forms,
    sym_matvec,
)

#: Largest feature exponent the power tables hold (a, b, c <= MAX_EXPONENT).
MAX_EXPONENT = 12
#: Length of one power table: entries i = 0..MAX_EXPONENT + 2 at offset 2.
TABLE_SIZE = MAX_EXPONENT + 5

#: Per-node scratch of :func:`energy_and_derivatives` besides its 9 K feature slots: 3 power
#: tables, y, g, 5 packed matrices, L (6x6), 1/d, z, zz (24), vp, vv, up, uv, a unit column.
NODE_SCRATCH = 3 * TABLE_SIZE + 12 + 5 * SYM_STRIDE + 36 + 6 + 6 + SYM_STRIDE + 30


@numba.njit(cache=True)
def _power_table(base: float, table: np.ndarray, top: int) -> None:
    """table[i + 2] = base ** i for i = 0..top - 3; table[0] = table[1] = 0 (negative powers
    occur only with a zero factor, so they may read 0)."""
    table[0] = 0.0
    table[1] = 0.0
    table[2] = 1.0
    for i in range(3, top):
        table[i] = table[i - 1] * base


@numba.njit(cache=True)
def features_with_derivatives(kind, exps, phi, vx, tables, h, hp, hv, hpp, hpv, hvv,
                              want_second) -> None:
    """Features h (K,) of (phi, v_x) and their first (hp = dh/dphi, hv = dh/dv_x) and, if
    want_second, second derivatives (hpp, hpv, hvv), from power tables.

    Same basis as :func:`decm_mj.ccm.metric.feature_values` (tested against it):
    trig h = s^a c^b v^c with s = sin phi, c = cos phi; poly h = phi^a v^c. For trig,
    p = s^a c^b has p' = a s^(a-1) c^(b+1) - b s^(a+1) c^(b-1) and
    p'' = a(a-1) s^(a-2) c^(b+2) - (a(b+1) + b(a+1)) p + b(b-1) s^(a+2) c^(b-2).
    tables: scratch (3 * TABLE_SIZE,).
    """
    S = tables[0:TABLE_SIZE]
    C = tables[TABLE_SIZE:2 * TABLE_SIZE]
    V = tables[2 * TABLE_SIZE:3 * TABLE_SIZE]
    top = 0  # powers up to the largest exponent + 2 are read
    for k in range(exps.shape[0]):
        for i in range(3):
            top = max(top, exps[k, i])
    top += 5
    if kind == 0:
        _power_table(np.sin(phi), S, top)
        _power_table(np.cos(phi), C, top)
    else:
        _power_table(phi, S, top)
    _power_table(vx, V, top)
    for k in range(exps.shape[0]):
        a = exps[k, 0]
        b = exps[k, 1]
        c = exps[k, 2]
        v0 = V[c + 2]
        v1 = c * V[c + 1]
        if kind == 0:
            p = S[a + 2] * C[b + 2]
            p1 = a * S[a + 1] * C[b + 3] - b * S[a + 3] * C[b + 1]
        else:
            p = S[a + 2]
            p1 = a * S[a + 1]
        h[k] = p * v0
        hp[k] = p1 * v0
        hv[k] = p * v1
        if want_second:
            if kind == 0:
                p2 = (a * (a - 1) * S[a] * C[b + 4] - (a * (b + 1) + b * (a + 1)) * p
                      + b * (b - 1) * S[a + 4] * C[b])
            else:
                p2 = a * (a - 1) * S[a]
            hpp[k] = p2 * v0
            hpv[k] = p1 * v1
            hvv[k] = p * c * (c - 1) * V[c]


@numba.njit(cache=True)
def energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half, a, grad,
                           want_hessian, H_gn, H_c, work) -> float:
    """Discretized energy E at coefficients a (m, 6); fills grad (6m + 12,): dE/da
    (6m, index 6 k + alpha), then the partial derivatives at fixed a of E with respect to
    the endpoints, dE/dx* (6) and dE/dx (6); and, if want_hessian, the lower block
    triangle (blocks (k, l) with l <= k; the others stay zero) of the Gauss-Newton Hessian
    H_gn (6m, 6m) and of the second-derivative-of-W correction H_c (exact Hessian =
    H_gn + H_c). Returns inf if W is not positive definite at a node (grad is then
    undefined).

    Endpoint partials: gamma = mid + half t + P a, gamma_t = half + Q a, so
    d gamma / dx = (1 + t) / 2, d gamma_t / dx = 1 / 2, and for x* (1 - t) / 2, -1 / 2.
    At the optimum (dE/da = 0) they are the total derivatives of the discrete energy
    (envelope theorem), which give the first-variation tangents (see
    :func:`endpoint_tangents`).

    Per node: features, W (packed), LDL^T, z = W^{-1} g, e = g^T z, and the quadratic
    forms q_k = z^T C_k z, which give every W-derivative term the energy needs:
    z^T W_phi z = sum_k h_phi,k q_k, and likewise for v_x and the second derivatives.
    mid = (x* + x) / 2 and half = (x - x*) / 2, (6,) each; work: scratch of at least
    9 K + NODE_SCRATCH.
    """
    K = exps.shape[0]
    N = disc.shape[0]
    m = a.shape[0]
    n = 6 * m
    h = work[0:K]
    hp = work[K:2 * K]
    hv = work[2 * K:3 * K]
    hpp = work[3 * K:4 * K]
    hpv = work[4 * K:5 * K]
    hvv = work[5 * K:6 * K]
    q = work[6 * K:7 * K]
    o = 9 * K
    tables = work[o:o + 3 * TABLE_SIZE]
    o += 3 * TABLE_SIZE
    y = work[o:o + 6]
    g = work[o + 6:o + 12]
    o += 12
    Wk = work[o:o + SYM_STRIDE]
    Wpk = work[o + SYM_STRIDE:o + 2 * SYM_STRIDE]
    Wvk = work[o + 2 * SYM_STRIDE:o + 3 * SYM_STRIDE]
    o += 5 * SYM_STRIDE
    L = work[o:o + 36].reshape((6, 6))
    dinv = work[o + 36:o + 42]
    z = work[o + 42:o + 48]
    o += 48
    zz = work[o:o + SYM_STRIDE]
    o += SYM_STRIDE
    vp = work[o:o + 6]
    vv = work[o + 6:o + 12]
    up = work[o + 12:o + 18]
    uv = work[o + 18:o + 24]
    ecol = work[o + 24:o + 30]

    for i in range(n + 12):
        grad[i] = 0.0
    if want_hessian:
        for i in range(n):
            for j in range(n):
                H_gn[i, j] = 0.0
                H_c[i, j] = 0.0
    E = 0.0
    for jn in range(N):
        t = disc[jn, 0]
        cw = disc[jn, 1]
        for al in range(6):
            y[al] = mid[al] + half[al] * t
            g[al] = half[al]
        for k in range(m):
            p = disc[jn, 2 + k]
            qb = disc[jn, 2 + m + k]
            for al in range(6):
                y[al] += p * a[k, al]
                g[al] += qb * a[k, al]
        features_with_derivatives(kind, exps, y[2], y[3], tables, h, hp, hv, hpp, hpv,
                                  hvv, want_hessian)
        contract_packed(h, sym_coeffs, Wk)
        if not ldl_packed(Wk, L, dinv):
            return np.inf
        e = ldl_solve(L, dinv, g, z)
        E += cw * e
        outer_packed(z, zz)
        quadratic_forms(sym_coeffs, zz, q)
        _node_gradient(disc, jn, m, cw, t, hp, hv, q, z, grad)
        if want_hessian:
            _node_hessian(sym_coeffs, disc, jn, m, cw, hp, hv, hpp, hpv, hvv, q, z, L, dinv,
                          Wpk, Wvk, vp, vv, up, uv, ecol, H_gn, H_c)
    return E


@numba.njit(cache=True, inline="always")
def _node_gradient(disc, jn, m, cw, t, hp, hv, q, z, grad) -> None:
    """Add node jn's terms (weight cw, parameter t) to grad: dE/da (6m) and the endpoint
    partials dE/dx*, dE/dx, from z = W^{-1} g and the quadratic forms q (K,) with the
    feature derivatives hp, hv (K,)."""
    dy2 = 0.0  # de/dphi = -z^T W_phi z
    dy3 = 0.0  # de/dv_x = -z^T W_vx z
    for k in range(hp.shape[0]):
        dy2 -= hp[k] * q[k]
        dy3 -= hv[k] * q[k]
    node_gradient_terms(disc, jn, m, cw, t, dy2, dy3, z, grad)


@numba.njit(cache=True, inline="always")
def node_gradient_terms(disc, jn, m, cw, t, dy2, dy3, z, grad) -> None:
    """:func:`_node_gradient` from de/dphi = dy2 and de/dv_x = dy3 (the sums over the
    features, in k order, done by the caller)."""
    n = 6 * m
    for k in range(m):
        p = cw * disc[jn, 2 + k]
        qb = cw * disc[jn, 2 + m + k]
        for al in range(6):
            grad[6 * k + al] += 2.0 * qb * z[al]
        grad[6 * k + 2] += p * dy2
        grad[6 * k + 3] += p * dy3
    for al in range(6):  # de/dg = 2 z times d gamma_t / d(x*, x) = -+1/2
        grad[n + al] -= cw * z[al]
        grad[n + 6 + al] += cw * z[al]
    w0 = 0.5 * cw * (1.0 - t)
    w1 = 0.5 * cw * (1.0 + t)
    grad[n + 2] += w0 * dy2
    grad[n + 3] += w0 * dy3
    grad[n + 8] += w1 * dy2
    grad[n + 9] += w1 * dy3


@numba.njit(cache=True)
def _node_hessian(sym_coeffs, disc, jn, m, cw, hp, hv, hpp, hpv, hvv, q, z, L, dinv,
                  Wpk, Wvk, vp, vv, up, uv, ecol, H_gn, H_c) -> None:
    """Add node jn's contribution to the Hessian (see :mod:`decm_mj.geodesic.reference`):
    d2e/dg2 = 2 M, d2e/dg dy_i = -2 M W_i z, d2e/dy_i dy_k = 2 (W_i z)^T M (W_k z)
    (into H_gn) - z^T W_ik z (into H_c), mapped to the coefficients through P and Q.
    Only the 6x6 blocks (k, l) with l <= k are filled (the Cholesky factorization reads
    the lower triangle only)."""
    K = hp.shape[0]
    contract_packed(hp, sym_coeffs, Wpk)
    contract_packed(hv, sym_coeffs, Wvk)
    sym_matvec(Wpk, z, vp)
    sym_matvec(Wvk, z, vv)
    gn22 = 2.0 * ldl_solve(L, dinv, vp, up)  # up = M W_phi z, vp^T M vp
    gn33 = 2.0 * ldl_solve(L, dinv, vv, uv)
    gn23 = 0.0
    for al in range(6):
        gn23 += 2.0 * vp[al] * uv[al]
    c22 = 0.0
    c23 = 0.0
    c33 = 0.0
    for k in range(K):
        c22 -= hpp[k] * q[k]
        c23 -= hpv[k] * q[k]
        c33 -= hvv[k] * q[k]
    for be in range(6):  # column be of M = W^{-1}, added straight into the g-g blocks
        for r in range(6):
            ecol[r] = 1.0 if r == be else 0.0
        ldl_solve(L, dinv, ecol, ecol)
        for k in range(m):
            qk = disc[jn, 2 + m + k]
            for l in range(k + 1):
                qq = 2.0 * cw * qk * disc[jn, 2 + m + l]
                for al in range(6):
                    H_gn[6 * k + al, 6 * l + be] += qq * ecol[al]
    for k in range(m):
        pk = disc[jn, 2 + k]
        qk = disc[jn, 2 + m + k]
        for l in range(k + 1):
            pl = disc[jn, 2 + l]
            ql = disc[jn, 2 + m + l]
            qp = -2.0 * cw * qk * pl
            pq = -2.0 * cw * pk * ql
            pp = cw * pk * pl
            r0 = 6 * k
            c0 = 6 * l
            for al in range(6):
                H_gn[r0 + al, c0 + 2] += qp * up[al]
                H_gn[r0 + al, c0 + 3] += qp * uv[al]
                H_gn[r0 + 2, c0 + al] += pq * up[al]
                H_gn[r0 + 3, c0 + al] += pq * uv[al]
            H_gn[r0 + 2, c0 + 2] += pp * gn22
            H_gn[r0 + 2, c0 + 3] += pp * gn23
            H_gn[r0 + 3, c0 + 2] += pp * gn23
            H_gn[r0 + 3, c0 + 3] += pp * gn33
            H_c[r0 + 2, c0 + 2] += pp * c22
            H_c[r0 + 2, c0 + 3] += pp * c23
            H_c[r0 + 3, c0 + 2] += pp * c23
            H_c[r0 + 3, c0 + 3] += pp * c33


@numba.njit(cache=True)
def endpoint_tangents(kind, exps, sym_coeffs, x_star, x, dE_dx_star, dE_dx, tables, h, hp,
                      hv, Wk, gamma_s0, gamma_s1) -> None:
    """First-variation tangents from the endpoint derivatives of the energy:

        dE/dx = 2 M(x) gamma_s(1),  dE/dx* = -2 M(x*) gamma_s(0)
        => gamma_s(1) = W(x) dE/dx / 2,  gamma_s(0) = -W(x*) dE/dx* / 2.

    For the exact geodesic these equal the curve's own end tangents. For the discrete
    solution they are the derivatives of the computed energy (envelope theorem) and
    converge much faster with the degree than the polynomial's derivative at s = 0, 1.
    tables, h, hp, hv, Wk: scratch (3 * TABLE_SIZE,), (K,) x 3, (24,).
    """
    for which in range(2):
        xe = x_star if which == 0 else x
        features_with_derivatives(kind, exps, xe[2], xe[3], tables, h, hp, hv, hp, hp, hp,
                                  False)
        contract_packed(h, sym_coeffs, Wk)
        if which == 0:
            sym_matvec(Wk, dE_dx_star, gamma_s0)
            for al in range(6):
                gamma_s0[al] *= -0.5
        else:
            sym_matvec(Wk, dE_dx, gamma_s1)
            for al in range(6):
                gamma_s1[al] *= 0.5


__all__ = [
    "MAX_EXPONENT", "NODE_SCRATCH", "TABLE_SIZE", "endpoint_tangents",
    "energy_and_derivatives", "features_with_derivatives",
]
