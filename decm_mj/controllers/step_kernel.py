"""The contraction controllers' control step as ONE numba call (the loop's hot path).

:func:`control_step_kernel` runs, for one control sample, what
:class:`decm_mj.controllers.contraction.ContractionController` documents: the warm-started
geodesic (:func:`decm_mj.geodesic.kernels.solve_geodesic_core`, timed inside the call), the
fallback to the previous converged curve, the disturbance estimator
(:func:`decm_mj.estimation.estimator.planar_estimator_step`, DE-CCM only), the EEB schedule
and the control law (:func:`decm_mj.controllers.law_kernel.law_from_metric_products`, built
from :mod:`decm_mj.controllers.law`). The law needs M(x) gamma_s(1) and M(x*) gamma_s(0):
after a converged solve they are the energy's endpoint partials dE/dx / 2 and -dE/dx* / 2
(the first variation, no metric evaluation); after a failed one, the last converged
geodesic's tangents through two metric solves at this sample's endpoints
(:func:`decm_mj.controllers.law_kernel.contraction_law_kernel`'s way). It calls exactly
those kernels in the same order with the same operands, so its results are bitwise those of
calling them one by one (tests/test_step_kernel.py). With predictor feedback
(:mod:`decm_mj.controllers.predictor`, ``ibuf[I_PRED_SAMPLES]`` > 0 or a modelled motor
lag) the estimator runs first, then the prediction, and the geodesic and the law use the
predicted state; without it the order and the operands are those above. What it saves is
the Python side: numba unboxes every argument of every call (about 55 ns per array), and
the three separate calls took about 50 arguments per sample.

Buffers. Everything the step needs besides the per-sample inputs lives in two arrays the
controller owns (:class:`StepBuffers`): ``fbuf`` (float64) holds the fixed slots ``F_*``
below, then the packed metric coefficients (K, 24), the discretization (N, 2 + 2 m), the
metric coefficients (K, 6, 6), the law's scratch (LAW_WORK + 3 K) and the warm-start
history (2 (6 m + 12)); ``ibuf`` (int64) holds the slots ``I_*``, then the metric exponents
(K, 3). The geodesic solver's and the estimator's state arrays are passed as they are, so
:class:`decm_mj.geodesic.solver.GeodesicSolver` and
:class:`decm_mj.estimation.estimator.DisturbanceEstimator` (its
:attr:`~decm_mj.estimation.estimator.DisturbanceEstimator.kernel_state`) keep seeing their own
state.

Warm start. By default each solve starts from the last sample's curve (the solver's own
warm start). With ``ibuf[I_WARM_TWO_BACK]`` set (the controller setting
``geodesic_warm_start="closer"``) it starts from the curve of two samples ago when that
sample's endpoints are closer, which under the min-norm law's period-2 chattering saves
most Newton steps; the converged curves then agree with the default ones within the
solver's tolerance, not bitwise.

Return value: a non-negative code ``converged | saturated << 1 | satisfied << 2`` (see
:data:`STEP_FLAGS`), or one of the negative ``STEP_*`` error codes (nothing is written to
the outputs then; the caller raises the error with the values).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from decm_mj.controllers.law_kernel import (
    LAW_OUT,
    LAW_WORK,
    law_from_metric_products,
    metric_products,
)
from decm_mj.controllers.predictor import (
    P_LAG_BLEND,
    P_LAG_GAIN,
    P_RING,
    P_THRUST,
    P_THRUST_PRED,
    P_X,
    predict_kernel,
    predict_lag_kernel,
)
from decm_mj.estimation.estimator import CONST_SIZE, planar_estimator_step
from decm_mj.geodesic.energy_kernels import NODE_SCRATCH
from decm_mj.geodesic.kernels import (
    CODE_BAD_ENDPOINT,
    CODE_CONVERGED,
    OUT_DE_DX,
    OUT_DE_DX_STAR,
    OUT_ENERGY,
    OUT_X,
    OUT_X_STAR,
    tangents_from_partials,
)
from decm_mj.geodesic.kernels import solve_geodesic_core as _solve_geodesic
from decm_mj.geodesic.linalg_kernels import SYM_STRIDE

#: Controller codes in ``ibuf[I_CONTROLLER]``.
CONTROLLER_CODES = {"ccm": 0, "rccm": 1, "de-ccm": 2, "ad-ccm": 3}
_RCCM = 1
_DE_CCM = 2

#: Error codes of :func:`control_step_kernel` (the success codes are 0..7).
STEP_BAD_ENDPOINT = -1  # non-finite or wrongly sized geodesic endpoint
STEP_METRIC_NOT_PD = -2  # W(x) or W(x*) not positive definite in the law
STEP_BAD_ESTIMATOR_INPUT = -3  # the estimator rejected its inputs (non-finite)
#: (geodesic_converged, saturated, rre_satisfied) for each success code.
STEP_FLAGS = tuple((bool(c & 1), bool(c & 2), bool(c & 4)) for c in range(8))



def _slots(spec: tuple[tuple[str, int], ...]) -> tuple[dict[str, int], int]:
    offsets, o = {}, 0
    for name, size in spec:
        offsets[name] = o
        o += size
    return offsets, o


_F, F_FIXED = _slots((
    ("tol", 1), ("gravity", 1), ("rate", 1), ("eeb_initial", 1), ("eeb", 1),
    ("rccm_eeb", 1), ("layer", 1),
    # the last converged geodesic: energy, endpoints x*, x, endpoint partials dE/dx*, dE/dx
    ("prev_energy", 1), ("prev_geodesic", 24),
    ("u_prev", 2),  # the command of the previous sample (the estimator's input)
    ("u_last", 2),  # the law's command of the previous sample (the end-of-hold check)
    ("u_min", 2), ("u_max", 2), ("B", 12), ("B_pinv", 12), ("est_consts", CONST_SIZE),
    ("est_fx", 6), ("est_raw", 2), ("d_check", 2), ("law_out", LAW_OUT),
    # results read by the caller: energy, eeb, geodesic time (us), the end-of-hold value
    ("res", 4),
))
F_TOL, F_GRAVITY, F_RATE = _F["tol"], _F["gravity"], _F["rate"]
F_EEB_INITIAL, F_EEB, F_RCCM_EEB = _F["eeb_initial"], _F["eeb"], _F["rccm_eeb"]
F_LAYER = _F["layer"]
F_PREV_ENERGY, F_PREV_GEODESIC = _F["prev_energy"], _F["prev_geodesic"]
F_U_PREV, F_U_MIN, F_U_MAX = _F["u_prev"], _F["u_min"], _F["u_max"]
F_U_LAST = _F["u_last"]
F_B, F_B_PINV, F_EST_CONSTS = _F["B"], _F["B_pinv"], _F["est_consts"]
F_EST_FX, F_EST_RAW, F_D_CHECK = _F["est_fx"], _F["est_raw"], _F["d_check"]
F_LAW_OUT, F_RES = _F["law_out"], _F["res"]
#: M(x) gamma_s(1) (6,) of the last step (Ad-CCM's adaptation law reads it).
F_MGS1 = F_LAW_OUT + 5

_I, I_FIXED = _slots((
    ("metric_kind", 1), ("controller", 1), ("clip", 1), ("max_iter", 1),
    ("max_factor_age", 1), ("line_check", 1), ("first_update", 1), ("has_prev", 1),
    ("features", 1), ("nodes", 1), ("free", 1),
    ("warm_two_back", 1), ("history", 1), ("law", 1),
    # predictor feedback (decm_mj.controllers.predictor): D periods, ring head, q per step
    ("pred_samples", 1), ("pred_head", 1), ("pred_per_step", 1), ("pred_lag", 1),
))
I_METRIC_KIND, I_CONTROLLER, I_CLIP = _I["metric_kind"], _I["controller"], _I["clip"]
I_MAX_ITER, I_MAX_FACTOR_AGE, I_LINE_CHECK = (_I["max_iter"], _I["max_factor_age"],
                                              _I["line_check"])
I_FIRST_UPDATE, I_HAS_PREV = _I["first_update"], _I["has_prev"]
I_FEATURES, I_NODES, I_FREE = _I["features"], _I["nodes"], _I["free"]
I_WARM_TWO_BACK, I_HISTORY, I_LAW = _I["warm_two_back"], _I["history"], _I["law"]
I_PRED_SAMPLES, I_PRED_HEAD, I_PRED_PER_STEP = (_I["pred_samples"], _I["pred_head"],
                                                _I["pred_per_step"])
I_PRED_LAG = _I["pred_lag"]


@intrinsic
def monotonic_ns(typingctx):
    """CLOCK_MONOTONIC in ns (the clock of ``time.perf_counter`` on Linux), for timing
    inside numba code; a direct ``clock_gettime`` call (cacheable: no addresses baked in)."""
    sig = types.int64()

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        ts_type = ir.LiteralStructType([i64, i64])
        ts = cgutils.alloca_once(builder, ts_type)
        fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(32), ts_type.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        builder.call(fn, [ir.Constant(ir.IntType(32), 1), ts])  # 1 = CLOCK_MONOTONIC
        sec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 0))
        nsec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 1))
        return builder.add(builder.mul(sec, ir.Constant(i64, 1_000_000_000)), nsec)

    return sig, codegen


# ---------------------------------------------------------------------------- the law's inputs

@numba.njit(cache=True)
def _metric_products_of_step(kind, exps, sym_coeffs, coeffs, x, x_ref, converged, out,
                             work, fbuf, ibuf, law_work) -> tuple[bool, float]:
    """Step 1's result for the law: (ok, E) and law_work[0:12] = M(x) gamma_s(1),
    M(x*) gamma_s(0).

    A converged solve gives them without a metric evaluation, by the first variation:
    M(x) gamma_s(1) = dE/dx / 2 and M(x*) gamma_s(0) = -dE/dx* / 2 (the endpoint partials
    of the computed energy), and becomes the fallback (its energy, endpoints and partials
    into fbuf[F_PREV_*]). Otherwise the law uses the last converged geodesic's tangents (or,
    before any converged solve, this solve's) at this sample's x and x*: the tangents from
    their partials, then two metric solves; ok False if W(x) or W(x*) is not positive
    definite there.
    """
    Mgs1 = law_work[0:6]
    Mgs0 = law_work[6:12]
    # out's x*, x, dE/dx*, dE/dx (24 floats in a row), the layout of F_PREV_GEODESIC
    solved = out[OUT_X_STAR:OUT_X_STAR + 24]
    prev = fbuf[F_PREV_GEODESIC:F_PREV_GEODESIC + 24]
    if converged:
        energy = out[OUT_ENERGY]
        for i in range(6):
            Mgs1[i] = 0.5 * out[OUT_DE_DX + i]
            Mgs0[i] = -0.5 * out[OUT_DE_DX_STAR + i]
        prev[:] = solved
        fbuf[F_PREV_ENERGY] = energy
        ibuf[I_HAS_PREV] = 1
        return True, energy
    if ibuf[I_HAS_PREV] != 0:
        energy, src = fbuf[F_PREV_ENERGY], prev
    else:
        energy, src = out[OUT_ENERGY], solved
    gs0 = law_work[54:60]
    gs1 = law_work[60:66]
    tangents_from_partials(kind, exps, sym_coeffs, src[0:6], src[6:12], energy, src[12:24],
                           work[:9 * exps.shape[0] + NODE_SCRATCH], gs0, gs1)
    ok = metric_products(kind, exps, coeffs, x, x_ref, gs0, gs1, law_work, Mgs1, Mgs0)
    return ok, energy


@numba.njit(cache=True)
def _warm_start_two_back(x_ref, x, coef, out, history, ibuf) -> None:
    """Warm start from the solution of two samples ago when its endpoints are closer to
    (x_ref, x) than those of the last sample (the period-2 chattering of the min-norm law
    makes consecutive states alternate); shifts the history either way.

    history (2 (6 m + 12),): [coefficients (6 m), x* (6), x (6)] of two samples ago, then
    a swap slot; ibuf[I_HISTORY] counts the valid entries (0 after a reset).
    Closeness: ||x* - x*_j||^2 + ||x - x_j||^2 with the endpoints of sample j.
    """
    n = coef.shape[0] * coef.shape[1]
    size = n + 12
    older = history[0:size]
    last = history[size:2 * size]
    flat = coef.reshape(n)
    for i in range(n):
        last[i] = flat[i]
    for i in range(6):
        last[n + i] = out[OUT_X_STAR + i]
        last[n + 6 + i] = out[OUT_X + i]
    if ibuf[I_HISTORY] >= 2:
        d_last = 0.0
        d_older = 0.0
        for i in range(6):
            d_last += (x_ref[i] - last[n + i]) ** 2 + (x[i] - last[n + 6 + i]) ** 2
            d_older += (x_ref[i] - older[n + i]) ** 2 + (x[i] - older[n + 6 + i]) ** 2
        if d_older < d_last:
            for i in range(n):
                flat[i] = older[i]
    for i in range(size):
        older[i] = last[i]
    if ibuf[I_HISTORY] < 2:
        ibuf[I_HISTORY] += 1


# ---------------------------------------------------------------------------- the step

@numba.njit(cache=True)
def _disturbance_terms(controller, est_state, fbuf, B, x, d_hat, d_out, k, ibuf):
    """d_check (written to fbuf[F_D_CHECK:]) and the EEB of this controller: DE-CCM's
    estimator step (fed fbuf[F_U_PREV:], the input of the period that just ended) and the
    EEB schedule (Lemma 3: b_d until the first update after t = T_s); the learned value
    d_hat(x) and 0 / b_d for the others. Returns (ok, eeb); ok False: the estimator
    rejected its inputs."""
    d_check = fbuf[F_D_CHECK:F_D_CHECK + 2]
    if controller == _DE_CCM:
        ok = planar_estimator_step(est_state, fbuf[F_EST_CONSTS:F_EST_CONSTS + CONST_SIZE], B,
                          fbuf[F_B_PINV:F_B_PINV + 12].reshape((2, 6)), x,
                          fbuf[F_U_PREV:F_U_PREV + 2], d_hat, d_out,
                          fbuf[F_EST_RAW:F_EST_RAW + 2], fbuf[F_GRAVITY],
                          fbuf[F_EST_FX:F_EST_FX + 6])
        if not ok:
            return False, 0.0
        d_check[0] = d_out[0]
        d_check[1] = d_out[1]
        eeb = fbuf[F_EEB_INITIAL] if k < ibuf[I_FIRST_UPDATE] else fbuf[F_EEB]
    else:
        d_check[0] = d_hat[0]
        d_check[1] = d_hat[1]
        eeb = fbuf[F_RCCM_EEB] if controller == _RCCM else 0.0
    return True, eeb


@numba.njit(cache=True)
def _record_command(u, fbuf, ibuf, pbuf) -> None:
    """The estimator's input for the next sample, and (predictor) the command into the ring.

    Without a predictor: the command itself. With a modelled motor lag the law's u is the
    thrust it wants at the predicted time; the command is shaped through the lag,
    u <- clip(T_p + (tau_m / t_s) (u - T_p)) (T_p the predicted thrust), and the estimator
    is fed the modelled thrust over the next period (the exact filter of the applied input).
    With D > 0 the applied input of the next period is the ring's oldest entry (the command
    issued D periods ago, or the hover input), and the new command clipped to U replaces it.
    """
    delay = ibuf[I_PRED_SAMPLES]
    lag = ibuf[I_PRED_LAG] != 0
    if lag:
        g = pbuf[P_LAG_GAIN]
        for j in range(2):
            tp = pbuf[P_THRUST_PRED + j]
            v = tp + g * (u[j] - tp)
            lo = fbuf[F_U_MIN + j]
            hi = fbuf[F_U_MAX + j]
            u[j] = lo if v < lo else (hi if v > hi else v)
    if delay == 0:
        a0 = u[0]
        a1 = u[1]
    else:
        head = ibuf[I_PRED_HEAD]
        slot = P_RING + 2 * head
        a0 = pbuf[slot]
        a1 = pbuf[slot + 1]
        for j in range(2):
            lo = fbuf[F_U_MIN + j]
            hi = fbuf[F_U_MAX + j]
            pbuf[slot + j] = lo if u[j] < lo else (hi if u[j] > hi else u[j])
        ibuf[I_PRED_HEAD] = head + 1 if head + 1 < delay else 0
    if lag:
        b = pbuf[P_LAG_BLEND]
        pbuf[P_THRUST] = pbuf[P_THRUST] + (a0 - pbuf[P_THRUST]) * b
        pbuf[P_THRUST + 1] = pbuf[P_THRUST + 1] + (a1 - pbuf[P_THRUST + 1]) * b
        a0 = pbuf[P_THRUST]
        a1 = pbuf[P_THRUST + 1]
    fbuf[F_U_PREV] = a0
    fbuf[F_U_PREV + 1] = a1
    fbuf[F_U_LAST] = u[0]  # the command (the next sample's end-of-hold check)
    fbuf[F_U_LAST + 1] = u[1]


@numba.njit(cache=True, inline="always")
def _predict_ahead(controller, est_state, fbuf, B, x, d_hat, d_out, k, ibuf, pbuf, delay):
    """Step 0 of :func:`control_step_kernel` with a predictor: the estimate at the measured
    state x, then the state ``delay`` periods ahead into pbuf[P_X:P_X + 6] (with the motor
    lag when ibuf[I_PRED_LAG]). Returns (0 or a STEP_* failure code, the EEB)."""
    if not np.all(np.isfinite(x)):
        return STEP_BAD_ENDPOINT, 0.0
    ok, eeb = _disturbance_terms(controller, est_state, fbuf, B, x, d_hat, d_out, k, ibuf)
    if not ok:
        return STEP_BAD_ESTIMATOR_INPUT, eeb
    if ibuf[I_PRED_LAG] != 0:
        predict_lag_kernel(x, fbuf[F_D_CHECK:F_D_CHECK + 2], B, fbuf[F_GRAVITY], pbuf,
                           ibuf[I_PRED_HEAD], delay, ibuf[I_PRED_PER_STEP])
    else:
        predict_kernel(x, fbuf[F_D_CHECK:F_D_CHECK + 2], B, fbuf[F_GRAVITY], pbuf,
                       ibuf[I_PRED_HEAD], delay, ibuf[I_PRED_PER_STEP])
    return 0, eeb


@numba.njit(cache=True)
def control_step_kernel(x, x_ref, u_ref, xdot_ref, d_hat, d_ref, k, coef, factor, work, out,
                        istate, est_state, fbuf, ibuf, u_out, d_out, pbuf) -> int:
    """One control sample (see the module docstring).

    Per sample: x (6,) measured state; x_ref, u_ref, xdot_ref the reference row (6,),
    (2,), (6,) (tau ahead with a predictor); d_hat (2,) the learned value d_hat(x) (N);
    d_ref (2,) the learned value at the reference d_hat(x*) (N, zeros without learning;
    used by the cancel law); k the sample index since reset
    (selects the EEB). State: the geodesic solver's coef, factor, work, out, istate; the
    estimator's state array (any array for the other controllers); fbuf, ibuf
    (:class:`StepBuffers`); pbuf the predictor's buffer
    (:func:`decm_mj.controllers.predictor.make_predictor_buffer`, any float array when
    ibuf[I_PRED_SAMPLES] = 0). Outputs: u_out (2,) the law's input (before Ad-CCM's term),
    d_out (2,) the estimate (DE-CCM only), fbuf[F_RES:F_RES + 4] = energy, eeb, geodesic
    time (us), the previous command's end-of-hold value (:mod:`~decm_mj.controllers.law_kernel`),
    fbuf[F_MGS1:F_MGS1 + 6] = M(x) gamma_s(1); with a predictor pbuf[P_X:P_X + 6] = the
    predicted state the geodesic and the law used (D = ibuf[I_PRED_SAMPLES] > 0: the
    estimator runs first at x, then the state D periods ahead is predicted).
    """
    K = ibuf[I_FEATURES]
    N = ibuf[I_NODES]
    m = ibuf[I_FREE]
    exps = ibuf[I_FIXED:I_FIXED + 3 * K].reshape((K, 3))
    o = F_FIXED
    sym_coeffs = fbuf[o:o + SYM_STRIDE * K].reshape((K, SYM_STRIDE))
    o += SYM_STRIDE * K
    disc = fbuf[o:o + N * (2 + 2 * m)].reshape((N, 2 + 2 * m))
    o += N * (2 + 2 * m)
    coeffs = fbuf[o:o + 36 * K].reshape((K, 6, 6))
    o += 36 * K
    law_work = fbuf[o:o + LAW_WORK + 3 * K]
    o += LAW_WORK + 3 * K
    kind = ibuf[I_METRIC_KIND]
    B = fbuf[F_B:F_B + 12].reshape((6, 2))
    controller = ibuf[I_CONTROLLER]
    delay = ibuf[I_PRED_SAMPLES]
    predicting = delay > 0 or ibuf[I_PRED_LAG] != 0

    # 0. (predictor) the estimate at the measured state, then the state tau ahead
    x_law = x
    eeb = 0.0
    if predicting:
        status, eeb = _predict_ahead(controller, est_state, fbuf, B, x, d_hat, d_out, k, ibuf,
                                     pbuf, delay)
        if status != 0:
            return status
        x_law = pbuf[P_X:P_X + 6]

    # 1. the geodesic, warm-started; a failed solve falls back to the last converged one
    tic = monotonic_ns()
    if ibuf[I_WARM_TWO_BACK] != 0:
        if not np.all(np.isfinite(x_law)):
            return STEP_BAD_ENDPOINT  # before the history changes
        _warm_start_two_back(x_ref, x_law, coef, out, fbuf[o:o + 2 * (6 * m + 12)], ibuf)
    code = _solve_geodesic(kind, exps, sym_coeffs, disc, x_ref, x_law, fbuf[F_TOL],
                           ibuf[I_MAX_ITER], ibuf[I_MAX_FACTOR_AGE], ibuf[I_LINE_CHECK] != 0,
                           coef, factor, work, out, istate)
    fbuf[F_RES + 2] = (monotonic_ns() - tic) * 1e-3
    if code == CODE_BAD_ENDPOINT:
        return STEP_BAD_ENDPOINT
    converged = code == CODE_CONVERGED
    metric_ok, energy = _metric_products_of_step(kind, exps, sym_coeffs, coeffs, x_law,
                                                 x_ref, converged, out, work, fbuf, ibuf,
                                                 law_work)

    # 2. d_check and the EEB of this controller (done in step 0 with a predictor)
    if not predicting:
        ok, eeb = _disturbance_terms(controller, est_state, fbuf, B, x, d_hat, d_out, k, ibuf)
        if not ok:
            return STEP_BAD_ESTIMATOR_INPUT
    d_check = fbuf[F_D_CHECK:F_D_CHECK + 2]

    # 3. the law (min-norm or cancel)
    if not metric_ok:
        return STEP_METRIC_NOT_PD
    law_out = fbuf[F_LAW_OUT:F_LAW_OUT + LAW_OUT]
    law_from_metric_products(B, fbuf[F_GRAVITY], x_law, u_ref, xdot_ref, law_work[0:6],
                             law_work[6:12], energy, d_check, eeb, fbuf[F_RATE],
                             fbuf[F_U_MIN:F_U_MIN + 2], fbuf[F_U_MAX:F_U_MAX + 2],
                             ibuf[I_CLIP] != 0, law_work[12:18], law_out, ibuf[I_LAW],
                             d_ref, fbuf[F_U_LAST:F_U_LAST + 2], fbuf[F_LAYER])
    u_out[0] = law_out[0]
    u_out[1] = law_out[1]
    _record_command(u_out, fbuf, ibuf, pbuf)
    fbuf[F_RES] = energy
    fbuf[F_RES + 1] = eeb
    fbuf[F_RES + 3] = law_out[11]
    return ((1 if converged else 0) | (2 if law_out[3] != 0.0 else 0)
            | (4 if law_out[4] != 0.0 else 0))


@numba.njit(cache=True)
def add_curve_line(x_star, x, t, g) -> None:
    """g[i] += the straight part of the geodesic at t[i]: g (S, 6) holds
    ``basis @ coef`` on entry and gamma(t_i) = ((x* + x)/2 + t_i (x - x*)/2) + g[i] on exit,
    the same operations as numpy's ``0.5 * (x_star + x) + np.outer(t, 0.5 * (x - x_star))
    + g`` (elementwise, correctly rounded, so bitwise equal; no fused multiply-add)."""
    for j in range(6):
        mid = 0.5 * (x_star[j] + x[j])
        half = 0.5 * (x[j] - x_star[j])
        for i in range(t.shape[0]):
            g[i, j] = (mid + t[i] * half) + g[i, j]


class StepBuffers:
    """The controller-owned arrays of :func:`control_step_kernel`.

    Built once per controller from the metric, the geodesic solver and the plant; the
    settings of a run (estimator, rate, solver tolerances) are written by
    :meth:`configure` at every reset. ``fbuf`` (float64) and ``ibuf`` (int64) are the
    kernel's buffers; ``res`` (4,) is the view [energy, eeb, geodesic time us, end-of-hold
    value] and ``Mgs1``
    (6,) the view M(x) gamma_s(1) of the last step.
    """

    def __init__(self, metric, solver, B: np.ndarray, u_min: np.ndarray, u_max: np.ndarray,
                 gravity: float, controller: str, clip: bool, rccm_eeb: float,
                 law: int = 0, layer: float = 0.0) -> None:
        kind, exps, sym_coeffs, disc = solver.kernel_args
        K = exps.shape[0]
        m = solver.coef.shape[0]
        if sym_coeffs.shape != (K, SYM_STRIDE) or disc.shape[1] != 2 + 2 * m:
            raise ValueError("geodesic solver arrays do not match the step kernel's layout")
        coeffs = np.ascontiguousarray(metric.coeffs, dtype=float)
        self.fbuf = np.zeros(F_FIXED + sym_coeffs.size + disc.size + coeffs.size
                             + LAW_WORK + 3 * K + 2 * (6 * m + 12))
        self.ibuf = np.zeros(I_FIXED + exps.size, dtype=np.int64)
        f, i = self.fbuf, self.ibuf
        o = F_FIXED
        for a in (sym_coeffs, disc, coeffs):
            f[o:o + a.size] = a.ravel()
            o += a.size
        i[I_FIXED:] = exps.ravel()
        i[I_METRIC_KIND] = kind
        i[I_FEATURES], i[I_NODES], i[I_FREE] = K, disc.shape[0], m
        i[I_CONTROLLER] = CONTROLLER_CODES[controller]
        i[I_CLIP] = int(bool(clip))
        i[I_LAW] = int(law)
        f[F_B:F_B + 12] = np.ascontiguousarray(B, dtype=float).ravel()
        f[F_U_MIN:F_U_MIN + 2] = u_min
        f[F_U_MAX:F_U_MAX + 2] = u_max
        f[F_GRAVITY] = gravity
        f[F_RCCM_EEB] = rccm_eeb
        f[F_LAYER] = layer
        self.res = f[F_RES:F_RES + 4]
        self.Mgs1 = f[F_MGS1:F_MGS1 + 6]

    def configure(self, solver, rate: float, estimator=None, eeb_initial: float = 0.0,
                  eeb: float = 0.0, warm_two_back: bool = False, delay: int = 0,
                  per_step: int = 1, lag: bool = False) -> None:
        """Settings of a run, and a fresh start: no previous geodesic, previous command 0.
        estimator: the DE-CCM :class:`~decm_mj.estimation.estimator.DisturbanceEstimator`
        (its kernel constants, B^+ and samples per update are copied), or None; warm_two_back: warm
        start each solve from two samples ago when that is closer (otherwise from the
        last sample, the solver's own warm start); delay: the predictor's D control periods
        (0: no predictor), per_step: its control periods per RK4 step (the ring head starts
        at 0), lag: the predictor models a motor lag."""
        f, i = self.fbuf, self.ibuf
        i[I_WARM_TWO_BACK] = int(bool(warm_two_back))
        i[I_HISTORY] = 0
        f[F_TOL] = solver.tol
        i[I_MAX_ITER] = solver.max_iter
        i[I_MAX_FACTOR_AGE] = solver.max_factor_age
        i[I_LINE_CHECK] = int(bool(solver.line_check))
        f[F_RATE] = rate
        f[F_EEB_INITIAL] = eeb_initial
        f[F_EEB] = eeb
        if estimator is not None:
            f[F_EST_CONSTS:F_EST_CONSTS + CONST_SIZE] = estimator.kernel_constants
            f[F_B_PINV:F_B_PINV + 12] = estimator.B_pinv.ravel()
            i[I_FIRST_UPDATE] = estimator.samples_per_update
        i[I_HAS_PREV] = 0
        i[I_PRED_SAMPLES] = int(delay)
        i[I_PRED_HEAD] = 0
        i[I_PRED_PER_STEP] = int(per_step)
        i[I_PRED_LAG] = int(bool(lag))
        f[F_U_PREV:F_U_PREV + 2] = 0.0
        f[F_U_LAST:F_U_LAST + 2] = np.nan
        f[F_RES:F_RES + 4] = np.nan


__all__ = [
    "CONTROLLER_CODES", "I_PRED_HEAD", "STEP_BAD_ENDPOINT", "STEP_BAD_ESTIMATOR_INPUT",
    "STEP_FLAGS",
    "STEP_METRIC_NOT_PD", "StepBuffers", "add_curve_line", "control_step_kernel",
    "monotonic_ns",
]
