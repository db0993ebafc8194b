"""Certified CCM synthesis by matrix sum-of-squares on the exact state set (the default).

Unknowns: W(x) = sum_k h_k C_k with trig features h_k = s^a c^b v^k (s = sin phi,
c = cos phi, v = v_x, b <= 1) and the scalar w_upper. The set of (phi, v_x) is described
exactly by the semialgebraic set

    K = { (s, c, v) : s^2 + c^2 = 1,  g_1 = c - 1/2 >= 0,  g_2 = 1 - (v/2)^2 >= 0 },

(c >= 1/2 on the circle is |phi| <= pi/3). With the reduction of
:mod:`decm_mj.ccm.condition`, the condition on X is C <= 0 on K at the four (v_z, phidot)
vertices. For trig features C(s, c, v) is a matrix polynomial (degree deg W + 2). Each
matrix inequality P(x) >= 0 on K is certified by the identity, exact in normal form
(so modulo s^2 + c^2 - 1, :mod:`decm_mj.ccm.normal_form`),

    P = Z_0^T Q_0 Z_0 + g_1 Z_1^T Q_1 Z_1 + g_2 Z_2^T Q_2 Z_2,   Q_i >= 0,

with Z_i = z_i(x) (x) I_r the monomial vectors (matrix S-procedure multipliers). The
identities are the sparse linear equalities "normal-form coefficients of both sides agree".
Certified are

    -C(x) - margin I >= 0 (4 x 4, per vertex),  W - w_lower I >= 0,  w_upper I - W >= 0,

and w_upper is minimized (w_lower fixed: the problem is homogeneous in W). The polynomial
coefficients of C are obtained from :func:`decm_mj.ccm.condition.condition_basis` (the one
written form of the condition) by exact interpolation in the normal-form basis, checked at
fresh points.

After the solve the certificate is re-checked a posteriori (:func:`check_certificate`):
with the numerical Gram matrices Q_i (smallest eigenvalue mu_i, possibly slightly negative)
and the coefficient residual R(x) of each identity, P(x) >= (-sum_i sup_K g_i |mu_i^-|
|z_i|^2 - sup_K ||R(x)||) I on K, so -C <= -(margin - error) I is proved when the error
bound is below the margin.

By default W is restricted to be mirror-symmetric (:func:`decm_mj.ccm.problem.mirror_allowed`),
which is exact and halves the vertices. The program is bounded by a cap on the condition
number; when Clarabel cannot solve it, an elastic copy (minimize t with -C - margin I + t I
SOS) decides whether the request is infeasible (t* > margin: SynthesisInfeasibleError with
the violation) or the solver failed (SynthesisError). Trig degree 2, lambda = 0.8:
condition number 127.27, about 3 s of Clarabel on this machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from decm_mj.ccm.condition import PERP_DIM, VERTICES, condition_basis, feature_time_derivatives
from decm_mj.ccm.metric import Metric
from decm_mj.ccm.normal_form import Exponent, Poly, fit_normal_form, multiply, normal_monomials
from decm_mj.ccm.problem import (
    N_SYM,
    SynthesisError,
    SynthesisInfeasibleError,
    build_metric,
    check_positive,
    check_rate,
    feature_exponents,
    mirror_allowed,
    solve_clarabel,
)
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, STATE_SET

_PHI_MAX = STATE_SET.upper[2]
_VX_MAX = STATE_SET.upper[3]
#: The localizing polynomials of K in normal form, and their suprema on K.
_G1: Poly = {(0, 1, 0): 1.0, (0, 0, 0): -float(np.cos(_PHI_MAX))}
_G2: Poly = {(0, 0, 0): 1.0, (0, 0, 2): -1.0 / _VX_MAX**2}
_ONE: Poly = {(0, 0, 0): 1.0}
_MULTIPLIERS: tuple[tuple[str, Poly, int, float], ...] = (
    # name, polynomial, degree, sup on K
    ("sigma0", _ONE, 0, 1.0),
    ("sigma_cos", _G1, 1, 1.0 - float(np.cos(_PHI_MAX))),
    ("sigma_vx", _G2, 2, 1.0),
)


@dataclass(frozen=True)
class SosSettings:
    """Settings of the SOS synthesis.

    rate: lambda (1/s); degree: total degree of the trig features; w_lower: fixed lower
    bound of W; margin: certified -C >= margin I (units of C, 1/s) to absorb solver
    round-off; tolerance, max_iter: Clarabel's gap/feasibility tolerance and iteration cap;
    mirror_symmetric: impose the plant's mirror symmetry on W and certify two vertices
    instead of four (exact, see :func:`mirror_allowed`); max_condition_number: a cap on
    w_upper / w_lower that makes the program bounded, so that a rate with no metric in the
    family is detected as infeasible instead of w_upper drifting to infinity;
    smooth_condition_number: if set, a second stage keeps every certificate, allows
    w_upper / w_lower up to this value (at least the optimum of the first stage) and
    minimizes the sum of squares of the non-constant coefficients: a flatter metric (the
    geodesics bend less), at a slightly larger condition number.
    """

    rate: float = 0.8
    degree: int = 2
    w_lower: float = 0.01
    margin: float = 1e-6
    tolerance: float = 1e-9
    max_iter: int = 400
    mirror_symmetric: bool = True
    max_condition_number: float = 1e4
    smooth_condition_number: float | None = None

    def __post_init__(self) -> None:
        check_rate(self.rate)
        feature_exponents("trig", self.degree)
        check_positive("w_lower", self.w_lower)
        check_positive("margin", self.margin)
        check_positive("tolerance", self.tolerance)
        if not check_positive("max_condition_number", self.max_condition_number) > 1:
            raise ValueError(
                f"max_condition_number must exceed 1, got {self.max_condition_number!r}")
        if self.smooth_condition_number is not None and not (
                check_positive("smooth_condition_number", self.smooth_condition_number) > 1):
            raise ValueError(f"smooth_condition_number must exceed 1, got "
                             f"{self.smooth_condition_number!r}")
        if not (isinstance(self.max_iter, int) and self.max_iter > 0):
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")


def _pairs(r: int) -> list[tuple[int, int]]:
    iu, ju = np.triu_indices(r)
    return list(zip(iu.tolist(), ju.tolist(), strict=True))


def _monomial_sup(e: Exponent) -> float:
    """Upper bound of |s^a c^b v^k| on K (|s| <= sin(pi/3), c <= 1, |v| <= 2)."""
    a, _, k = e
    return float(np.sin(_PHI_MAX)) ** a * _VX_MAX ** k


@dataclass
class _GramTerm:
    name: str
    basis: list[Exponent]
    sup_multiplier: float
    coefficient_map: sp.csr_matrix  # vec_F(Q) -> normal-form coefficients of g Z^T Q Z


@dataclass
class _Identity:
    """P(x) = sum of Gram terms, with P's coefficients = target @ [g; w_upper] + offset."""

    name: str
    size: int
    monomials: list[Exponent]
    target: np.ndarray      # (n_mono * n_pairs, n_g + 1)
    offset: np.ndarray      # (n_mono * n_pairs,)
    terms: list[_GramTerm] = field(default_factory=list)


