"""Numba hot path of the pseudospectral geodesic solver (see :mod:`decm_mj.geodesic.solver`):
the chord Newton iteration :func:`solve_geodesic_kernel` and the layout of its state.

Everything here is ``@njit(cache=True)`` and allocation-free: the caller owns every buffer.
:func:`solve_geodesic_kernel` can be called from other numba code (a compiled control
loop); :class:`decm_mj.geodesic.solver.GeodesicSolver` builds the buffers (their sizes are
not checked here: use the wrapper's arrays, see its ``kernel_args``). The energy and its
derivatives are in :mod:`decm_mj.geodesic.energy_kernels`, the packed symmetric linear
algebra in :mod:`decm_mj.geodesic.linalg_kernels`.

Arguments shared by the kernels (the "solver arrays"):

* ``kind``, ``exps``: the metric's feature kind code and exponents (K, 3) int64 (features
  from :func:`decm_mj.geodesic.energy_kernels.features_with_derivatives`);
* ``sym_coeffs`` (K, 24): the upper triangles of the metric coefficients C_k, row by row
  (entry order of :data:`~decm_mj.geodesic.linalg_kernels.UPPER_I`,
  :data:`~decm_mj.geodesic.linalg_kernels.UPPER_J`), zero padded: W = sum_k h_k C_k is
  contracted on the 21 distinct entries only;
* ``disc`` (N, 2 + 2m): the discretization,
  :meth:`decm_mj.geodesic.discretization.Discretization.packed` layout;
* ``coef`` (m, 6): the free curve coefficients a_k (state: the warm start, updated in
  place to the solution);
* ``factor`` (6m, 6m): lower Cholesky factor of the energy Hessian at the point where it
  was last computed (state, reused across solves: chord Newton);
* ``work`` (:func:`work_size`,): scratch, but for its last 6m floats: the reciprocals of
  the factor's diagonal (state, kept with ``factor``);
* ``out`` (OUT_SIZE,): results, float (indices OUT_*);
* ``istate`` (ISTATE_SIZE,): int64 state and counters (indices IST_*).

Algorithm of :func:`solve_geodesic_kernel` (chord Newton with safeguards):

1. Evaluate E and dE/da at the warm start (the previous solution). If W is not positive
   definite somewhere along it, restart from the straight line (a = 0) and drop the factor
   (with ``line_check``, also restart from the line when its energy is lower).
2. If there is no factor (first solve, after :meth:`reset`, or older than
   ``max_factor_age`` solves), compute the exact Hessian and factor it; if it is not
   positive definite, factor H + mu I with the smallest sufficient mu (falling back to
   the Gauss-Newton Hessian) and mark the factor as modified.
3. Iterate: the Newton decrement dec = grad^T H^{-1} grad = |L^{-1} grad|^2 from the
   forward substitution with the current factor H = L L^T alone (the reciprocals of its
   diagonal are kept with it); the backward substitution, step = -H^{-1} grad, runs only
   when a step is taken. Converged when dec <= tol * E and the factor is of an unmodified
   exact Hessian (computed here or reused). A full step that decreases E by at least 1/4
   of dec is accepted. Otherwise, or when the decrement did not contract by the factor
   CONTRACTION since the last step, or when a small decrement comes from a modified
   factor, the Hessian is recomputed at the current iterate. With a fresh factor a failed
   full step is followed by a backtracking (Armijo) line search; if that fails too, the
   solve stops unconverged.
4. The iterate is never worse than the starting curve (monotone); an unconverged solve
   keeps its best iterate and reports converged = 0.
5. The endpoint partials dE/dx*, dE/dx into ``out`` (the first variation: dE/dx =
   2 M(x) gamma_s(1), dE/dx* = -2 M(x*) gamma_s(0)); :func:`solve_geodesic_kernel` then
   turns them into the tangents (:func:`write_tangents`). :func:`solve_geodesic_core`
   stops before the tangents (they are nan then): a caller that needs M(x) gamma_s(1)
   rather than gamma_s(1) (the control law) has it as dE/dx / 2 without the two metric
   evaluations (:mod:`decm_mj.controllers.step_kernel`).
"""

from __future__ import annotations

import numba
import numpy as np

from decm_mj.geodesic.energy_kernels import (
    NODE_SCRATCH,
    TABLE_SIZE,
    endpoint_tangents,
    energy_and_derivatives,
)
from decm_mj.geodesic.energy_lanes import energy_and_gradient_lanes, lanes_fit
from decm_mj.geodesic.linalg_kernels import (
    SYM_STRIDE,
    cholesky_inplace,
    dot_prefix,
    lower_reciprocals,
)

