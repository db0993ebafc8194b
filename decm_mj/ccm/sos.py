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

After the solve the certificate is re-checked a posteriori
(:func:`decm_mj.ccm.sos_certificate.check_certificate`): with the numerical Gram matrices
Q_i (smallest eigenvalue mu_i, possibly slightly negative) and the coefficient residual R(x)
of each identity, P(x) >= (-sum_i sup_K g_i |mu_i^-| |z_i|^2 - sup_K ||R(x)||) I on K, so
C <= -(margin - error) I is proved when the error bound is below the margin. How small the
error is depends on the solver's path (and so on the CPU's floating-point kernels); when
the check fails, the stage is refined until it holds:

1. the Gram matrices of the solver's metric are refined (recentred: the most slack this
   metric has, and projected onto the identities exactly,
   :func:`decm_mj.ccm.sos_certificate.refine_certificate`);
2. if the metric itself has too little slack for that, the stage is solved again with the
   margin derived from the error the check found (3 x the error bound), up to
   ``max_margin``; past it, SynthesisError names the settings to change.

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
from typing import Any

import numpy as np
import scipy.sparse as sp

from decm_mj.ccm.condition import PERP_DIM, VERTICES, condition_basis, feature_time_derivatives
from decm_mj.ccm.metric import Metric
from decm_mj.ccm.names import SOS_DEFAULTS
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
from decm_mj.ccm.sos_certificate import (
    GramTerm,
    Identity,
    check_certificate,
    identity_coefficients,
    refine_certificate,
)
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, STATE_SET

__all__ = ["SosResult", "SosSettings", "build_identities", "check_certificate",
           "synthesize_sos", "with_margin"]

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
    bound of W; margin: the program imposes -C >= margin I (units of C, 1/s), the room the
    numerical solution has for its errors (the certificate proves -C >= (margin - error) I);
    max_margin: the largest margin (1/s) a stage may be re-solved with when the certificate
    at the smaller one fails (each 1e-4 of margin costs about 0.19 in condition number at
    the defaults); tolerance, max_iter: Clarabel's gap/feasibility tolerance (dimensionless)
    and iteration cap;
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
    margin: float = SOS_DEFAULTS.margin
    max_margin: float = SOS_DEFAULTS.max_margin
    tolerance: float = SOS_DEFAULTS.tolerance
    max_iter: int = 400
    mirror_symmetric: bool = True
    max_condition_number: float = SOS_DEFAULTS.max_condition_number
    smooth_condition_number: float | None = None

    def __post_init__(self) -> None:
        check_rate(self.rate)
        feature_exponents("trig", self.degree)
        check_positive("w_lower", self.w_lower)
        check_positive("margin", self.margin)
        if not check_positive("max_margin", self.max_margin) >= self.margin:
            raise ValueError(f"max_margin must be at least margin ({self.margin!r}), got "
                             f"{self.max_margin!r}")
        check_positive("tolerance", self.tolerance)
        if not self.tolerance < 1:
            raise ValueError(f"tolerance must be below 1, got {self.tolerance!r}")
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