def _gram_map(basis: list[Exponent], multiplier: Poly, index: dict, r: int) -> sp.csr_matrix:
    """Sparse map vec_F(Q) -> coefficients (monomial, pair) of multiplier * (z(x)I)^T Q (z(x)I)."""
    pairs = _pairs(r)
    n_rows = len(index) * len(pairs)
    N = len(basis) * r
    rows, cols, vals = [], [], []
    for al, ea in enumerate(basis):
        for be, eb in enumerate(basis):
            prod = multiply(multiply({ea: 1.0}, {eb: 1.0}), multiplier)
            for mono, coef in prod.items():
                if mono not in index:
                    raise SynthesisError(f"internal: monomial {mono} outside the degree bound")
                for p, (i, j) in enumerate(pairs):
                    rows.append(index[mono] * len(pairs) + p)
                    cols.append((al * r + i) + (be * r + j) * N)
                    vals.append(coef)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_rows, N * N))


def _identity_coefficients(index: dict, r: int) -> np.ndarray:
    pairs = _pairs(r)
    out = np.zeros(len(index) * len(pairs))
    for p, (i, j) in enumerate(pairs):
        if i == j:
            out[index[(0, 0, 0)] * len(pairs) + p] = 1.0
    return out


def _add_terms(identity: _Identity) -> None:
    D = max(sum(e) for e in identity.monomials)
    index = {e: n for n, e in enumerate(identity.monomials)}
    for name, poly, deg, sup in _MULTIPLIERS:
        half = (D - deg) // 2
        if half < 0:
            continue
        basis = normal_monomials(half)
        identity.terms.append(_GramTerm(name, basis, sup,
                                        _gram_map(basis, poly, index, identity.size)))


