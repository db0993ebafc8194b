"""Independent verification of a CCM: the condition and the bounds checked point by point.

Independent of the synthesis: dW/dt_f and df/dx are fourth-order central finite differences
of ``metric.W`` and ``model.f`` (never ``metric.dW_dx``, ``model.dfdx`` or the synthesis'
polynomial coefficients); only the assembly
C = B_perp^T (-dW/dt + A W + W A^T + 2 lambda W) B_perp is shared
(:func:`decm_mj.ccm.condition.condition_matrix`, the one written form).

Points: a (phi, v_x) grid over [-pi/3, pi/3] x [-2, 2] (boundary included: the worst
points sit on it) at the four (v_z, phidot) vertices (which is exact for the whole box, see
:mod:`decm_mj.ccm.condition`), plus uniform random states of X. Reported:

* the largest eigenvalue of C(x) relative to ||W(x)||_2 at the metric's rate (pass if at
  most ``tolerance``, 1e-9 by default);
* the certified rate: the largest lambda with C_lambda(x) <= 0 at every point. With
  C_lambda = C_0 + 2 lambda W_p (W_p = B_perp^T W B_perp = L L^T), the per-point value is
  lambda*(x) = -lambda_max(L^{-1} C_0 L^{-T}) / 2; the report gives the minimum;
* symmetry and the eigenvalue range of W: alpha_1 = 1 / max lambda_max(W),
  alpha_2 = 1 / min lambda_min(W) (alpha_1 I <= M <= alpha_2 I for M = W^{-1}), the
  overshoot sqrt(alpha_2 / alpha_1) of ||x - x*||, and the measured condition number.

``ok`` means: the condition holds within the tolerance at every point and W is symmetric
positive definite at every point. The certified rate is tolerance-free and may sit a hair
below the design rate when ``ok`` holds only thanks to the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from decm_mj.ccm.condition import PERP_DIM, condition_matrix, vertex_states
from decm_mj.ccm.metric import Metric
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, STATE_SET

_FD_WEIGHTS = ((2.0, -1.0), (1.0, 8.0), (-1.0, -8.0), (-2.0, 1.0))  # (offset, weight)/12


@dataclass(frozen=True)
class VerificationSettings:
    """Resolution and tolerances of the verification.

    n_phi, n_vx: grid size in (phi, v_x); n_random: random states of X; seed: their seed;
    tolerance: allowed largest eigenvalue of C relative to ||W||_2; fd_step: displacement
    (state units) of the finite differences; chunk: states per vectorized batch.
    """

    n_phi: int = 201
    n_vx: int = 201
    n_random: int = 100_000
    seed: int = 0
    tolerance: float = 1e-9
    fd_step: float = 1e-3
    chunk: int = 16_384

    def __post_init__(self) -> None:
        for name in ("n_phi", "n_vx", "chunk"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 2):
                raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
        if not (isinstance(self.n_random, int) and self.n_random >= 0):
            raise ValueError(f"n_random must be a non-negative integer, got {self.n_random!r}")
        for name in ("tolerance", "fd_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")


@dataclass(frozen=True)
class VerificationReport:
    """Outcome of :func:`verify_metric` (see the module docstring); ``ok`` if all pass."""

    rate: float
    n_grid_states: int
    n_random_states: int
    tolerance: float
    max_eig_C_relative: float
    worst_state: tuple[float, ...]
    condition_holds: bool
    certified_rate: float
    certified_rate_state: tuple[float, ...]
    w_eig_min: float
    w_eig_max: float
    w_asymmetry: float
    w_positive_definite: bool
    alpha_1: float
    alpha_2: float
    overshoot: float
    condition_number: float
    ok: bool

    def to_dict(self) -> dict:
        return asdict(self)


def finite_difference_jacobian(model: PlanarQuadrotor, x: np.ndarray,
                               step: float) -> np.ndarray:
    """df/dx (N, 6, 6) by fourth-order central differences of model.f, [i, j] = df_i/dx_j."""
    A = np.zeros((x.shape[0], STATE_DIM, STATE_DIM))
    for j in range(STATE_DIM):
        for offset, weight in _FD_WEIGHTS:
            xs = x.copy()
            xs[:, j] += offset * step
            A[:, :, j] += weight * model.f(xs)
    return A / (12.0 * step)


def finite_difference_metric_rate(metric: Metric, x: np.ndarray, f: np.ndarray,
                                  step: float) -> np.ndarray:
    """dW/dt along f (N, 6, 6): d/dtau W(x + tau f) at 0, fourth-order central difference.

    tau is chosen per state so that the displacement tau ||f|| equals ``step``.
    """
    tau = step / np.maximum(np.linalg.norm(f, axis=-1), 1.0)
    out = np.zeros((x.shape[0], STATE_DIM, STATE_DIM))
    for offset, weight in _FD_WEIGHTS:
        out += weight * metric.W(x + (offset * tau)[:, None] * f)
    return out / (12.0 * tau)[:, None, None]


def verification_states(settings: VerificationSettings) -> tuple[np.ndarray, np.ndarray]:
    """The vertex-grid states (n_phi * n_vx * 4, 6) and the random states (n_random, 6)."""
    phi = np.linspace(STATE_SET.lower[2], STATE_SET.upper[2], settings.n_phi)
    vx = np.linspace(STATE_SET.lower[3], STATE_SET.upper[3], settings.n_vx)
    P, V = np.meshgrid(phi, vx, indexing="ij")
    grid = vertex_states(P, V).reshape(-1, STATE_DIM)
    rng = np.random.default_rng(settings.seed)
    rand = rng.uniform(STATE_SET.lo, STATE_SET.hi, size=(settings.n_random, STATE_DIM))
    return grid, rand


def _check_chunk(metric: Metric, x: np.ndarray, rate: float, step: float,
                 model: PlanarQuadrotor) -> dict:
    W = metric.W(x)
    W_dot = finite_difference_metric_rate(metric, x, model.f(x), step)
    A = finite_difference_jacobian(model, x, step)
    C = condition_matrix(A, W, W_dot, rate)
    w_eig = np.linalg.eigvalsh(0.5 * (W + np.swapaxes(W, -1, -2)))
    w_norm = np.abs(w_eig).max(axis=-1)
    rel = np.linalg.eigvalsh(C)[:, -1] / w_norm
    # certified rate per point: C_0 = C - 2 rate W_p, lambda* = -lambda_max(L^-1 C_0 L^-T)/2
    Wp = W[:, :PERP_DIM, :PERP_DIM]
    C0 = C - 2.0 * rate * Wp
    try:
        L = np.linalg.cholesky(Wp)
        Li = np.linalg.inv(L)
        lam = -np.linalg.eigvalsh(Li @ C0 @ np.swapaxes(Li, -1, -2))[:, -1] / 2.0
    except np.linalg.LinAlgError:  # W_p not positive definite somewhere: no rate certified
        lam = np.full(x.shape[0], -np.inf)
    i_rel, i_lam = int(np.argmax(rel)), int(np.argmin(lam))
    return {"rel": float(rel[i_rel]), "rel_x": x[i_rel], "lam": float(lam[i_lam]),
            "lam_x": x[i_lam], "eig_min": float(w_eig[:, 0].min()),
            "eig_max": float(w_eig[:, -1].max()),
            "asym": float(np.abs(W - np.swapaxes(W, -1, -2)).max())}


def verify_metric(metric: Metric, rate: float | None = None,
                  settings: VerificationSettings | None = None,
                  model: PlanarQuadrotor | None = None) -> VerificationReport:
    """Check the condition at ``rate`` (default: the metric's own) on the vertex grid and
    random states, and the bounds of W. See the module docstring for the quantities."""
    settings = settings or VerificationSettings()
    model = model or PlanarQuadrotor()
    rate = metric.rate if rate is None else rate
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a positive finite number (1/s), got {rate!r}")
    grid, rand = verification_states(settings)
    states = np.concatenate([grid, rand])
    parts = [_check_chunk(metric, states[i:i + settings.chunk], float(rate), settings.fd_step,
                          model)
             for i in range(0, states.shape[0], settings.chunk)]
    worst = max(parts, key=lambda p: p["rel"])
    slowest = min(parts, key=lambda p: p["lam"])
    eig_min = min(p["eig_min"] for p in parts)
    eig_max = max(p["eig_max"] for p in parts)
    asym = max(p["asym"] for p in parts)
    holds = worst["rel"] <= settings.tolerance
    pd = eig_min > 0 and asym == 0.0
    alpha_1 = 1.0 / eig_max
    alpha_2 = 1.0 / eig_min if eig_min > 0 else math.inf
    return VerificationReport(
        rate=float(rate), n_grid_states=int(grid.shape[0]), n_random_states=int(rand.shape[0]),
        tolerance=settings.tolerance, max_eig_C_relative=worst["rel"],
        worst_state=tuple(float(v) for v in worst["rel_x"]), condition_holds=bool(holds),
        certified_rate=slowest["lam"],
        certified_rate_state=tuple(float(v) for v in slowest["lam_x"]),
        w_eig_min=eig_min, w_eig_max=eig_max, w_asymmetry=asym, w_positive_definite=bool(pd),
        alpha_1=alpha_1, alpha_2=alpha_2, overshoot=math.sqrt(alpha_2 / alpha_1),
        condition_number=eig_max / eig_min if eig_min > 0 else math.inf,
        ok=bool(holds and pd))