def _add_terms(identity: Identity) -> None:
    D = max(sum(e) for e in identity.monomials)
    index = {e: n for n, e in enumerate(identity.monomials)}
    for name, poly, deg, sup in _MULTIPLIERS:
        half = (D - deg) // 2
        if half < 0:
            continue
        basis = normal_monomials(half)
        identity.terms.append(GramTerm(name, basis, sup,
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
                     ) -> tuple[np.ndarray, list[Identity], float]:
    """The SOS identities of the problem: features, identities, worst fit residual."""
    model = model or PlanarQuadrotor()
    exps = feature_exponents("trig", settings.degree)
    d = settings.degree
    deg_C = d + 2
    mono_C = normal_monomials(deg_C + deg_C % 2)
    identities: list[Identity] = []
    fit_residual = 0.0
    vertices = [v for v in VERTICES if v[1] > 0] if settings.mirror_symmetric else VERTICES
    for vz, w in vertices:
        L, res = condition_polynomials(exps, settings.rate, (vz, w), mono_C, model)
        fit_residual = max(fit_residual, res)
        index = {e: n for n, e in enumerate(mono_C)}
        target = np.hstack([-L, np.zeros((L.shape[0], 1))])  # -C as a map of [g; w_upper]
        offset = -settings.margin * identity_coefficients(index, PERP_DIM)
        ident = Identity(f"condition(vz={vz:+g}, phidot={w:+.4f})", PERP_DIM, mono_C,
                         target, offset, vertex=(vz, w))
        _add_terms(ident)
        identities.append(ident)
    mono_W = normal_monomials(d + d % 2)
    index_W = {e: n for n, e in enumerate(mono_W)}
    LW = _metric_coefficient_map(exps, index_W)
    eye = identity_coefficients(index_W, STATE_DIM)
    lower = Identity("W - w_lower I", STATE_DIM, mono_W,
                     np.hstack([LW, np.zeros((LW.shape[0], 1))]), -settings.w_lower * eye)
    upper = Identity("w_upper I - W", STATE_DIM, mono_W,
                     np.hstack([-LW, eye[:, None]]), np.zeros_like(eye))
    for ident in (lower, upper):
        _add_terms(ident)
        identities.append(ident)
    return exps, identities, fit_residual


def with_margin(identities: list[Identity], margin: float) -> list[Identity]:
    """The identities with the condition ones at another margin (P = -C - margin I)."""
    out = []
    for ident in identities:
        if ident.condition:
            index = {e: n for n, e in enumerate(ident.monomials)}
            ident = replace(ident, offset=-margin * identity_coefficients(index, ident.size))
        out.append(ident)
    return out


@dataclass(frozen=True)
class SosResult:
    """A certified metric with its solver report and a posteriori certificate check.

    identities (at the margin of the certificate, ``certificate["margin"]``), solution
    ([g; w_upper], (K * 21 + 1,)) and gram_values (per identity, the Gram matrices, refined
    if the check needed it) allow re-checking the certificate with :func:`check_certificate`.
    ``certificate["attempts"]`` lists each solve of the last stage: margin, solver status,
    error bound of the solver's Gram matrices and after refinement, times (s).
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


def _build_program(identities: list[Identity], keep_z: np.ndarray, settings: SosSettings,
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
        if elastic and ident.condition:
            lhs = lhs + t * identity_coefficients(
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
    """Solve the SOS program and certify its solution, refining it until the certificate
    holds (see the module docstring).

    Raises SynthesisInfeasibleError if no metric of the family satisfies the request (the
    elastic diagnostic of :func:`_build_program` then reports the smallest violation),
    SynthesisError if the solver fails or no margin up to ``max_margin`` gives a certificate.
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
    t_built = time.perf_counter()
    what = (f"SOS synthesis of a metric with rate {settings.rate:g}, trig degree "
            f"{settings.degree}, condition number <= {settings.max_condition_number:g}")
    stage = _certified_stage(identities, keep_z, settings, what)
    stage1_attempts = stage.certificate["attempts"]
    min_condition_number = float(stage.z[n_g]) / settings.w_lower
    meta = {"method": "sos", "degree": settings.degree, "margin": settings.margin,
            "max_margin": settings.max_margin, "mirror_symmetric": settings.mirror_symmetric,
            "min_condition_number": min_condition_number,
            "min_condition_number_margin": stage.margin}
    solve_time = stage.solve_time_s
    if settings.smooth_condition_number is not None:
        cap = settings.smooth_condition_number
        if cap < min_condition_number:
            raise SynthesisInfeasibleError(
                f"{what}: smooth_condition_number {cap:g} is below the smallest achievable "
                f"condition number {min_condition_number:.4f}",
                remedies=(("raise", "smooth_condition_number"),))
        feature_of = np.repeat(np.arange(exps.shape[0]), N_SYM)[keep_z[:-1]]
        nonconstant = np.flatnonzero(exps[feature_of].sum(axis=1) > 0)
        stage = _certified_stage(identities, keep_z, settings,
                                 f"{what} (smoothing stage, condition number <= {cap:g})",
                                 smooth=(nonconstant, cap * settings.w_lower))
        solve_time += stage.solve_time_s
        meta["smooth_condition_number"] = cap
    certificate = {**stage.certificate, "fit_residual": fit_residual}
    if settings.smooth_condition_number is not None:
        certificate["stage1_attempts"] = stage1_attempts
    meta["certified_margin"] = stage.margin
    w_upper = float(stage.z[n_g])
    metric = build_metric("trig", exps, stage.z[:n_g], settings.rate, settings.w_lower,
                          w_upper, meta)
    wall = time.perf_counter() - t_start
    size = {**stage.problem_size, "iterations": stage.report.solver_stats.get("iterations")}
    return SosResult(metric, setup_time_s=t_built - t_start + stage.report.setup_time_s,
                     solve_time_s=solve_time, wall_time_s=wall,
                     certificate=certificate, problem_size=size,
                     identities=with_margin(identities, stage.margin), solution=stage.z,
                     gram_values=stage.grams)


@dataclass(frozen=True)
class _Stage:
    """A certified solution of one stage: z, refined Gram values, the margin of its
    identities, its certificate (with ``attempts``), the last solver report, the total
    solve time of its attempts (s) and the program's size."""

    z: np.ndarray
    grams: list
    margin: float
    certificate: dict
    report: Any
    solve_time_s: float
    problem_size: dict


def _solution_values(keep_z: np.ndarray, z_free, grams) -> tuple[np.ndarray, list]:
    """The solver's values: z ([g; w_upper], zeros where the mirror symmetry forbids a
    coefficient) and the Gram matrices per identity."""
    z_val = np.zeros(keep_z.size)
    z_val[keep_z] = z_free.value
    return z_val, [[np.asarray(Q.value, dtype=float) for Q in Qs] for Qs in grams]


def _certified_stage(identities: list[Identity], keep_z: np.ndarray, settings: SosSettings,
                     what: str, smooth: tuple[np.ndarray, float] | None = None) -> _Stage:
    """Solve one stage at settings.margin; while the a posteriori certificate fails, refine
    the Gram matrices (:func:`refine_certificate`) and, if that is not enough, solve again
    at 3 x the error bound found, up to settings.max_margin. w_upper is projected onto its
    cap (the stage's condition-number cap times w_lower) before the check."""
    margin = settings.margin
    cap = settings.max_condition_number * settings.w_lower if smooth is None else smooth[1]
    attempts: list[dict] = []
    solve_time = 0.0
    while True:
        ids = with_margin(identities, margin)
        problem, z_free, grams, _ = _build_program(ids, keep_z, settings, elastic=False,
                                                   smooth=smooth)
        try:
            report = solve_clarabel(problem, settings.tolerance, settings.max_iter, what,
                                    accept_inaccurate=True)
        except SynthesisInfeasibleError as exc:
            if not attempts:
                raise
            raise SynthesisError(
                f"{what}: the a posteriori certificate failed at margin "
                f"{attempts[-1]['margin']:.3e} 1/s and at the margin derived from its error, "
                f"{margin:.3e} 1/s, the program is infeasible",
                remedies=(("tighten", "tolerance"),)) from exc
        except SynthesisError as exc:
            if not attempts and smooth is None:
                _diagnose_infeasibility(ids, keep_z, settings, what, exc)
            raise
        solve_time += report.solve_time_s
        z_val, gram_vals = _solution_values(keep_z, z_free, grams)
        # the solver meets w_upper <= cap to its feasibility tolerance only: project, and let
        # the certificate of w_upper I - W account for it
        z_val[-1] = min(z_val[-1], cap)
        certificate = check_certificate(ids, z_val, gram_vals, margin)
        attempt = {"margin": margin, "solver_status": report.status,
                   "solve_time_s": report.solve_time_s,
                   "solver_error_bound": certificate["condition_error_bound"],
                   "refined": False, "refine_time_s": 0.0}
        if not certificate["certified"]:
            t0 = time.perf_counter()
            gram_vals, certificate = refine_certificate(ids, z_val, gram_vals, margin,
                                                        settings.tolerance, settings.max_iter)
            attempt.update(refined=True, refine_time_s=time.perf_counter() - t0)
        attempt.update(error_bound=certificate["condition_error_bound"],
                       certified=certificate["certified"])
        attempts.append(attempt)
        if certificate["certified"]:
            certificate.update(solver_status=report.status, attempts=attempts)
            size = {"n_coefficients": int(keep_z.sum()) - 1,
                    "psd_blocks": [Q.shape[0] for Qs in grams for Q in Qs],
                    "equalities": int(sum(c.size for c in problem.constraints[:-1]))}
            return _Stage(z_val, gram_vals, margin, certificate, report, solve_time, size)
        next_margin = 3.0 * certificate["condition_error_bound"]
        if next_margin > settings.max_margin:
            raise SynthesisError(
                f"{what}: a posteriori certificate failed: error bound "
                f"{certificate['condition_error_bound']:.3e} >= margin {margin:.3e} 1/s after "
                f"refining the Gram matrices (solver status {report.status!r}, "
                f"{len(attempts)} solve(s)); the margin derived from it, {next_margin:.3e} "
                f"1/s, exceeds max_margin {settings.max_margin:.3e} 1/s",
                remedies=(("raise", "max_margin"), ("tighten", "tolerance")))
        margin = next_margin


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
            f"{violation:.3e} (largest eigenvalue of C + margin I)",
            remedies=(("lower", "rate"), ("raise", "degree"), ("raise", "max_condition_number")),
        ) from cause