def condition_polynomials(exponents: np.ndarray, rate: float, vertex: tuple[float, float],
                          monomials: list[Exponent], model: PlanarQuadrotor,
                          ) -> tuple[np.ndarray, float]:
    """Coefficients of C at one (v_z, phidot) vertex as a linear map of g.

    Returns (n_mono * 10, K * 21) with rows (monomial, pair i <= j of 4 x 4) and the
    relative interpolation residual.
    """
    vz, w = vertex
    K = exponents.shape[0]
    pairs = np.array(_pairs(PERP_DIM))

    def values(phi, vx):
        x = np.zeros((phi.size, STATE_DIM))
        x[:, 2], x[:, 3], x[:, 4], x[:, 5] = phi, vx, vz, w
        h, h_dot = feature_time_derivatives("trig", exponents, x, model)
        Cb = condition_basis(h, h_dot, model.dfdx(x), rate)  # (N, K, 21, 4, 4)
        return Cb[..., pairs[:, 0], pairs[:, 1]]  # (N, K, 21, 10)

    coef, residual = fit_normal_form(values, monomials)  # (n_mono, K, 21, 10)
    coef = coef.transpose(0, 3, 1, 2).reshape(len(monomials) * len(pairs), K * N_SYM)
    scale = np.abs(coef).max()
    coef[np.abs(coef) < 1e-12 * scale] = 0.0  # interpolation noise on structural zeros
    return coef, residual


def _metric_coefficient_map(exponents: np.ndarray, index: dict) -> np.ndarray:
    """Coefficients (monomial, pair of 6 x 6) of W as a linear map of g (features are
    normal-form monomials, so the map is a selection)."""
    K = exponents.shape[0]
    out = np.zeros((len(index) * N_SYM, K * N_SYM))
    for k, e in enumerate(map(tuple, exponents.tolist())):
        for p in range(N_SYM):
            out[index[e] * N_SYM + p, k * N_SYM + p] = 1.0
    return out


