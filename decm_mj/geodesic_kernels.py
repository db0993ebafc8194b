"""Numba hot path of the pseudospectral geodesic solver (see :mod:`decm_mj.geodesic`).

Everything here is ``@njit(cache=True)`` and allocation-free: the caller owns every buffer.
:func:`solve_geodesic_kernel` can be called from other numba code (a compiled control
loop); :class:`decm_mj.geodesic.GeodesicSolver` builds the buffers (their sizes are not
checked here: use the wrapper's arrays, see its ``kernel_args``).

Arguments shared by the kernels (the "solver arrays"):

* ``kind``, ``exps``: the metric's feature kind code and exponents (K, 3) int64; the
  features are evaluated by :func:`features_with_derivatives` from power tables (the same
  basis as :func:`decm_mj.metric.feature_values`, tested against it; that kernel
  allocates three arrays per call and has no second derivatives, which the exact Hessian
  needs);
* ``sym_coeffs`` (K, 24): the upper triangles of the metric coefficients C_k, row by row
  (entry order of :data:`UPPER_I`, :data:`UPPER_J`), zero padded: W = sum_k h_k C_k is
  contracted on the 21 distinct entries only;
* ``disc`` (N, 2 + 2m): the discretization, :meth:`Discretization.packed` layout;
* ``coef`` (m, 6): the free curve coefficients a_k (state: the warm start, updated in
  place to the solution);
* ``factor`` (6m, 6m): lower Cholesky factor of the energy Hessian at the point where it
  was last computed (state, reused across solves: chord Newton);
* ``work`` (:func:`work_size`,): scratch;
* ``out`` (OUT_SIZE,): results, float (indices OUT_*);
* ``istate`` (ISTATE_SIZE,): int64 state and counters (indices IST_*).

Per node the energy needs one LDL^T factorization of W (6x6), z = W^{-1} gamma_t and the
K quadratic forms q_k = z^T C_k z: every derivative of W the gradient and the Hessian use
enters as sum_k (d h_k) q_k, so dW/dx and M = W^{-1} are never formed for the gradient.

Algorithm of :func:`solve_geodesic_kernel` (chord Newton with safeguards):

1. Evaluate E and dE/da at the warm start (the previous solution). If W is not positive
   definite somewhere along it, restart from the straight line (a = 0) and drop the factor
   (with ``line_check``, also restart from the line when its energy is lower).
2. If there is no factor (first solve, after :meth:`reset`, or older than
   ``max_factor_age`` solves), compute the exact Hessian and factor it; if it is not
   positive definite, factor H + mu I with the smallest sufficient mu (falling back to
   the Gauss-Newton Hessian) and mark the factor as modified.
3. Iterate: step = -H^{-1} grad with the current factor, Newton decrement
   dec = -grad . step. Converged when dec <= tol * E and the factor is of an unmodified
   exact Hessian (computed here or reused). A full step that decreases E by at least 1/4
   of dec is accepted. Otherwise, or when the decrement did not contract by the factor
   CONTRACTION since the last step, or when a small decrement comes from a modified
   factor, the Hessian is recomputed at the current iterate. With a fresh factor a failed
   full step is followed by a backtracking (Armijo) line search; if that fails too, the
   solve stops unconverged.
4. The iterate is never worse than the starting curve (monotone); an unconverged solve
   keeps its best iterate and reports converged = 0.
5. Tangents from the first variation (:func:`endpoint_tangents`).
"""

from __future__ import annotations

import numba
import numpy as np

STATE_DIM = 6
#: Upper-triangle entry order of the packed symmetric 6x6 matrices (row by row).
UPPER_I = np.array([i for i in range(6) for j in range(i, 6)], dtype=np.int64)
UPPER_J = np.array([j for i in range(6) for j in range(i, 6)], dtype=np.int64)
N_SYM = 21
SYM_STRIDE = 24  # packed rows padded to 24 (three blocks of 8 for the contraction)
#: Largest feature exponent the power tables hold (a, b, c <= MAX_EXPONENT).
MAX_EXPONENT = 12
_TABLE = MAX_EXPONENT + 5  # entries i = 0..MAX_EXPONENT + 2 at offset 2

# out (float) layout
OUT_ENERGY = 0
OUT_DECREMENT = 1
OUT_GAMMA_S0 = 2  # 6 entries
OUT_GAMMA_S1 = 8  # 6 entries
OUT_X_STAR = 14  # the endpoints of the last solve, 6 entries each
OUT_X = 20
OUT_SIZE = 26
# istate (int64) layout
IST_HAS_FACTOR = 0  # 1 if `factor` holds a valid Cholesky factor (input and output)
IST_ITERATIONS = 1  # accepted steps in the last solve
IST_FACTORIZATIONS = 2  # Hessian evaluations in the last solve
IST_CONVERGED = 3  # 1 if the last solve converged
IST_TOTAL_FACTORIZATIONS = 4  # running count over the solver's life
IST_FACTOR_AGE = 5  # solves since the factor was computed
IST_FACTOR_EXACT = 6  # 1 if the factor is of the unmodified exact Hessian
ISTATE_SIZE = 7

