"""The dual strong-CCM condition matrix C(x), in the one form used by the whole project.

    C(x) = B_perp^T ( -dW/dt_f + df/dx W + W df/dx^T + 2 lambda W ) B_perp  <=  0 (NSD),
    B_perp = [I_4; 0] (6, 4),   dW/dt_f = sum_i dW/dx_i f_i(x),

with W the dual metric (M = W^{-1}), f the drift of the planar quadrotor and lambda the
contraction rate (1/s). C has units of W per second. B = [0; 0; 0; 0; 1/m 1/m; l/J -l/J] is
constant and B_perp^T B = 0. The strong CCM conditions additionally require
dW/dt_{b_j} = 0 (B is constant, so <W db_j/dx> = 0): W may not depend on v_z or phidot,
which holds by construction because W is a function of (phi, v_x) only.

Reduction to four vertices (exact).
For W = W(phi, v_x), the drift enters C through

* dW/dt_f = dW/dphi * phidot + dW/dv_x * (v_z phidot - g sin phi),
* df/dx, whose entries are affine in v_z and phidot with no product of the two,
* W itself, which does not depend on (v_z, phidot).

So at fixed (phi, v_x) the map (v_z, phidot) -> C is multi-affine: affine in v_z for fixed
phidot and affine in phidot for fixed v_z; the only bilinear term is -v_z phidot dW/dv_x
(restricted to B_perp). The largest eigenvalue of an affine matrix function is convex, so on
each segment in v_z (or phidot) it is maximal at an end point; applying this to both
coordinates, the maximum over the box [-1, 1] x [-pi/3, pi/3] is attained at one of the four
vertices (v_z, phidot) in {-1, +1} x {-pi/3, +pi/3}. Hence C(x) <= 0 on X if and only if
C <= 0 on (phi, v_x) in [-pi/3, pi/3] x [-2, 2] at the four vertices. (Positions do not
enter at all.) Synthesis and verification both use this reduction; the tests check the
multi-affinity numerically.

Everything here is numpy and vectorized over a leading batch dimension.
"""

from __future__ import annotations

import math

import numpy as np

from decm_mj.ccm.metric import Metric, evaluate_features
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, STATE_SET

#: Number of rows of B kept by B_perp (the unactuated directions).
PERP_DIM = 4
#: B_perp = [I_4; 0], (6, 4); B_perp^T B = 0 for the planar quadrotor.
B_PERP = np.vstack([np.eye(PERP_DIM), np.zeros((STATE_DIM - PERP_DIM, PERP_DIM))])
B_PERP.setflags(write=False)

#: The four (v_z, phidot) vertices of X at which the condition is checked (m/s, rad/s).
VERTICES: tuple[tuple[float, float], ...] = tuple(
    (vz, w)
    for vz in (STATE_SET.lower[4], STATE_SET.upper[4])
    for w in (STATE_SET.lower[5], STATE_SET.upper[5])
)


def _check_rate(rate: float) -> float:
    if not (isinstance(rate, (int, float)) and math.isfinite(rate)):
        raise ValueError(f"rate must be a finite number (1/s), got {rate!r}")
    return float(rate)


def condition_matrix(A: np.ndarray, W: np.ndarray, W_dot: np.ndarray,
                     rate: float) -> np.ndarray:
    """C = B_perp^T (-W_dot + A W + W A^T + 2 rate W) B_perp, (..., 4, 4).

    A: df/dx (..., 6, 6) with A[i, j] = df_i/dx_j; W: dual metric (..., 6, 6);
    W_dot: dW/dt along f (..., 6, 6); rate: lambda (1/s). Inputs broadcast against each
    other. The result is symmetrized (it is symmetric in exact arithmetic for symmetric W,
    W_dot). Linear in (W, W_dot) for fixed A.
    """
    rate = _check_rate(rate)
    A, W, W_dot = (np.asarray(a, dtype=float) for a in (A, W, W_dot))
    for name, arr in (("A", A), ("W", W), ("W_dot", W_dot)):
        if arr.shape[-2:] != (STATE_DIM, STATE_DIM):
            raise ValueError(f"{name} must have shape (..., 6, 6), got {arr.shape}")
    AW = A @ W
    G = -W_dot + AW + np.swapaxes(AW, -1, -2) + 2.0 * rate * W
    C = G[..., :PERP_DIM, :PERP_DIM]  # = B_perp^T G B_perp for B_perp = [I_4; 0]
    return 0.5 * (C + np.swapaxes(C, -1, -2))