def build_identities(settings: SosSettings, model: PlanarQuadrotor | None = None,
                     ) -> tuple[np.ndarray, list[_Identity], float]:
    """The SOS identities of the problem: features, identities, worst fit residual."""
    model = model or PlanarQuadrotor()
    exps = feature_exponents("trig", settings.degree)
    d = settings.degree
    deg_C = d + 2
    mono_C = normal_monomials(deg_C + deg_C % 2)
    identities: list[_Identity] = []
    fit_residual = 0.0
    vertices = [v for v in VERTICES if v[1] > 0] if settings.mirror_symmetric else VERTICES
    for vz, w in vertices:
        L, res = condition_polynomials(exps, settings.rate, (vz, w), mono_C, model)
        fit_residual = max(fit_residual, res)
        index = {e: n for n, e in enumerate(mono_C)}
        target = np.hstack([-L, np.zeros((L.shape[0], 1))])  # -C as a map of [g; w_upper]
        offset = -settings.margin * _identity_coefficients(index, PERP_DIM)
        ident = _Identity(f"condition(vz={vz:+g}, phidot={w:+.4f})", PERP_DIM, mono_C,
                          target, offset)
        _add_terms(ident)
        identities.append(ident)
    mono_W = normal_monomials(d + d % 2)
    index_W = {e: n for n, e in enumerate(mono_W)}
    LW = _metric_coefficient_map(exps, index_W)
    eye = _identity_coefficients(index_W, STATE_DIM)
    lower = _Identity("W - w_lower I", STATE_DIM, mono_W,
                      np.hstack([LW, np.zeros((LW.shape[0], 1))]), -settings.w_lower * eye)
    upper = _Identity("w_upper I - W", STATE_DIM, mono_W,
                      np.hstack([-LW, eye[:, None]]), np.zeros_like(eye))
    for ident in (lower, upper):
        _add_terms(ident)
        identities.append(ident)
    return exps, identities, fit_residual


@dataclass(frozen=True)
class SosResult:
    """A certified metric with its solver report and a posteriori certificate check.

    identities, solution ([g; w_upper], (K * 21 + 1,)) and gram_values (per identity, the
    Gram matrices) allow re-checking the certificate with :func:`check_certificate`.
    """

    metric: Metric
    setup_time_s: float
    solve_time_s: float
    wall_time_s: float
    certificate: dict
    problem_size: dict
    identities: list = field(default_factory=list, repr=False, compare=False)
    solution: np.ndarray | None = field(default=None, repr=False, compare=False)
    gram_values: list = field(default_factory=list, repr=False, compare=False)


def check_certificate(identities: list[_Identity], z: np.ndarray,
                      grams: list[list[np.ndarray]], margin: float) -> dict:
    """A posteriori proof of each identity's matrix inequality from numerical values.

    For identity P(x) = sum_i g_i Z_i^T Q_i Z_i + R(x): on K,
    P(x) >= -(sum_i sup g_i max(0, -mu_min(Q_i)) sup |z_i|^2 + sup ||R(x)||_2) I = -err I.
    The condition identities are P = -C - margin I, so C <= -(margin - err) I is proved
    when err < margin; the bound identities are proved (W >= w_lower I - err I, ...) up to
    err. Returns per identity err, the smallest Gram eigenvalue and the largest residual
    coefficient, plus the overall ``condition_slack`` = margin - max err over the
    condition identities and ``certified`` (slack > 0).
    """
    rows = []
    for ident, Qs in zip(identities, grams, strict=True):
        coef = ident.target @ z + ident.offset
        for term, Q in zip(ident.terms, Qs, strict=True):
            coef = coef - term.coefficient_map @ Q.ravel(order="F")
        n_pairs = ident.size * (ident.size + 1) // 2
        R = coef.reshape(len(ident.monomials), n_pairs)
        iu, ju = np.triu_indices(ident.size)
        err_R = 0.0
        for m, e in enumerate(ident.monomials):
            Rm = np.zeros((ident.size, ident.size))
            Rm[iu, ju] = R[m]
            Rm[ju, iu] = R[m]
            err_R += _monomial_sup(e) * float(np.linalg.norm(Rm, 2))
        err_Q = 0.0
        mu_min = np.inf
        for term, Q in zip(ident.terms, Qs, strict=True):
            mu = float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min())
            mu_min = min(mu_min, mu)
            z_sup = sum(_monomial_sup(e) ** 2 for e in term.basis)
            err_Q += term.sup_multiplier * max(0.0, -mu) * z_sup
        rows.append({"identity": ident.name, "error_bound": err_R + err_Q,
                     "residual_max": float(np.abs(R).max()), "gram_min_eig": mu_min})
    cond_err = max(r["error_bound"] for r in rows if r["identity"].startswith("condition"))
    return {"identities": rows, "margin": margin, "condition_error_bound": cond_err,
            "condition_slack": margin - cond_err, "certified": bool(margin - cond_err > 0)}