# return codes of solve_geodesic_kernel
CODE_CONVERGED = 1
CODE_NOT_CONVERGED = 0
CODE_BAD_ENDPOINT = -1

CONTRACTION = 0.25  # required decrement ratio between chord steps before refactoring
_CHORD_DECREASE = 0.25  # a chord step must achieve this fraction of dec
_ARMIJO = 1e-4
_MAX_HALVINGS = 30

# per-node scratch: 3 power tables, y, g, 5 packed matrices, L (6x6), 1/d, z, zz (24),
# vp, vv, up, uv, a unit column
_NODE_SCRATCH = 3 * _TABLE + 12 + 5 * SYM_STRIDE + 36 + 6 + 6 + SYM_STRIDE + 30

_FAST = {"contract", "reassoc"}  # reassociation only where sums are reordered on purpose


def pack_symmetric(coeffs: np.ndarray) -> np.ndarray:
    """(K, 6, 6) symmetric coefficients -> (K, 24): the 21 upper-triangle entries
    (UPPER_I, UPPER_J) of each, zero padded."""
    out = np.zeros((coeffs.shape[0], SYM_STRIDE))
    out[:, :N_SYM] = coeffs[:, UPPER_I, UPPER_J]
    return out


def work_size(n_features: int, n_free: int) -> int:
    """Length of the scratch buffer for K features and m = D - 1 coefficient vectors."""
    n = STATE_DIM * n_free
    return 9 * n_features + _NODE_SCRATCH + 4 * n + 24 + 2 * n * n + 12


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

    Same basis as :func:`decm_mj.metric.feature_values` (tested against it):
    trig h = s^a c^b v^c with s = sin phi, c = cos phi; poly h = phi^a v^c. For trig,
    p = s^a c^b has p' = a s^(a-1) c^(b+1) - b s^(a+1) c^(b-1) and
    p'' = a(a-1) s^(a-2) c^(b+2) - (a(b+1) + b(a+1)) p + b(b-1) s^(a+2) c^(b-2).
    tables: scratch (3 * _TABLE,).
    """
    S = tables[0:_TABLE]
    C = tables[_TABLE:2 * _TABLE]
    V = tables[2 * _TABLE:3 * _TABLE]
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


@numba.njit(cache=True, fastmath=_FAST)
def contract_packed(h, sym_coeffs, out) -> None:
    """out (24,) = sum_k h_k C_k on the packed entries. The 24 sums are kept in three
    blocks of 8 register accumulators (a plain k-outer loop would store and reload every
    partial sum: about 2x slower)."""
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


@numba.njit(cache=True, fastmath=_FAST)
def quadratic_forms(sym_coeffs, zz, q) -> None:
    """q_k = z^T C_k z = sum_e C_k[e] zz[e] for all k, with zz the packed products
    z_i z_j (doubled off the diagonal, see :func:`_outer_packed`); three partial sums of 8
    per row vectorize well."""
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
def _outer_packed(z, zz) -> None:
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
    9 K + _NODE_SCRATCH.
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
    tables = work[o:o + 3 * _TABLE]
    o += 3 * _TABLE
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
        _outer_packed(z, zz)
        quadratic_forms(sym_coeffs, zz, q)
        dy2 = 0.0  # de/dphi = -z^T W_phi z
        dy3 = 0.0  # de/dv_x = -z^T W_vx z
        for k in range(K):
            dy2 -= hp[k] * q[k]
            dy3 -= hv[k] * q[k]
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
        if want_hessian:
            _node_hessian(sym_coeffs, disc, jn, m, cw, hp, hv, hpp, hpv, hvv, q, z, L, dinv,
                          Wpk, Wvk, vp, vv, up, uv, ecol, H_gn, H_c)
    return E


@numba.njit(cache=True)
def _node_hessian(sym_coeffs, disc, jn, m, cw, hp, hv, hpp, hpv, hvv, q, z, L, dinv,
                  Wpk, Wvk, vp, vv, up, uv, ecol, H_gn, H_c) -> None:
    """Add node jn's contribution to the Hessian (see :mod:`decm_mj.geodesic`):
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
    tables, h, hp, hv, Wk: scratch (3 * _TABLE,), (K,) x 3, (24,).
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


