"""Gridded-LMI CCM synthesis (the fast option, not a certificate).

The condition -C(x) >= margin I is imposed at the points of a (phi, v_x) grid at the
(v_z, phidot) vertices (exact in (v_z, phidot), see :mod:`decm_mj.ccm.condition`), and
w_lower I <= W(x) <= w_upper I at the grid points; w_upper is minimized. Nothing is imposed
between grid points, so the result usually violates the condition slightly there (at the
boundary of the (phi, v_x) box in particular); designing at a larger rate
(``rate_margin``) covers the gaps at the price of a larger condition number. Always verify
the result (:func:`decm_mj.ccm.verify.verify_metric`), which ``synth_ccm`` does. Works with
either feature basis.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from decm_mj.ccm.condition import (
    PERP_DIM,
    VERTICES,
    condition_basis,
    feature_time_derivatives,
    symmetric_basis,
)
from decm_mj.ccm.metric import FEATURE_KINDS, Metric
from decm_mj.ccm.names import GRID_DEFAULTS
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


@dataclass(frozen=True)
class GridSettings:
    """Settings of the gridded synthesis.

    rate: lambda the metric is for (1/s); rate_margin: the LMIs use rate + rate_margin;
    features, degree: feature basis; w_lower: fixed lower bound of W; n_phi, n_vx: grid
    size over [-pi/3, pi/3] x [-2, 2]; margin: -C >= margin I (1/s units of C);
    tolerance, max_iter: Clarabel settings; mirror_symmetric: impose the mirror symmetry
    (exact on the symmetric grid, halves the vertices); max_condition_number: cap on
    w_upper / w_lower (keeps the program bounded).
    """

    rate: float = 0.8
    rate_margin: float = 0.0
    features: str = "trig"
    degree: int = 2
    w_lower: float = 0.01
    n_phi: int = 15
    n_vx: int = 15
    margin: float = GRID_DEFAULTS.margin
    tolerance: float = GRID_DEFAULTS.tolerance
    max_iter: int = 400
    mirror_symmetric: bool = True
    max_condition_number: float = GRID_DEFAULTS.max_condition_number

    def __post_init__(self) -> None:
        check_rate(self.rate)
        if not (isinstance(self.rate_margin, (int, float)) and 0 <= self.rate_margin < 10):
            raise ValueError(f"rate_margin must be in [0, 10), got {self.rate_margin!r}")
        if self.features not in FEATURE_KINDS:
            raise ValueError(
                f"unknown features {self.features!r}; valid: {sorted(FEATURE_KINDS)}")
        feature_exponents(self.features, self.degree)
        check_positive("w_lower", self.w_lower)
        check_positive("margin", self.margin)
        check_positive("tolerance", self.tolerance)
        for name in ("n_phi", "n_vx"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 2):
                raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
        if not check_positive("max_condition_number", self.max_condition_number) > 1:
            raise ValueError(
                f"max_condition_number must exceed 1, got {self.max_condition_number!r}")


@dataclass(frozen=True)
class GridResult:
    """A gridded-LMI metric with its solver times (s) and problem size."""

    metric: Metric
    setup_time_s: float
    solve_time_s: float
    wall_time_s: float
    problem_size: dict


def grid_states(settings: GridSettings) -> np.ndarray:
    """Grid states (n_phi * n_vx * n_vertices, 6) used by the LMIs."""
    phi = np.linspace(STATE_SET.lower[2], STATE_SET.upper[2], settings.n_phi)
    vx = np.linspace(STATE_SET.lower[3], STATE_SET.upper[3], settings.n_vx)
    P, V = np.meshgrid(phi, vx, indexing="ij")
    vertices = [k for k, v in enumerate(VERTICES) if v[1] > 0 or not settings.mirror_symmetric]
    x = np.zeros((P.size, len(vertices), STATE_DIM))
    x[..., 2], x[..., 3] = P.ravel()[:, None], V.ravel()[:, None]
    for n, k in enumerate(vertices):
        x[:, n, 4], x[:, n, 5] = VERTICES[k]
    return x.reshape(-1, STATE_DIM)


def _program(settings: GridSettings, model: PlanarQuadrotor, elastic: bool):
    import cvxpy as cp

    exps = feature_exponents(settings.features, settings.degree)
    K = exps.shape[0]
    allowed = mirror_allowed(exps) if settings.mirror_symmetric else np.ones(K * N_SYM, bool)
    x = grid_states(settings)
    h, h_dot = feature_time_derivatives(settings.features, exps, x, model)
    Cb = condition_basis(h, h_dot, model.dfdx(x), settings.rate + settings.rate_margin)
    L = Cb.reshape(x.shape[0], K * N_SYM, PERP_DIM * PERP_DIM)[:, allowed]  # (N, n_g, 16)
    g = cp.Variable(int(allowed.sum()))
    w_upper = cp.Variable()
    t = cp.Variable() if elastic else None
    shift = settings.margin - (t if elastic else 0.0)
    eye4 = np.eye(PERP_DIM)
    constraints = []
    for n in range(x.shape[0]):
        Cn = cp.reshape(L[n].T @ g, (PERP_DIM, PERP_DIM), order="C")
        constraints.append(-0.5 * (Cn + Cn.T) - shift * eye4 >> 0)
    # W bounds at the (phi, v_x) grid points (W does not depend on the vertex)
    xw = x.reshape(settings.n_phi * settings.n_vx, -1, STATE_DIM)[:, 0]
    hw, _ = feature_time_derivatives(settings.features, exps, xw, model)
    Wb = np.einsum("nk,eij->nkeij", hw, symmetric_basis()).reshape(
        xw.shape[0], K * N_SYM, STATE_DIM * STATE_DIM)[:, allowed]
    eye6 = np.eye(STATE_DIM)
    for n in range(xw.shape[0]):
        Wn = cp.reshape(Wb[n].T @ g, (STATE_DIM, STATE_DIM), order="C")
        Wn = 0.5 * (Wn + Wn.T)
        constraints += [Wn - settings.w_lower * eye6 >> 0, w_upper * eye6 - Wn >> 0]
    constraints.append(w_upper <= settings.max_condition_number * settings.w_lower)
    problem = cp.Problem(cp.Minimize(t if elastic else w_upper), constraints)
    return problem, exps, allowed, g, w_upper, t, x.shape[0]


def synthesize_grid(settings: GridSettings | None = None,
                    model: PlanarQuadrotor | None = None) -> GridResult:
    """Solve the gridded LMIs; SynthesisInfeasibleError if even the grid admits no metric."""
    settings = settings or GridSettings()
    model = model or PlanarQuadrotor()
    t0 = time.perf_counter()
    problem, exps, allowed, g, w_upper, _, n_points = _program(settings, model, elastic=False)
    t_built = time.perf_counter()
    what = (f"gridded synthesis of a metric with rate {settings.rate:g} (+{settings.rate_margin:g}"
            f"), {settings.features} degree {settings.degree}, grid {settings.n_phi}x"
            f"{settings.n_vx}, condition number <= {settings.max_condition_number:g}")
    try:
        report = solve_clarabel(problem, settings.tolerance, settings.max_iter, what,
                                accept_inaccurate=True)  # verification decides
    except SynthesisInfeasibleError:
        raise
    except SynthesisError as exc:
        diag, *_, t, _ = _program(settings, model, elastic=True)
        try:
            solve_clarabel(diag, settings.tolerance, settings.max_iter, what,
                           accept_inaccurate=True)
        except SynthesisError:
            raise exc from None
        if float(t.value) > settings.margin:
            raise SynthesisInfeasibleError(
                f"{what} is infeasible: the best metric violates the grid LMIs by "
                f"{float(t.value):.3e}",
                remedies=(("lower", "rate"), ("lower", "rate_margin"), ("raise", "degree"),
                          ("raise", "max_condition_number"))) from exc
        raise
    g_full = np.zeros(exps.shape[0] * N_SYM)
    g_full[allowed] = g.value
    meta = {"method": "grid", "degree": settings.degree, "margin": settings.margin,
            "rate_margin": settings.rate_margin, "grid": [settings.n_phi, settings.n_vx],
            "mirror_symmetric": settings.mirror_symmetric}
    metric = build_metric(settings.features, exps, g_full, settings.rate, settings.w_lower,
                          float(w_upper.value), meta)
    size = {"n_coefficients": int(allowed.sum()), "lmi_points": n_points,
            "iterations": report.solver_stats.get("iterations")}
    return GridResult(metric, setup_time_s=t_built - t0 + report.setup_time_s,
                      solve_time_s=report.solve_time_s,
                      wall_time_s=time.perf_counter() - t0, problem_size=size)
