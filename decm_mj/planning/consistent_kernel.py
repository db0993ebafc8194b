"""The integrator of :mod:`decm_mj.planning.consistent`: classical RK4 of the planning model
steered along a target by a constant gain, in one numba call.

    x' = f(x) + B (u_c + d_hat(x)),   u_c = u_p(t) + K (x_p(t) - x),

u_c optionally clipped to U at every stage (the clipped input is the one integrated, so the
result is still a solution of the model). d_hat is the learned model's numba kernel
(:func:`decm_mj.learning.export.mlp_forward`; the zero model for no learning).
"""

from __future__ import annotations

import numba
import numpy as np

from decm_mj.estimation.estimator import planar_drift_kernel
from decm_mj.learning.export import mlp_forward


@numba.njit(cache=True)
def _closed_loop_rate(x, xp, up, K, B, gravity, lo, hi, saturate, act, table, params, d,
                      u, out) -> float:
    """out = f(x) + B (u + d_hat(x)) with u = u_p + K (x_p - x) (clipped to [lo, hi] when
    ``saturate``), u written to ``u``; returns how far the unclipped u lies outside U (N)."""
    excess = 0.0
    for i in range(2):
        s = up[i]
        for j in range(6):
            s += K[i, j] * (xp[j] - x[j])
        e = max(lo[i] - s, s - hi[i], 0.0)
        excess = max(excess, e)
        if saturate:
            s = min(max(s, lo[i]), hi[i])
        u[i] = s
    mlp_forward(act, table, params, x, d)
    planar_drift_kernel(x, gravity, out)
    a0 = u[0] + d[0]
    a1 = u[1] + d[1]
    for i in range(6):
        out[i] += B[i, 0] * a0 + B[i, 1] * a1
    return excess


@numba.njit(cache=True)
def closed_loop_kernel(x0, t_samples, substeps, xp, up, K, B, gravity, lo, hi, saturate,
                       act, table, params, x_out, u_out, excess_out) -> None:
    """RK4 of x' = f(x) + B (u_c + d_hat(x)), u_c = u_p(t) + K (x_p(t) - x), from x0 (6,)
    over the sample times t_samples (S,), ``substeps`` equal steps per interval.

    xp (G, 6), up (G, 2): the tracking target at every stage time, G = 2 S' + 1 with
    S' = (S - 1) substeps (the step ends and midpoints in order), or G = 1 for a constant
    target. Writes the state x_out (S, 6) and input u_out (S, 2) at the samples and, per
    sample interval, the largest excess of the unclipped input over U at its stages
    excess_out (S,) (the last entry: the final sample's own input)."""
    n = t_samples.shape[0]
    const = xp.shape[0] == 1
    x = x0.copy()
    xt = np.empty(6)
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    d = np.empty(2)
    u = np.empty(2)
    j = 0
    for s in range(n):
        for c in range(6):
            x_out[s, c] = x[c]
        jj = 0 if const else j
        # the rate at the sample is the first RK4 stage of its interval
        excess = _closed_loop_rate(x, xp[jj], up[jj], K, B, gravity, lo, hi, saturate, act,
                                   table, params, d, u, k1)
        u_out[s, 0] = u[0]
        u_out[s, 1] = u[1]
        if s == n - 1:
            break
        h = (t_samples[s + 1] - t_samples[s]) / substeps
        for k in range(substeps):
            j0 = 0 if const else j
            j1 = 0 if const else j + 1
            j2 = 0 if const else j + 2
            if k > 0:
                e = _closed_loop_rate(x, xp[j0], up[j0], K, B, gravity, lo, hi, saturate,
                                      act, table, params, d, u, k1)
                excess = max(excess, e)
            for c in range(6):
                xt[c] = x[c] + 0.5 * h * k1[c]
            e = _closed_loop_rate(xt, xp[j1], up[j1], K, B, gravity, lo, hi, saturate, act,
                                  table, params, d, u, k2)
            excess = max(excess, e)
            for c in range(6):
                xt[c] = x[c] + 0.5 * h * k2[c]
            e = _closed_loop_rate(xt, xp[j1], up[j1], K, B, gravity, lo, hi, saturate, act,
                                  table, params, d, u, k3)
            excess = max(excess, e)
            for c in range(6):
                xt[c] = x[c] + h * k3[c]
            e = _closed_loop_rate(xt, xp[j2], up[j2], K, B, gravity, lo, hi, saturate, act,
                                  table, params, d, u, k4)
            excess = max(excess, e)
            for c in range(6):
                x[c] = x[c] + h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
            j += 2
        excess_out[s] = excess
    excess_out[n - 1] = excess


__all__ = ["closed_loop_kernel"]
