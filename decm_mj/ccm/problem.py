"""Pieces shared by the two synthesis methods: errors, feature bases, the solver call,
and the conversion of a solution vector into a :class:`~decm_mj.ccm.metric.Metric`.

The decision vector of both methods holds, for each feature k and each upper-triangle entry
e = (i <= j) of a symmetric 6 x 6 matrix, the coefficient g[k * 21 + e] = C_k[i, j] of
W(x) = sum_k h_k(phi, v_x) C_k.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from decm_mj.ccm.condition import symmetric_basis
from decm_mj.ccm.metric import FEATURE_KINDS, Metric
from decm_mj.ccm.normal_form import normal_monomials
from decm_mj.params import STATE_DIM

#: Entries of a symmetric 6 x 6 matrix (upper triangle).
N_SYM = STATE_DIM * (STATE_DIM + 1) // 2


class _NamesRemedies:
    """An error that ends with what to change: ``remedies`` are (verb, setting) pairs such
    as ("raise", "max_margin"), the setting a keyword of :func:`decm_mj.ccm.synth_ccm`.
    ``str(exc)`` names the keywords; :meth:`describe` lets a front end name its own
    spelling (``decm-mj synth-ccm`` names its flags)."""

    def __init__(self, message: str, remedies: tuple[tuple[str, str], ...] = ()):
        self.message = message
        self.remedies = tuple(remedies)
        super().__init__(self.describe())

    def describe(self, name_of=lambda setting: setting) -> str:
        """The message with the remedies, each setting spelled by ``name_of``."""
        if not self.remedies:
            return self.message
        return f"{self.message}; " + " or ".join(
            f"{verb} {name_of(setting)}" for verb, setting in self.remedies)


class SynthesisError(_NamesRemedies, RuntimeError):
    """The solver failed, or its result did not pass the certificate or verification."""


class SynthesisInfeasibleError(_NamesRemedies, ValueError):
    """The requested metric does not exist in the chosen family (e.g. rate too high)."""


def feature_exponents(kind: str, degree: int) -> np.ndarray:
    """Exponents (K, 3) of the feature basis of total degree <= degree.

    ``"trig"``: sin(phi)^a cos(phi)^b v_x^c with b in {0, 1} (cos^2 = 1 - sin^2 would make
    the features linearly dependent), the normal-form monomials of
    :mod:`decm_mj.ccm.normal_form`; degree 2 gives 9 features.
    ``"poly"``: phi^a v_x^c (b = 0); degree 4 gives the authors' 15 monomials.
    """
    if kind not in FEATURE_KINDS:
        raise ValueError(f"unknown feature kind {kind!r}; valid: {sorted(FEATURE_KINDS)}")
    if not (isinstance(degree, (int, np.integer)) and not isinstance(degree, bool)
            and 1 <= degree <= 8):
        raise ValueError(f"feature degree must be an integer in 1..8, got {degree!r}")
    if kind == "trig":
        return np.array(normal_monomials(int(degree)), dtype=np.int64)
    return np.array([(a, 0, t - a) for t in range(degree + 1) for a in range(t, -1, -1)],
                    dtype=np.int64)


#: The mirror x -> R x = (-p_x, p_z, -phi, -v_x, v_z, -phidot) maps solutions of the plant
#: to solutions (with u1, u2 swapped): f(R x) = R f(x), R B = B P. Its diagonal signs:
MIRROR_SIGNS = np.array([-1.0, 1.0, -1.0, -1.0, 1.0, -1.0])


def mirror_allowed(exponents: np.ndarray) -> np.ndarray:
    """Mask (K * 21,) of the coefficients allowed in a mirror-symmetric W.

    W is mirror-symmetric when W(-phi, -v_x) = S W(phi, v_x) S, S = diag(MIRROR_SIGNS).
    Then C(R x) = S_4 C(x) S_4 (the plant is equivariant), so C <= 0 at the vertex
    (v_z, phidot) for all (phi, v_x) iff it holds at (v_z, -phidot): two vertices suffice.
    The mirror image of any feasible W is feasible with the same bounds, and so is the
    average of the two (the constraints are convex): restricting to symmetric W loses
    nothing. A feature s^a c^b v^k (or phi^a v^k) has parity (-1)^(a + k), so entry (i, j) of its
    coefficient must vanish unless (-1)^(a + k) = S_i S_j.
    """
    iu, ju = np.triu_indices(STATE_DIM)
    entry_sign = MIRROR_SIGNS[iu] * MIRROR_SIGNS[ju]  # (21,)
    parity = (-1.0) ** (exponents[:, 0] + exponents[:, 2])  # (K,)
    return (parity[:, None] == entry_sign[None, :]).ravel()


def check_rate(rate) -> float:
    """A positive finite contraction rate (1/s), else ValueError naming it."""
    if not (isinstance(rate, (int, float, np.floating)) and not isinstance(rate, bool)
            and math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a positive finite number (1/s), got {rate!r}")
    return float(rate)


def check_positive(name: str, value) -> float:
    if not (isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def coefficients_from_vector(g: np.ndarray, n_features: int) -> np.ndarray:
    """Symmetric coefficients (K, 6, 6) from the decision vector g (K * 21,)."""
    g = np.asarray(g, dtype=float).reshape(n_features, N_SYM)
    return np.einsum("ke,eij->kij", g, symmetric_basis())


@dataclass(frozen=True)
class SolverReport:
    """Outcome of one conic solve: status string, wall times (s), objective."""

    status: str
    setup_time_s: float
    solve_time_s: float
    objective: float
    solver_stats: dict = field(default_factory=dict)


def solve_clarabel(problem, tolerance: float, max_iter: int, what: str,
                   accept_inaccurate: bool = False) -> SolverReport:
    """Solve a cvxpy problem with Clarabel; raise on anything but an optimal status.

    Infeasible problems raise :class:`SynthesisInfeasibleError`; other failures (iteration
    limit, numerical errors, and "optimal_inaccurate" unless ``accept_inaccurate``: for
    callers that check a certificate of the solution themselves) raise
    :class:`SynthesisError`. ``what`` names the request in the message.
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # the status is inspected below
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=cp.CLARABEL, tol_gap_abs=tolerance, tol_gap_rel=tolerance,
                          tol_feas=tolerance, max_iter=max_iter, verbose=False)
    except cp.error.SolverError as exc:
        raise SynthesisError(f"{what}: Clarabel failed: {exc}") from exc
    elapsed = time.perf_counter() - t0
    status = problem.status
    if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        raise SynthesisInfeasibleError(f"{what} is infeasible (solver status {status!r})")
    if status != cp.OPTIMAL and not (accept_inaccurate and status == cp.OPTIMAL_INACCURATE):
        raise SynthesisError(f"{what}: solver status {status!r}, no certified metric")
    stats = problem.solver_stats
    solve_time = float(stats.solve_time) if stats.solve_time is not None else elapsed
    return SolverReport(status=status, setup_time_s=elapsed - solve_time,
                        solve_time_s=solve_time, objective=float(problem.value),
                        solver_stats={"iterations": stats.num_iters,
                                      "wall_time_s": elapsed})


def build_metric(kind: str, exponents: np.ndarray, g: np.ndarray, rate: float,
                 w_lower: float, w_upper: float, meta: dict) -> Metric:
    """A :class:`Metric` from the decision vector of a synthesis."""
    coeffs = coefficients_from_vector(g, exponents.shape[0])
    return Metric(kind, exponents, coeffs, rate, w_lower, w_upper, meta)