STATE_DIM = 6

# out (float) layout
OUT_ENERGY = 0
OUT_DECREMENT = 1
OUT_GAMMA_S0 = 2  # 6 entries
OUT_GAMMA_S1 = 8  # 6 entries
OUT_X_STAR = 14  # the endpoints of the last solve, 6 entries each
OUT_X = 20
OUT_DE_DX_STAR = 26  # the energy's endpoint partials dE/dx* (6), then dE/dx (6)
OUT_DE_DX = 32
OUT_SIZE = 38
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


def work_size(n_features: int, n_free: int) -> int:
    """Length of the work buffer for K features and m = D - 1 coefficient vectors (the
    scratch, then the 6m reciprocals of the factor's diagonal)."""
    n = STATE_DIM * n_free
    return 9 * n_features + NODE_SCRATCH + 4 * n + 24 + 2 * n * n + 12 + n


@numba.njit(cache=True)
def _energy(kind, exps, sym_coeffs, disc, mid, half, a, grad, H_gn, H_c, node_work,
            lanes) -> float:
    """E and grad at a without the Hessian: the nodes in SIMD lanes
    (:func:`decm_mj.geodesic.energy_lanes.energy_and_gradient_lanes`, bitwise the per-node
    kernel's values) with ``lanes`` (the Hessian buffers, unused by a gradient-only
    evaluation) as scratch when it is large enough and the nodes fit the lanes, else the
    per-node kernel."""
    if lanes_fit(exps.shape[0], a.shape[0], disc.shape[0], lanes.shape[0]):
        return energy_and_gradient_lanes(kind, exps, sym_coeffs, disc, mid, half, a, grad,
                                         lanes)
    return energy_and_derivatives(kind, exps, sym_coeffs, disc, mid, half, a, grad, False,
                                  H_gn, H_c, node_work)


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
def _refactor(kind, exps, sym_coeffs, disc, mid, half, a, grad, factor, recip, H_gn, H_c,
              node_work, istate) -> float:
    """:func:`_factor_hessian` at a, recording the factor's state in istate and the
    reciprocals of its diagonal in recip (n,); returns E."""
    E, ok, exact = _factor_hessian(kind, exps, sym_coeffs, disc, mid, half, a, grad, factor,
                                   H_gn, H_c, node_work)
    if ok:
        lower_reciprocals(factor, recip)
    istate[IST_FACTORIZATIONS] += 1
    istate[IST_FACTOR_AGE] = 0
    istate[IST_HAS_FACTOR] = 1 if ok else 0
    istate[IST_FACTOR_EXACT] = 1 if exact else 0
    return E


@numba.njit(cache=True)
def _decrement(factor, recip, grad, y) -> float:
    """The Newton decrement grad^T H^{-1} grad = |y|^2 with y = L^{-1} grad (the forward
    substitution alone, into y) for the factored H = L L^T; recip (n,) holds 1 / L_ii.
    :func:`_newton_step` turns y into the step when the solve takes one."""
    n = grad.shape[0]
    dec = 0.0
    for i in range(n):
        yi = (grad[i] - dot_prefix(factor[i], y, i)) * recip[i]
        y[i] = yi
        dec += yi * yi
    return dec


@numba.njit(cache=True)
def _newton_step(factor, recip, y) -> None:
    """y <- -L^{-T} y (in place): with y = L^{-1} grad from :func:`_decrement`, the Newton
    step -H^{-1} grad (the backward substitution in axpy form along the rows of L)."""
    n = y.shape[0]
    for i in range(n - 1, -1, -1):
        row = factor[i]
        xi = y[i] * recip[i]
        y[i] = xi
        for k in range(i):
            y[k] -= row[k] * xi
    for i in range(n):
        y[i] = -y[i]


@numba.njit(cache=True)
def solve_geodesic_kernel(kind, exps, sym_coeffs, disc, x_star, x, tol, max_iter,
                          max_factor_age, line_check, coef, factor, work, out,
                          istate) -> int:
    """Solve for the geodesic from x_star (s = 0) to x (s = 1), warm-started from ``coef``,
    with its end tangents: :func:`solve_geodesic_core` then :func:`write_tangents`.
    Arguments, state and return value as :func:`solve_geodesic_core`."""
    code = solve_geodesic_core(kind, exps, sym_coeffs, disc, x_star, x, tol, max_iter,
                               max_factor_age, line_check, coef, factor, work, out, istate)
    if code != CODE_BAD_ENDPOINT:
        write_tangents(kind, exps, sym_coeffs, work, out)
    return code


