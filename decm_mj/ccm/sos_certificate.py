"""The a posteriori certificate of an SOS solution, and its refinement.

An identity of :mod:`decm_mj.ccm.sos` states, for a polynomial matrix P(x) that is affine
in the decision vector z = [g; w_upper],

    P(x) = sum_i g_i(x) Z_i(x)^T Q_i Z_i(x) + R(x),   Z_i = z_i(x) (x) I_r,

where the Q_i are Gram matrices and R is what the numbers leave over. With mu_i the
smallest eigenvalue of Q_i, on K

    P(x) >= -( sum_i sup_K g_i max(0, -mu_i) sup_K |z_i|^2 + sup_K ||R(x)|| ) I = -err I,

whatever produced z and the Q_i (the constant part of R counts with its sign):
:func:`check_certificate` evaluates err in floating point with an allowance for its own
rounding. For the condition identities P = -C - margin I, so
C <= -(margin - err) I is proved when err < margin: the margin is the room the numerical
solution has for its errors.

A conic solver returns Gram matrices on the boundary of the PSD cone (the optimum is there),
with eigenvalues a little below zero and identities that hold to its tolerance only; how
little depends on the solver's path, and so on the CPU's floating-point kernels. When the
check fails, :func:`refine_certificate` keeps z (the metric) and looks for better Gram
matrices of the same identities:

1. recentre: per identity, with z fixed, maximize t subject to P - t I = sum_i g_i Z_i^T Q_i
   Z_i, Q_i >= 0 (a small SDP, one identity at a time): new Gram matrices, chosen for this
   identity alone, with the most slack the metric has (t* > 0: more than the margin; the
   residual t* I counts at its sign);
2. project: correct the Gram matrices by the smallest symmetric change that makes the
   identity's coefficients agree exactly (a least-squares solve), which takes R to rounding
   level at the price of moving the eigenvalues by at most the size of the change.

Every candidate (the solver's, projected, recentred, recentred and projected) is a valid
certificate of the same z; per identity the one with the smallest err is kept. Refinement
cannot create slack that the metric does not have: when the metric itself misses the margin
(the solver's z is inaccurate), the caller re-solves with a larger margin
(:func:`decm_mj.ccm.sos.synthesize_sos`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from decm_mj.ccm.normal_form import Exponent
from decm_mj.params import STATE_SET

_PHI_MAX = STATE_SET.upper[2]
_VX_MAX = STATE_SET.upper[3]
_EPS = float(np.finfo(float).eps)


@dataclass
class GramTerm:
    """One term g_i Z_i^T Q_i Z_i: multiplier name, monomial basis z_i, sup_K g_i and the
    sparse map vec_F(Q_i) -> normal-form coefficients (monomial, pair i <= j)."""

    name: str
    basis: list[Exponent]
    sup_multiplier: float
    coefficient_map: sp.csr_matrix


@dataclass
class Identity:
    """P(x) = sum of Gram terms, with P's coefficients = target @ z + offset.

    vertex: the (v_z, phidot) vertex (m/s, rad/s) of a condition identity (P = -C - margin
    I there; their errors decide ``certified``), None for the bounds on W.
    """

    name: str
    size: int
    monomials: list[Exponent]
    target: np.ndarray      # (n_mono * n_pairs, n_z)
    offset: np.ndarray      # (n_mono * n_pairs,)
    terms: list[GramTerm] = field(default_factory=list)
    vertex: tuple[float, float] | None = None

    @property
    def condition(self) -> bool:
        """True for a condition identity."""
        return self.vertex is not None


def monomial_sup(e: Exponent) -> float:
    """Upper bound of |s^a c^b v^k| on K (|s| <= sin(pi/3), c <= 1, |v| <= 2)."""
    a, _, k = e
    return float(np.sin(_PHI_MAX)) ** a * _VX_MAX ** k


def identity_coefficients(index: dict, r: int) -> np.ndarray:
    """Normal-form coefficients (monomial, pair i <= j) of the constant r x r identity."""
    iu, ju = np.triu_indices(r)
    out = np.zeros(len(index) * iu.size)
    for p, (i, j) in enumerate(zip(iu.tolist(), ju.tolist(), strict=True)):
        if i == j:
            out[index[(0, 0, 0)] * iu.size + p] = 1.0
    return out


def _symmetric(Q: np.ndarray) -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    return 0.5 * (Q + Q.T)


def identity_error(identity: Identity, z: np.ndarray, grams: list[np.ndarray]) -> dict:
    """err of one identity: P(x) >= -err I on K (see the module docstring), with its parts.

    R(x) = sum_m m(x) R_m over the normal-form monomials m; the constant one counts with the
    smallest eigenvalue of R_1 (its sign is known), the others with sup_K |m| ||R_m||_2:
    err_R = -mu_min(R_1) + sum_{m != 1} sup_K |m| ||R_m||_2. err may be negative: the
    identity then proves more than P >= 0 (a Gram representation of P - t I with t > 0).
    The Gram matrices are symmetrized first (the identity is a statement about their
    symmetric part). Rounding of this evaluation is bounded and added: the coefficient
    residual by gamma_n (|target| |z| + |offset| + sum_i |A_i| |vec Q_i|) entrywise, with
    gamma_n = n eps / (1 - n eps) and n the longest sum; each computed eigenvalue by
    N^2 eps ||Q_i||_F (a generous bound for LAPACK's symmetric eigensolver).
    """
    grams = [_symmetric(Q) for Q in grams]
    coef = identity.target @ z + identity.offset
    magnitude = np.abs(identity.target) @ np.abs(z) + np.abs(identity.offset)
    n_sum = identity.target.shape[1] + 1
    for term, Q in zip(identity.terms, grams, strict=True):
        q = Q.ravel(order="F")
        coef = coef - term.coefficient_map @ q
        magnitude = magnitude + abs(term.coefficient_map) @ np.abs(q)
        n_sum += int(term.coefficient_map.getnnz(axis=1).max(initial=0))
    gamma = n_sum * _EPS / (1.0 - n_sum * _EPS)
    n_pairs = identity.size * (identity.size + 1) // 2
    R = coef.reshape(len(identity.monomials), n_pairs)
    R_round = (gamma * magnitude).reshape(R.shape)
    iu, ju = np.triu_indices(identity.size)
    err_R = 0.0
    for m, e in enumerate(identity.monomials):
        Rm = np.zeros((identity.size, identity.size))
        if e == (0, 0, 0):
            Rm[iu, ju] = R[m]
            Rm[ju, iu] = R[m]
            # each entry may be off by R_round: the spectrum moves by at most its norm
            Em = np.zeros_like(Rm)
            Em[iu, ju] = R_round[m]
            Em[ju, iu] = R_round[m]
            mu = float(np.linalg.eigvalsh(Rm).min())
            err_R += -mu + float(np.linalg.norm(Em, 2)) \
                + identity.size ** 2 * _EPS * float(np.linalg.norm(Rm))
            continue
        Rm[iu, ju] = np.abs(R[m]) + R_round[m]
        Rm[ju, iu] = Rm[iu, ju]
        # ||R_m||_2 <= || |R_m| ||_2 (entrywise absolute values), and the rounding bound is
        # entrywise, so this bounds the exact residual's spectral norm
        err_R += monomial_sup(e) * float(np.linalg.norm(Rm, 2))
    err_Q = 0.0
    mu_min = np.inf
    for term, Q in zip(identity.terms, grams, strict=True):
        mu = float(np.linalg.eigvalsh(Q).min())
        mu_min = min(mu_min, mu)
        mu_lower = mu - Q.shape[0] ** 2 * _EPS * float(np.linalg.norm(Q))
        z_sup = sum(monomial_sup(e) ** 2 for e in term.basis)
        err_Q += term.sup_multiplier * max(0.0, -mu_lower) * z_sup
    return {"identity": identity.name, "error_bound": err_R + err_Q,
            "residual_bound": err_R, "gram_bound": err_Q,
            "residual_max": float(np.abs(R).max()), "gram_min_eig": mu_min}


def check_certificate(identities: list[Identity], z: np.ndarray,
                      grams: list[list[np.ndarray]], margin: float) -> dict:
    """A posteriori proof of each identity's matrix inequality from numerical values.

    For identity P(x) = sum_i g_i Z_i^T Q_i Z_i + R(x): on K,
    P(x) >= -(sum_i sup g_i max(0, -mu_min(Q_i)) sup |z_i|^2 + sup ||R(x)||_2) I = -err I
    (:func:`identity_error`, rounding of the evaluation included). The condition identities
    are P = -C - margin I, so C <= -(margin - err) I is proved when err < margin; the bound
    identities are proved (W >= w_lower I - err I, ...) up to err. Returns per identity err
    (and its residual and Gram parts), the smallest Gram eigenvalue and the largest residual
    coefficient, plus the overall ``condition_slack`` = margin - max err over the condition
    identities (the proved -C >= slack I, units of C: 1/s) and ``certified`` (slack > 0).
    """
    rows = [identity_error(ident, z, Qs) for ident, Qs in zip(identities, grams, strict=True)]
    cond_err = max(r["error_bound"] for r, ident in zip(rows, identities, strict=True)
                   if ident.condition)
    return {"identities": rows, "margin": margin, "condition_error_bound": cond_err,
            "condition_slack": margin - cond_err, "certified": bool(margin - cond_err > 0)}


def _symmetrized_map(identity: Identity) -> sp.csr_matrix:
    """[A_1 S_1, A_2 S_2, ...]: the identity's map of the stacked vec_F(Q_i) restricted to
    symmetric Q_i (S_i averages entry (p, q) with (q, p))."""
    blocks = []
    for term in identity.terms:
        N = len(term.basis) * identity.size
        A = term.coefficient_map.tocsc()
        p, q = np.divmod(np.arange(N * N), N)  # column c = q + p N holds Q[q, p]
        transpose = q * N + p
        blocks.append(0.5 * (A + A[:, transpose]))
    return sp.hstack(blocks).tocsr()


def project_grams(identity: Identity, z: np.ndarray,
                  grams: list[np.ndarray]) -> list[np.ndarray]:
    """The Gram matrices closest (Frobenius) to ``grams`` that satisfy the identity's
    coefficient equations exactly (up to rounding): Q + mat(A_s^T y) with A_s A_s^T y = r,
    the minimum-norm symmetric correction of the residual r (least squares on the small
    normal matrix, one step of iterative refinement)."""
    grams = [_symmetric(Q) for Q in grams]
    A = _symmetrized_map(identity)
    rows = np.flatnonzero(A.getnnz(axis=1) > 0)  # rows no Gram entry reaches stay as they are
    A = A[rows]
    normal = (A @ A.T).toarray()
    b = (identity.target @ z + identity.offset)[rows]
    q = np.concatenate([Q.ravel(order="F") for Q in grams])
    correction = np.zeros_like(q)
    for _ in range(2):
        r = b - A @ (q + correction)
        y, *_ = np.linalg.lstsq(normal, r, rcond=None)
        correction = correction + A.T @ y
    out, start = [], 0
    for Q in grams:
        n = Q.size
        out.append(_symmetric(Q + correction[start:start + n].reshape(Q.shape, order="F")))
        start += n
    return out


def recenter_grams(identity: Identity, z: np.ndarray, tolerance: float,
                   max_iter: int) -> tuple[list[np.ndarray], float] | None:
    """Gram matrices of the identity with z fixed: maximize t subject to P - t I =
    sum_i g_i Z_i^T Q_i Z_i, Q_i >= 0 (a small SDP; t <= 1 keeps it bounded). t* is the
    slack this z really has beyond the identity's margin (negative: it misses the margin by
    that much); the Q_i are a Gram representation of P with residual t* I, which
    :func:`identity_error` counts at its sign. Returns (grams, t*) or None when the solver
    gives no usable point (the check decides about whatever it returns)."""
    import cvxpy as cp

    from decm_mj.ccm.problem import SynthesisError, solve_clarabel

    b = identity.target @ z + identity.offset
    eye = identity_coefficients({e: n for n, e in enumerate(identity.monomials)},
                                identity.size)
    t = cp.Variable()
    grams = [cp.Variable((len(term.basis) * identity.size,) * 2, PSD=True)
             for term in identity.terms]
    rhs = sum(term.coefficient_map @ cp.vec(Q, order="F")
              for term, Q in zip(identity.terms, grams, strict=True))
    rows = np.flatnonzero(np.any(
        [term.coefficient_map.getnnz(axis=1) > 0 for term in identity.terms], axis=0))
    problem = cp.Problem(cp.Maximize(t), [rhs[rows] == (b - t * eye)[rows], t <= 1.0])
    try:
        solve_clarabel(problem, tolerance, max_iter, f"recentring {identity.name}",
                       accept_inaccurate=True)
    except (SynthesisError, ValueError):
        return None
    if t.value is None:
        return None
    return [np.asarray(Q.value, dtype=float) for Q in grams], float(t.value)


def refine_certificate(identities: list[Identity], z: np.ndarray,
                       grams: list[list[np.ndarray]], margin: float, tolerance: float,
                       max_iter: int) -> tuple[list[list[np.ndarray]], dict]:
    """Better Gram matrices for the same z: each condition identity whose error bound is
    at least margin / 2 gets the candidate with the smallest one (the solver's, projected,
    recentred, recentred and projected); the others keep theirs. Returns the Gram matrices
    with their :func:`check_certificate` report, which also holds ``refinement``: per
    refined identity the error bound before and after, the candidate kept and t*."""
    best: list[list[np.ndarray]] = []
    steps = []
    for ident, Qs in zip(identities, grams, strict=True):
        candidates = {"solver": [_symmetric(Q) for Q in Qs]}
        before = identity_error(ident, z, candidates["solver"])["error_bound"]
        if not ident.condition or before < 0.5 * margin:
            best.append(candidates["solver"])
            continue
        candidates["projected"] = project_grams(ident, z, candidates["solver"])
        recentred = recenter_grams(ident, z, tolerance, max_iter)
        t_star = None
        if recentred is not None:
            candidates["recentred"], t_star = recentred
            candidates["recentred+projected"] = project_grams(ident, z, recentred[0])
        errors = {k: identity_error(ident, z, v)["error_bound"]
                  for k, v in candidates.items()}
        kept = min(errors, key=errors.get)
        best.append(candidates[kept])
        steps.append({"identity": ident.name, "error_bound_before": before,
                      "error_bound_after": errors[kept], "kept": kept, "t_star": t_star})
    report = check_certificate(identities, z, best, margin)
    report["refinement"] = steps
    return best, report