def _build_program(identities: list[_Identity], keep_z: np.ndarray, settings: SosSettings,
                   elastic: bool, smooth: tuple[np.ndarray, float] | None = None):
    """The cvxpy program: returns (problem, free coefficients, Gram variables, elastic t).

    Default: minimize w_upper. elastic=True (the infeasibility diagnostic): minimize t
    subject to -C - margin I + t I SOS and w_upper within the cap; always feasible and
    bounded, so its optimum t* > 0 measures by how much the request is infeasible.
    smooth=(indices, cap): minimize the sum of squares of the free coefficients at those
    indices subject to w_upper <= cap.
    """
    import cvxpy as cp

    z_free = cp.Variable(int(keep_z.sum()))  # the allowed coefficients and w_upper
    t = cp.Variable() if elastic else None
    constraints = []
    grams: list[list] = []
    for ident in identities:
        Qs = [cp.Variable((len(term.basis) * ident.size,) * 2, PSD=True)
              for term in ident.terms]
        grams.append(Qs)
        rhs = sum(term.coefficient_map @ cp.vec(Q, order="F")
                  for term, Q in zip(ident.terms, Qs, strict=True))
        active = np.any(ident.target != 0, axis=1) | (ident.offset != 0)
        for term in ident.terms:
            active |= term.coefficient_map.getnnz(axis=1) > 0
        keep = np.flatnonzero(active)  # rows that are 0 == 0 identically are dropped
        lhs = sp.csr_matrix(ident.target[:, keep_z]) @ z_free + ident.offset
        if elastic and ident.name.startswith("condition"):
            lhs = lhs + t * _identity_coefficients(
                {e: n for n, e in enumerate(ident.monomials)}, ident.size)
        constraints.append(lhs[keep] == rhs[keep])
    if smooth is None:
        constraints.append(z_free[-1] <= settings.max_condition_number * settings.w_lower)
        objective = t if elastic else z_free[-1]
    else:
        constraints.append(z_free[-1] <= smooth[1])
        objective = cp.sum_squares(z_free[smooth[0]])
    problem = cp.Problem(cp.Minimize(objective), constraints)
    return problem, z_free, grams, t