@numba.njit(cache=True)
def write_tangents(kind, exps, sym_coeffs, work, out) -> None:
    """out's tangents gamma_s(0), gamma_s(1) from the endpoints and endpoint partials of
    the last solve in ``out`` (nan when its energy is not finite); the first 9 K +
    NODE_SCRATCH floats of the solver's ``work`` are the scratch."""
    K = exps.shape[0]
    tangents_from_partials(kind, exps, sym_coeffs, out[OUT_X_STAR:OUT_X_STAR + 6],
                           out[OUT_X:OUT_X + 6], out[OUT_ENERGY],
                           out[OUT_DE_DX_STAR:OUT_DE_DX_STAR + 12],
                           work[:9 * K + NODE_SCRATCH],
                           out[OUT_GAMMA_S0:OUT_GAMMA_S0 + 6],
                           out[OUT_GAMMA_S1:OUT_GAMMA_S1 + 6])


@numba.njit(cache=True)
def tangents_from_partials(kind, exps, sym_coeffs, x_star, x, energy, partials, node_work,
                           gamma_s0, gamma_s1) -> None:
    """gamma_s(0) = -W(x*) dE/dx* / 2 and gamma_s(1) = W(x) dE/dx / 2 (6,) each from the
    endpoint partials (12,) = [dE/dx*, dE/dx] of a solve with energy ``energy`` (nan when it
    is not finite); node_work (>= 9 K + NODE_SCRATCH,) scratch."""
    if np.isfinite(energy):
        K = exps.shape[0]
        K3 = 9 * K + 3 * TABLE_SIZE
        endpoint_tangents(kind, exps, sym_coeffs, x_star, x, partials[0:6], partials[6:12],
                          node_work[9 * K:K3], node_work[0:K], node_work[K:2 * K],
                          node_work[2 * K:3 * K], node_work[K3:K3 + SYM_STRIDE], gamma_s0,
                          gamma_s1)
    else:
        for al in range(6):
            gamma_s0[al] = np.nan
            gamma_s1[al] = np.nan


@numba.njit(cache=True)
def solve_geodesic_core(kind, exps, sym_coeffs, disc, x_star, x, tol, max_iter,
                        max_factor_age, line_check, coef, factor, work, out,
                        istate) -> int:
    """Solve for the geodesic from x_star (s = 0) to x (s = 1), warm-started from ``coef``,
    up to the endpoint partials (the tangents in ``out`` are nan).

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
    o = 9 * K + NODE_SCRATCH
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
    lanes = work[o:o + 2 * n * n]  # the Hessian buffers: a gradient-only evaluation's scratch
    mid = work[o + 2 * n * n:o + 2 * n * n + 6]
    half = work[o + 2 * n * n + 6:o + 2 * n * n + 12]
    recip = work[o + 2 * n * n + 12:o + 2 * n * n + 12 + n]  # 1 / diag(factor), kept with it
    _begin(x_star, x, max_factor_age, mid, half, out, istate)
    E = _start_energy(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full, a_t, grad_t,
                      line_check, H_gn, H_c, node_work, istate, lanes)
    dec = np.inf
    converged = False
    iterations = 0
    if np.isfinite(E):
        fresh = False  # whether the factor was computed at the current iterate
        if istate[IST_HAS_FACTOR] == 0:
            E = _refactor(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full, factor,
                          recip, H_gn, H_c, node_work, istate)
            fresh = True
        dec_prev = np.inf
        while istate[IST_HAS_FACTOR] == 1:
            dec = _decrement(factor, recip, grad, step)  # step holds L^{-1} grad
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
                              factor, recip, H_gn, H_c, node_work, istate)
                fresh = True
                dec_prev = np.inf
                continue
            _newton_step(factor, recip, step)
            _trial_point(coef, step, 1.0, a_t)
            E_t = _energy(kind, exps, sym_coeffs, disc, mid, half, a_t, grad_t, H_gn, H_c,
                          node_work, lanes)
            need = (_ARMIJO if fresh else _CHORD_DECREASE) * dec
            if not E_t <= E - need:
                if not fresh:  # the reused factor is too far off: refactor and retry
                    E = _refactor(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full,
                                  factor, recip, H_gn, H_c, node_work, istate)
                    fresh = True
                    dec_prev = np.inf
                    continue
                E_t = _backtrack(kind, exps, sym_coeffs, disc, mid, half, coef, step, E, dec,
                                 a_t, grad_t, H_gn, H_c, node_work, lanes)
                if not np.isfinite(E_t):
                    break  # no descent along the Newton direction: stop, not converged
            coef[:, :] = a_t
            grad_full[:] = grad_t
            E = E_t
            iterations += 1
            fresh = False
            dec_prev = dec
    istate[IST_ITERATIONS] = iterations
    istate[IST_TOTAL_FACTORIZATIONS] += istate[IST_FACTORIZATIONS]
    istate[IST_CONVERGED] = 1 if converged else 0
    _write_outputs(E, dec, grad_full[n:n + 12], out)
    return CODE_CONVERGED if converged else CODE_NOT_CONVERGED


@numba.njit(cache=True, inline="always")
def _begin(x_star, x, max_factor_age, mid, half, out, istate) -> None:
    """The curve's midpoint and half-difference of the endpoints, the endpoints into out,
    this solve's counters reset and the factor aged (dropped when older than
    max_factor_age solves)."""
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


@numba.njit(cache=True, inline="always")
def _trial_point(coef, step, alpha, a_t) -> None:
    """a_t <- coef + alpha step (step flat, index 6 k + alpha)."""
    for k in range(coef.shape[0]):
        for al in range(STATE_DIM):
            a_t[k, al] = coef[k, al] + alpha * step[STATE_DIM * k + al]


@numba.njit(cache=True, inline="always")
def _start_energy(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full, a_t, grad_t,
                  line_check, H_gn, H_c, node_work, istate, lanes) -> float:
    """Step 1 of the algorithm: E (and grad_full) at the warm start ``coef``, or at the
    straight line (coef and the factor reset) if the warm start left the region where W is
    positive definite or, with ``line_check``, if the line's energy is lower."""
    E = _energy(kind, exps, sym_coeffs, disc, mid, half, coef, grad_full, H_gn, H_c,
                node_work, lanes)
    warm = False
    for k in range(coef.shape[0]):
        for al in range(STATE_DIM):
            if coef[k, al] != 0.0:
                warm = True
    if warm and (line_check or not np.isfinite(E)):
        a_t[:, :] = 0.0
        E_line = _energy(kind, exps, sym_coeffs, disc, mid, half, a_t, grad_t, H_gn, H_c,
                         node_work, lanes)
        if E_line < E or not np.isfinite(E):
            coef[:, :] = 0.0
            grad_full[:] = grad_t
            E = E_line
            istate[IST_HAS_FACTOR] = 0
    return E