@numba.njit(cache=True)
def _factor_hessian(kind, exps, sym_coeffs, disc, mid, half, a, grad, factor, H_gn, H_c,
                    node_work) -> tuple[float, bool, bool]:
    """Energy, gradient and Hessian at a; factor <- Cholesky of the exact Hessian H, or, if
    H is not positive definite, of H + mu I with the smallest mu = 1e-6 s 10^k (s: mean
    diagonal of the Gauss-Newton Hessian) that is, falling back to the Gauss-Newton
    Hessian (positive semidefinite) if no shift up to 10 s works.
    Returns (E, factored, exact): exact is False for a shifted or Gauss-Newton factor,
    whose Newton decrement does not certify convergence."""
    E = energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half, a, grad, True,
                               H_gn, H_c, node_work)
    if not np.isfinite(E):
        return E, False, False
    n = factor.shape[0]
    scale = 0.0
    for i in range(n):
        scale += H_gn[i, i]
    scale /= n
    mu = 0.0
    for attempt in range(8):
        for i in range(n):
            for j in range(i + 1):
                factor[i, j] = H_gn[i, j] + H_c[i, j]
            factor[i, i] += mu
        if cholesky_inplace(factor):
            return E, True, attempt == 0
        mu = 1e-6 * scale if attempt == 0 else 10.0 * mu
    for i in range(n):
        for j in range(i + 1):
            factor[i, j] = H_gn[i, j]
        factor[i, i] += 1e-10 * scale
    return E, cholesky_inplace(factor), False


@numba.njit(cache=True)
def _refactor(kind, exps, sym_coeffs, disc, mid, half, a, grad, factor, H_gn, H_c,
              node_work, istate) -> float:
    """:func:`_factor_hessian` at a, recording the factor's state in istate; returns E."""
    E, ok, exact = _factor_hessian(kind, exps, sym_coeffs, disc, mid, half, a, grad, factor,
                                   H_gn, H_c, node_work)
    istate[IST_FACTORIZATIONS] += 1
    istate[IST_FACTOR_AGE] = 0
    istate[IST_HAS_FACTOR] = 1 if ok else 0
    istate[IST_FACTOR_EXACT] = 1 if exact else 0
    return E


@numba.njit(cache=True)
def _decrement(factor, grad, step) -> float:
    """step = -H^{-1} grad with the factored H; returns the Newton decrement -grad . step."""
    n = grad.shape[0]
    cholesky_solve(factor, grad, step)
    dec = 0.0
    for i in range(n):
        step[i] = -step[i]
        dec -= grad[i] * step[i]
    return dec