def metric_time_derivative(metric: Metric, x: np.ndarray,
                           model: PlanarQuadrotor | None = None) -> np.ndarray:
    """dW/dt_f = sum_i dW/dx_i f_i(x) from the analytic dW/dx, (..., 6, 6) per second."""
    model = model or PlanarQuadrotor()
    return np.einsum("...i,...ijk->...jk", model.f(x), metric.dW_dx(x))


def condition_of_metric(metric: Metric, x: np.ndarray, rate: float,
                        model: PlanarQuadrotor | None = None) -> np.ndarray:
    """C(x) of a metric at states x (..., 6) with the analytic dW/dt, (..., 4, 4)."""
    model = model or PlanarQuadrotor()
    x = np.asarray(x, dtype=float)
    return condition_matrix(model.dfdx(x), metric.W(x), metric_time_derivative(metric, x, model),
                            rate)


def vertex_states(phi: np.ndarray, vx: np.ndarray) -> np.ndarray:
    """States at the four (v_z, phidot) vertices, (..., 4, 6), positions 0.

    phi (rad) and vx (m/s) broadcast against each other; the vertex axis follows them in
    the order of :data:`VERTICES`.
    """
    phi, vx = np.broadcast_arrays(np.asarray(phi, float), np.asarray(vx, float))
    x = np.zeros((*phi.shape, len(VERTICES), STATE_DIM))
    x[..., 2] = phi[..., None]
    x[..., 3] = vx[..., None]
    for k, (vz, w) in enumerate(VERTICES):
        x[..., k, 4] = vz
        x[..., k, 5] = w
    return x


def symmetric_basis(n: int = STATE_DIM) -> np.ndarray:
    """Basis E_e of symmetric n x n matrices, (n (n+1)/2, n, n), ordered by (i <= j) rows.

    E = e_i e_i^T on the diagonal and e_i e_j^T + e_j e_i^T off it, so that a symmetric
    G equals sum_e g_e E_e with g_e = G[i, j] (upper triangle, row-major).
    """
    iu, ju = np.triu_indices(n)
    E = np.zeros((iu.size, n, n))
    E[np.arange(iu.size), iu, ju] = 1.0
    E[np.arange(iu.size), ju, iu] = 1.0
    return E


def feature_time_derivatives(feature_kind: str, exponents: np.ndarray, x: np.ndarray,
                             model: PlanarQuadrotor | None = None):
    """Feature values h_k(x) and dh_k/dt along f, each (N, K), for states x (N, 6)."""
    model = model or PlanarQuadrotor()
    x = np.asarray(x, dtype=float)
    h, h_phi, h_vx = evaluate_features(feature_kind, exponents, x[..., 2], x[..., 3])
    f = model.f(x)
    return h, h_phi * f[..., 2:3] + h_vx * f[..., 3:4]


def condition_basis(h: np.ndarray, h_dot: np.ndarray, A: np.ndarray,
                    rate: float) -> np.ndarray:
    """C for each basis coefficient of W = sum_{k,e} g_{k,e} h_k(x) E_e, (N, K, E, 4, 4).

    h: feature values (N, K); h_dot: their time derivatives along f (N, K); A: df/dx
    (N, 6, 6). Since C is linear in (W, W_dot), C(x) = sum_{k,e} g_{k,e} out[:, k, e].
    Built from :func:`condition_matrix` itself, so that synthesis uses the one form.
    """
    E = symmetric_basis()
    from_W = condition_matrix(A[:, None], E[None], np.zeros_like(E)[None], rate)  # (N, E, 4, 4)
    zero = np.zeros((1, 1, STATE_DIM, STATE_DIM))
    from_Wdot = condition_matrix(zero, zero, E[None], rate)  # (1, E, 4, 4), for every point
    return (h[:, :, None, None, None] * from_W[:, None]
            + h_dot[:, :, None, None, None] * from_Wdot[:, None])