@numba.njit(cache=True, inline="always")
def _backtrack(kind, exps, sym_coeffs, disc, mid, half, coef, step, E, dec, a_t, grad_t,
               H_gn, H_c, node_work, lanes) -> float:
    """Armijo backtracking along ``step`` from coef (energy E, decrement dec): the energy
    at the first accepted a_t (grad_t filled there), or nan if none of the halvings is."""
    alpha = 1.0
    for _ in range(_MAX_HALVINGS):
        alpha *= 0.5
        _trial_point(coef, step, alpha, a_t)
        E_t = _energy(kind, exps, sym_coeffs, disc, mid, half, a_t, grad_t, H_gn, H_c,
                      node_work, lanes)
        if E_t <= E - _ARMIJO * alpha * dec:
            return E_t
    return np.nan


@numba.njit(cache=True, inline="always")
def _write_outputs(E, dec, grad_x, out) -> None:
    """Energy (inf when not finite), decrement and the endpoint partials grad_x (12,) into
    out; the tangents are left nan (:func:`write_tangents` fills them)."""
    out[OUT_ENERGY] = E if np.isfinite(E) else np.inf
    out[OUT_DECREMENT] = dec
    for al in range(12):
        out[OUT_DE_DX_STAR + al] = grad_x[al]
        out[OUT_GAMMA_S0 + al] = np.nan


__all__ = [
    "CODE_BAD_ENDPOINT", "CODE_CONVERGED", "CODE_NOT_CONVERGED", "CONTRACTION",
    "ISTATE_SIZE", "IST_CONVERGED", "IST_FACTORIZATIONS", "IST_FACTOR_AGE",
    "IST_FACTOR_EXACT", "IST_HAS_FACTOR", "IST_ITERATIONS", "IST_TOTAL_FACTORIZATIONS",
    "OUT_DECREMENT", "OUT_DE_DX", "OUT_DE_DX_STAR", "OUT_ENERGY", "OUT_GAMMA_S0",
    "OUT_GAMMA_S1", "OUT_SIZE", "OUT_X", "OUT_X_STAR", "STATE_DIM", "solve_geodesic_core",
    "solve_geodesic_kernel", "tangents_from_partials", "work_size", "write_tangents",
]