@numba.njit(cache=True)
def solve_geodesic_kernel(kind, exps, sym_coeffs, disc, x_star, x, tol, max_iter,
                          max_factor_age, line_check, coef, factor, work, out,
                          istate) -> int:
    """Solve for the geodesic from x_star (s = 0) to x (s = 1), warm-started from ``coef``.

    Inputs x_star, x (6,); tol: relative Newton-decrement tolerance (dec <= tol * E);
    max_iter: maximum accepted steps; max_factor_age: a factor older than this many solves
    is recomputed at the start of the solve; line_check: also evaluate the straight line
    and start from it if its energy is lower than the warm start's (one more energy
    evaluation; a cold start is the straight line anyway). State and outputs as in the
    module docstring.
    Returns CODE_CONVERGED, CODE_NOT_CONVERGED or CODE_BAD_ENDPOINT (a non-finite or
    wrongly sized endpoint; nothing is changed then).
    """
    if x_star.shape[0] != STATE_DIM or x.shape[0] != STATE_DIM:
        return CODE_BAD_ENDPOINT
    for i in range(STATE_DIM):
        if not (np.isfinite(x_star[i]) and np.isfinite(x[i])):
            return CODE_BAD_ENDPOINT
    K = exps.shape[0]
    m = coef.shape[0]
    n = STATE_DIM * m
    o = 9 * K + _NODE_SCRATCH
    node_work = work[:o]
    grad_full = work[o:o + n + 12]  # dE/da, then dE/dx*, dE/dx
    grad_t = work[o + n + 12:o + 2 * n + 24]
    grad = grad_full[:n]
    o += 2 * n + 24
    step = work[o:o + n]
    a_t = work[o + n:o + 2 * n].reshape((m, STATE_DIM))
    o += 2 * n
    H_gn = work[o:o + n * n].reshape((n, n))
    H_c = work[o + n * n:o + 2 * n * n].reshape((n, n))
    mid = work[o + 2 * n * n:o + 2 * n * n + 6]
    half = work[o + 2 * n * n + 6:o + 2 * n * n + 12]
    for i in range(STATE_DIM):
        mid[i] = 0.5 * (x_star[i] + x[i])
        half[i] = 0.5 * (x[i] - x_star[i])
        out[OUT_X_STAR + i] = x_star[i]
        out[OUT_X + i] = x[i]

    istate[IST_ITERATIONS] = 0
    istate[IST_FACTORIZATIONS] = 0
    istate[IST_CONVERGED] = 0
    istate[IST_FACTOR_AGE] += 1
    if istate[IST_FACTOR_AGE] > max_factor_age:
        istate[IST_HAS_FACTOR] = 0
    E = energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full,
                               False, H_gn, H_c, node_work)
    warm = False
    for k in range(m):
        for al in range(STATE_DIM):
            if coef[k, al] != 0.0:
                warm = True
    if warm and (line_check or not np.isfinite(E)):
        # the straight line (a = 0), if the warm start left the region where W is PD or
        # if asked to compare
        for k in range(m):
            for al in range(STATE_DIM):
                a_t[k, al] = 0.0
        E_line = energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half, a_t,
                                        grad_t, False, H_gn, H_c, node_work)
        if E_line < E or not np.isfinite(E):
            for k in range(m):
                for al in range(STATE_DIM):
                    coef[k, al] = 0.0
            for i in range(n + 12):
                grad_full[i] = grad_t[i]
            E = E_line
            istate[IST_HAS_FACTOR] = 0
    dec = np.inf
    converged = False
    iterations = 0
    if np.isfinite(E):
        fresh = False  # whether the factor was computed at the current iterate
        if istate[IST_HAS_FACTOR] == 0:
            E = _refactor(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full, factor,
                          H_gn, H_c, node_work, istate)
            fresh = True
        dec_prev = np.inf
        while istate[IST_HAS_FACTOR] == 1:
            dec = _decrement(factor, grad, step)
            small = dec <= tol * E
            if small and istate[IST_FACTOR_EXACT] == 1:
                converged = True
                break
            if iterations >= max_iter:
                break
            if not fresh and (small or not dec <= CONTRACTION * dec_prev):
                # a modified Hessian's small decrement certifies nothing, and chord steps
                # that stopped contracting need a new Hessian: refactor here
                E = _refactor(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full,
                              factor, H_gn, H_c, node_work, istate)
                fresh = True
                dec_prev = np.inf
                continue
            for k in range(m):
                for al in range(STATE_DIM):
                    a_t[k, al] = coef[k, al] + step[STATE_DIM * k + al]
            E_t = energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half, a_t,
                                         grad_t, False, H_gn, H_c, node_work)
            need = (_ARMIJO if fresh else _CHORD_DECREASE) * dec
            if not E_t <= E - need:
                if not fresh:  # the reused factor is too far off: refactor and retry
                    E = _refactor(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full,
                                  factor, H_gn, H_c, node_work, istate)
                    fresh = True
                    dec_prev = np.inf
                    continue
                alpha = 1.0
                accepted = False
                for _ in range(_MAX_HALVINGS):
                    alpha *= 0.5
                    for k in range(m):
                        for al in range(STATE_DIM):
                            a_t[k, al] = coef[k, al] + alpha * step[STATE_DIM * k + al]
                    E_t = energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half,
                                                 a_t, grad_t, False, H_gn, H_c, node_work)
                    if E_t <= E - _ARMIJO * alpha * dec:
                        accepted = True
                        break
                if not accepted:
                    break  # no descent along the Newton direction: stop, not converged
            for k in range(m):
                for al in range(STATE_DIM):
                    coef[k, al] = a_t[k, al]
            for i in range(n + 12):
                grad_full[i] = grad_t[i]
            E = E_t
            iterations += 1
            fresh = False
            dec_prev = dec
    istate[IST_ITERATIONS] = iterations
    istate[IST_TOTAL_FACTORIZATIONS] += istate[IST_FACTORIZATIONS]
    istate[IST_CONVERGED] = 1 if converged else 0
    out[OUT_ENERGY] = E if np.isfinite(E) else np.inf
    out[OUT_DECREMENT] = dec
    if np.isfinite(E):
        K3 = 9 * K + 3 * _TABLE
        endpoint_tangents(kind, exps, sym_coeffs, x_star, x, grad_full[n:n + 6],
                          grad_full[n + 6:n + 12], node_work[9 * K:K3], node_work[0:K],
                          node_work[K:2 * K], node_work[2 * K:3 * K],
                          node_work[K3:K3 + SYM_STRIDE],
                          out[OUT_GAMMA_S0:OUT_GAMMA_S0 + 6],
                          out[OUT_GAMMA_S1:OUT_GAMMA_S1 + 6])
    else:
        for al in range(12):
            out[OUT_GAMMA_S0 + al] = np.nan
    return CODE_CONVERGED if converged else CODE_NOT_CONVERGED
