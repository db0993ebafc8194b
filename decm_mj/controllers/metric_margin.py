"""How far the dual metric W is from losing positive definiteness, and the energy levels
that follow from the metric's bounds and the state set X (the signals of the runtime-assurance
supervisor, :mod:`decm_mj.controllers.supervisor`; docs/control-laws.md, *Runtime
assurance*).

The margin at a state x is lambda_min(W(x)) / w_lower: at least 1 on X (the synthesis
enforces W >= w_lower I there), 0 where W stops being positive definite. W depends on
(phi, v_x) only, so the margin does too. At every control sample the supervisor asks one
question, "is the margin at least alpha?", answered by a Cholesky factorization of
W(x) - alpha w_lower I (:func:`margin_at_least`, one numba call, well under a microsecond);
the value itself is computed where it is reported (:func:`margins`, numpy).

The energy level. Let P pick the coordinates W depends on, z = (phi, v_x). For a symmetric
positive definite W and any vector v, (P v)^T (P W P^T)^{-1} (P v) <= v^T W^{-1} v (the
Schur complement), so along a curve gamma from x* to x

    |z(x) - z(x*)|^2 <= (int |P gamma_s| ds)^2 <= w_zz int gamma_s^T M gamma_s ds = w_zz E,

with w_zz the largest eigenvalue of the (phi, v_x) block of W over the region the curve
crosses. Take x* in X and delta_alpha the (phi, v_x) distance from X to the nearest state
whose margin is below alpha, w_zz the block's largest eigenvalue within delta_alpha of X
(:func:`energy_levels`). Then E(x*, x) < delta_alpha^2 / w_zz proves that the whole curve,
and x, lies within delta_alpha of X: the margin at x is at least alpha. For the default
metric: delta_0 = 0.555 (rad, m/s), w_zz = 0.91, so E < 0.34 proves W positive definite at
the state whatever the position offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from decm_mj.ccm.metric import Metric, metric_value
from decm_mj.geodesic.linalg_kernels import cholesky_inplace
from decm_mj.params import STATE_DIM, STATE_SET, Box

#: Indices of the coordinates W depends on: phi and v_x.
METRIC_COORDINATES = (2, 3)


@numba.njit(cache=True)
def margin_at_least(kind, exps, coeffs, phi, vx, shift, h, hp, hv, work) -> bool:
    """Whether W(phi, v_x) - shift I is positive definite (shift = alpha w_lower), i.e.
    lambda_min(W) > shift; W from :func:`decm_mj.ccm.metric.metric_value`.
    Scratch: h, hp, hv (K,), work (6, 6)."""
    metric_value(kind, exps, coeffs, phi, vx, h, hp, hv, work)
    for i in range(6):
        work[i, i] -= shift
    return cholesky_inplace(work)


class MarginTest:
    """The per-sample question "is lambda_min(W(x)) >= alpha w_lower?" for one metric
    (:func:`margin_at_least` with its scratch arrays)."""

    def __init__(self, metric: Metric) -> None:
        self.metric = metric
        self._args = (metric.kind_code, np.ascontiguousarray(metric.exponents),
                      np.ascontiguousarray(metric.coeffs))
        k = metric.exponents.shape[0]
        self._scratch = (np.empty(k), np.empty(k), np.empty(k), np.empty((6, 6)))
        self.w_lower = float(metric.w_lower)

    def at_least(self, x: np.ndarray, alpha: float) -> bool:
        """Whether the margin at the state x (6,) is at least alpha (false for a non-finite
        phi or v_x)."""
        phi, vx = float(x[2]), float(x[3])
        if not (math.isfinite(phi) and math.isfinite(vx)):
            return False
        return margin_at_least(*self._args, phi, vx, alpha * self.w_lower, *self._scratch)

    def value(self, x: np.ndarray) -> float:
        """The margin lambda_min(W(x)) / w_lower at one state (numpy)."""
        return float(margins(self.metric, np.asarray(x, dtype=float)[None, :])[0])


def margins(metric: Metric, x: np.ndarray) -> np.ndarray:
    """lambda_min(W(x)) / w_lower (N,) for states x (N, 6) (nan where phi or v_x is not
    finite)."""
    x = np.asarray(x, dtype=float).reshape(-1, STATE_DIM)
    out = np.full(len(x), np.nan)
    ok = np.isfinite(x[:, 2]) & np.isfinite(x[:, 3])
    if ok.any():
        out[ok] = np.linalg.eigvalsh(metric.W(x[ok]))[:, 0] / metric.w_lower
    return out


@dataclass(frozen=True)
class EnergyLevels:
    """What the metric's bounds and X say about the energy (see the module docstring).

    alpha: the margin the level protects; distance: delta_alpha, the (phi, v_x) distance from
    X to the nearest state with a margin below alpha (rad and m/s as one Euclidean
    distance); block_bound: w_zz, the largest eigenvalue of W's (phi, v_x) block within that
    distance of X; level: delta_alpha^2 / w_zz, the energy below which the margin at the
    state is at least alpha."""

    alpha: float
    distance: float
    block_bound: float
    level: float

    def to_dict(self) -> dict:
        return {"alpha": self.alpha, "distance": self.distance,
                "block_bound": self.block_bound, "level": self.level}


def energy_levels(metric: Metric, alpha: float = 0.0, state_set: Box = STATE_SET,
                  reach: float = 2.0, step: float = 0.005) -> EnergyLevels:
    """The energy level below which the margin at the state is provably at least ``alpha``
    for a reference in ``state_set`` (module docstring), on a (phi, v_x) grid of spacing
    ``step`` extending ``reach`` (in both units) beyond X. ValueError when no state of the
    grid has a margin below alpha (the grid is too small to find delta_alpha)."""
    if not (isinstance(alpha, (int, float)) and 0.0 <= alpha < 1.0):
        raise ValueError(f"margin alpha must be in [0, 1), got {alpha!r}")
    i, j = METRIC_COORDINATES
    lo, hi = state_set.lo[[i, j]], state_set.hi[[i, j]]
    phi = np.arange(lo[0] - reach, hi[0] + reach + step / 2, step)
    vx = np.arange(lo[1] - reach, hi[1] + reach + step / 2, step)
    P, V = np.meshgrid(phi, vx, indexing="ij")
    x = np.zeros((P.size, STATE_DIM))
    x[:, i], x[:, j] = P.ravel(), V.ravel()
    W = metric.W(x)
    margin = np.linalg.eigvalsh(W)[:, 0] / metric.w_lower
    gap = np.hypot(np.maximum(np.maximum(lo[0] - P, P - hi[0]), 0.0),
                   np.maximum(np.maximum(lo[1] - V, V - hi[1]), 0.0)).ravel()
    low = margin < alpha
    if not low.any():
        raise ValueError(f"no state within {reach} of X has a margin below {alpha}: "
                         "widen the search")
    distance = float(gap[low].min())
    near = gap <= distance
    block = W[near][:, [i, j]][:, :, [i, j]]
    bound = float(np.linalg.eigvalsh(block)[:, -1].max())
    return EnergyLevels(float(alpha), distance, bound, distance ** 2 / bound)


__all__ = ["METRIC_COORDINATES", "EnergyLevels", "MarginTest", "energy_levels",
           "margin_at_least", "margins"]
