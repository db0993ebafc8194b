"""The contraction law as numba kernels (the control step's last part).

:func:`law_from_metric_products` evaluates the law of :mod:`decm_mj.controllers.law` (the
robust Riemann energy condition's terms, the min-norm or cancel correction, the input set)
from M(x) gamma_s(1) and M(x*) gamma_s(0); :func:`contraction_law_kernel` forms them from
the geodesic's end tangents with two metric solves (:func:`metric_products`) first. The
fused control step (:mod:`decm_mj.controllers.step_kernel`) takes them from the energy's
endpoint partials after a converged solve, without the metric.
"""

from __future__ import annotations

import numba

from decm_mj.ccm.metric import metric_value
from decm_mj.controllers.law import clip_value, correction_scalars, rre_scalars
from decm_mj.estimation.estimator import planar_drift_kernel
from decm_mj.geodesic.linalg_kernels import cholesky_inplace, cholesky_solve

#: Scratch the law needs (Mgs1, Mgs0, f(x), W (6x6), the fallback's gamma_s(0),
#: gamma_s(1)) besides 3 K feature values.
LAW_WORK = 18 + 36 + 12
LAW_OUT = 12


@numba.njit(cache=True)
def metric_solve(kind, exps, coeffs, x, g, h, hp, hv, W, out) -> bool:
    """out = W(x)^{-1} g = M(x) g (6,); False if W(x) is not positive definite.

    W(x) from :func:`decm_mj.ccm.metric.metric_value` (the sum of
    :func:`decm_mj.ccm.metric.metric_eval` without dW/dx).
    Scratch: h, hp, hv (K,), W (6, 6).
    """
    metric_value(kind, exps, coeffs, x[2], x[3], h, hp, hv, W)
    if not cholesky_inplace(W):
        return False
    cholesky_solve(W, g, out)
    return True


@numba.njit(cache=True)
def contraction_law_kernel(kind, exps, coeffs, B, gravity, x, x_ref, u_ref, xdot_ref, gs0,
                           gs1, energy, d_check, eeb, rate, u_min, u_max, clip,
                           work, out, law, d_ref, u_last, layer) -> bool:
    """One evaluation of the law with code ``law`` (:data:`decm_mj.controllers.law.LAWS`;
    0 = min-norm, 1 = cancel; :mod:`decm_mj.controllers.law`) from the geodesic's end
    tangents: M(x) gamma_s(1) and M(x*) gamma_s(0) by two metric solves, then
    :func:`law_from_metric_products`.

    Metric (kind, exps (K, 3), coeffs (K, 6, 6)); gs0, gs1 (6,) the geodesic's end
    tangents; the other arguments and ``out`` as :func:`law_from_metric_products`.
    work: scratch (>= LAW_WORK + 3 K,). False if W(x) or W(x*) is not positive definite.
    """
    Mgs1 = work[0:6]
    Mgs0 = work[6:12]
    if not metric_products(kind, exps, coeffs, x, x_ref, gs0, gs1, work, Mgs1, Mgs0):
        return False
    law_from_metric_products(B, gravity, x, u_ref, xdot_ref, Mgs1, Mgs0, energy, d_check,
                             eeb, rate, u_min, u_max, clip, work[12:18], out, law, d_ref,
                             u_last, layer)
    return True


@numba.njit(cache=True)
def metric_products(kind, exps, coeffs, x, x_ref, gs0, gs1, work, Mgs1, Mgs0) -> bool:
    """Mgs1 = M(x) gs1 and Mgs0 = M(x*) gs0 (6,) each; work: the law's scratch (>=
    LAW_WORK + 3 K,; W and the feature values). False if W(x) or W(x*) is not positive
    definite."""
    K = exps.shape[0]
    W = work[18:54].reshape((6, 6))
    h = work[LAW_WORK:LAW_WORK + K]
    hp = work[LAW_WORK + K:LAW_WORK + 2 * K]
    hv = work[LAW_WORK + 2 * K:LAW_WORK + 3 * K]
    if not metric_solve(kind, exps, coeffs, x, gs1, h, hp, hv, W, Mgs1):
        return False
    return metric_solve(kind, exps, coeffs, x_ref, gs0, h, hp, hv, W, Mgs0)


@numba.njit(cache=True)
def law_from_metric_products(B, gravity, x, u_ref, xdot_ref, Mgs1, Mgs0, energy, d_check,
                             eeb, rate, u_min, u_max, clip, f_x, out, law, d_ref, u_last,
                             layer) -> None:
    """The law from Mgs1 = M(x) gamma_s(1) and Mgs0 = M(x*) gamma_s(0) (6,) each.

    B (6, 2); gravity m/s^2; x, xdot_ref (6,); u_ref, d_check (2,) N; energy E; eeb N;
    rate lambda 1/s; u_min, u_max (2,) N; clip: enforce U; law: the law's code; d_ref (2,)
    N: the learned disturbance at x* (the cancel law's reference); u_last (2,) N: the
    law's command of the previous sample (nan: none); layer: the robust term's boundary
    layer (energy / s, 0: the paper's term; :func:`decm_mj.controllers.law.robust_term`);
    f_x (6,) scratch.
    out = [u1, u2, phi0, saturated, satisfied, M(x) gs1 (6), end-of-hold value] (LAW_OUT,):
    the end-of-hold value is phi0 + phi1^T (u_last - u*), the RRE condition (<= 0 holds) for
    the input held since the previous sample at this sample's state and reference.
    """
    planar_drift_kernel(x, gravity, f_x)
    phi0, p0, p1 = rre_scalars(Mgs1, Mgs0, f_x, B, u_ref, d_check, xdot_ref, eeb, rate,
                               energy, layer)
    k0, k1 = correction_scalars(law, phi0, p0, p1, d_check[0] - d_ref[0],
                                d_check[1] - d_ref[1])
    u0 = u_ref[0] + k0
    u1 = u_ref[1] + k1
    saturated = False
    if clip:  # clip_to_box on two floats
        u0, hit0 = clip_value(u0, u_min[0], u_max[0])
        u1, hit1 = clip_value(u1, u_min[1], u_max[1])
        saturated = hit0 or hit1
    value = phi0 + p0 * (u0 - u_ref[0]) + p1 * (u1 - u_ref[1])
    out[0] = u0
    out[1] = u1
    out[2] = phi0
    out[3] = 1.0 if saturated else 0.0
    out[4] = 1.0 if value <= 1e-9 * max(1.0, abs(phi0)) else 0.0
    for i in range(6):
        out[5 + i] = Mgs1[i]
    out[11] = phi0 + p0 * (u_last[0] - u_ref[0]) + p1 * (u_last[1] - u_ref[1])


__all__ = ["LAW_OUT", "LAW_WORK", "contraction_law_kernel", "law_from_metric_products",
           "metric_products", "metric_solve"]