def synthesize_sos(settings: SosSettings | None = None,
                   model: PlanarQuadrotor | None = None) -> SosResult:
    """Solve the SOS program and check its certificate.

    Raises SynthesisInfeasibleError if no metric of the family satisfies the request (the
    elastic diagnostic of :func:`_build_program` then reports the smallest violation),
    SynthesisError if the solver fails or the a posteriori certificate does not hold.
    """
    settings = settings or SosSettings()
    model = model or PlanarQuadrotor()
    t_start = time.perf_counter()
    exps, identities, fit_residual = build_identities(settings, model)
    if fit_residual > 1e-9:
        raise SynthesisError(
            f"internal: condition is not a polynomial of the assumed degree "
            f"(interpolation residual {fit_residual:.2e})")
    n_g = exps.shape[0] * N_SYM
    keep_z = np.append(mirror_allowed(exps) if settings.mirror_symmetric
                       else np.ones(n_g, bool), True)
    problem, z_free, grams, _ = _build_program(identities, keep_z, settings, elastic=False)
    t_built = time.perf_counter()
    what = (f"SOS synthesis of a metric with rate {settings.rate:g}, trig degree "
            f"{settings.degree}, condition number <= {settings.max_condition_number:g}")
    try:
        report = solve_clarabel(problem, settings.tolerance, settings.max_iter, what,
                                accept_inaccurate=True)
    except SynthesisError as exc:
        _diagnose_infeasibility(identities, keep_z, settings, what, exc)
        raise
    z_val, gram_vals, certificate = _certified_solution(
        identities, keep_z, z_free, grams, settings, report, fit_residual, what)
    min_condition_number = float(z_val[n_g]) / settings.w_lower
    meta = {"method": "sos", "degree": settings.degree, "margin": settings.margin,
            "mirror_symmetric": settings.mirror_symmetric,
            "min_condition_number": min_condition_number}
    if settings.smooth_condition_number is not None:
        cap = settings.smooth_condition_number
        if cap < min_condition_number:
            raise SynthesisInfeasibleError(
                f"{what}: smooth_condition_number {cap:g} is below the smallest achievable "
                f"condition number {min_condition_number:.4f}")
        feature_of = np.repeat(np.arange(exps.shape[0]), N_SYM)[keep_z[:-1]]
        nonconstant = np.flatnonzero(exps[feature_of].sum(axis=1) > 0)
        problem, z_free, grams, _ = _build_program(
            identities, keep_z, settings, elastic=False,
            smooth=(nonconstant, cap * settings.w_lower))
        what_smooth = f"{what} (smoothing stage, condition number <= {cap:g})"
        stage1_time = report.solve_time_s
        report = solve_clarabel(problem, settings.tolerance, settings.max_iter, what_smooth,
                                accept_inaccurate=True)
        report = replace(report, solve_time_s=report.solve_time_s + stage1_time)
        z_val, gram_vals, certificate = _certified_solution(
            identities, keep_z, z_free, grams, settings, report, fit_residual, what_smooth)
        meta["smooth_condition_number"] = cap
    w_upper = float(z_val[n_g])
    metric = build_metric("trig", exps, z_val[:n_g], settings.rate, settings.w_lower, w_upper,
                          meta)
    wall = time.perf_counter() - t_start
    size = {"n_coefficients": int(keep_z.sum()) - 1,
            "psd_blocks": [Q.shape[0] for Qs in grams for Q in Qs],
            "equalities": int(sum(c.size for c in problem.constraints[:-1])),
            "iterations": report.solver_stats.get("iterations")}
    return SosResult(metric, setup_time_s=t_built - t_start + report.setup_time_s,
                     solve_time_s=report.solve_time_s, wall_time_s=wall,
                     certificate=certificate, problem_size=size, identities=identities,
                     solution=z_val, gram_values=gram_vals)


def _certified_solution(identities, keep_z, z_free, grams, settings: SosSettings, report,
                        fit_residual: float, what: str):
    """The solution vector, Gram values and certificate check; SynthesisError if the
    a posteriori certificate does not hold."""
    z_val = np.zeros(keep_z.size)
    z_val[keep_z] = z_free.value
    gram_vals = [[np.asarray(Q.value, dtype=float) for Q in Qs] for Qs in grams]
    certificate = check_certificate(identities, z_val, gram_vals, settings.margin)
    certificate["fit_residual"] = fit_residual
    certificate["solver_status"] = report.status
    if not certificate["certified"]:
        raise SynthesisError(
            f"{what}: a posteriori certificate failed (error bound "
            f"{certificate['condition_error_bound']:.3e} >= margin {settings.margin:.1e}, "
            f"solver status {report.status!r}); tighten the tolerance or raise the margin")
    return z_val, gram_vals, certificate


def _diagnose_infeasibility(identities, keep_z, settings: SosSettings, what: str,
                            cause: Exception) -> None:
    """After a failed solve: raise SynthesisInfeasibleError if the elastic program shows
    that the condition cannot be met (t* > margin); return otherwise."""
    problem, _, _, t = _build_program(identities, keep_z, settings, elastic=True)
    try:
        solve_clarabel(problem, settings.tolerance, settings.max_iter,
                       f"{what} (infeasibility diagnostic)", accept_inaccurate=True)
    except SynthesisError:
        return
    violation = float(t.value)
    if violation > settings.margin:
        raise SynthesisInfeasibleError(
            f"{what} is infeasible: the best metric of the family violates the condition by "
            f"{violation:.3e} (largest eigenvalue of C + margin I); lower the rate, raise the "
            f"degree or the condition-number cap") from cause
