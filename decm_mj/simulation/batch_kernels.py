"""Numba kernels of the batched closed loop (:mod:`decm_mj.simulation.batch_loop`).

One call of :func:`advance` serves every active flight of a batch at one physics step g:
it books the physics step each flight just took (MuJoCo's contacts, the motors' thrust),
then either prepares the next sub-step of a control period (the delayed input, the
disturbance wrench) or runs the flight's control sample k = g / S: the state read from
MuJoCo's state row (the one conversion of :mod:`decm_mj.simulation.state`), the inline
verdict test, the measurement noise, the controller's compiled step
(:func:`decm_mj.controllers.step_kernel.control_step_kernel` on the flight's own buffers),
the input-delay buffer, the motor guard, the disturbance of the period's first physics
step (:mod:`decm_mj.simulation.batch_fields`), the per-sample monitors and the log row.
Everything mirrors :class:`decm_mj.simulation.closed_loop._Loop` and its
:class:`~decm_mj.simulation.closed_loop.Actuator` operation by operation, so a flight's
numbers are bitwise those of the unbatched loop.

What needs Python is flagged in ``fl_i[:, I_PY]`` and left to the driver: a contact whose
obstacle must be read from MuJoCo's contact list (``PY_CONTACT``), a sample whose inline
test failed or that follows a contact (``PY_VERDICT``: the driver runs the verdict and,
when the flight goes on, :func:`phase2` for it), a failed control step (``PY_STEP_ERROR``)
and a flight that ended (``PY_FINAL``).

Arrays: the flight comes first in every array. ``fl_i`` (N, I_SIZE) int64 and ``fl_f``
(N, F_SIZE) float64 hold each flight's scalars (slots below); the MuJoCo batch's state rows
(nsim, nstate) with the offsets in ``lay``; per-sample arrays (N, K + 1, ...) and log
arrays (N, T, ...) are written at the sample's / row's index. Every array is a view into
one of five flat buffers (float64, int64, uint8, and read-only float64 / int64: the
controller's tables are read-only, so its step is called with the argument types
``ContractionController.command`` uses, the same compiled specialization), described by
``spec`` (A_COUNT, 6): offset, ndim, shape. A call unboxes these few buffers, not ~60
arrays: numba's per-array typing and unboxing would cost more than the work of a small
batch.
"""

from __future__ import annotations

import math

import numba
from numba import prange

from decm_mj.controllers.predictor import P_X
from decm_mj.controllers.step_kernel import F_RES, control_step_kernel, monotonic_ns
from decm_mj.learning.export import mlp_forward
from decm_mj.simulation.batch_fields import callback_wrench, field_value
from decm_mj.simulation.batch_layout import (
    A_FL_I,
    F_APP,
    F_ARM,
    F_BAPP,
    F_COST,
    F_DT_C,
    F_DT_S,
    F_HI,
    F_INV_DT,
    F_LIMITS,
    F_LO,
    F_LUR,
    F_LXR,
    F_OUR,
    F_OXR,
    F_STD,
    F_T0,
    F_UC,
    F_X,
    FAIL_GEODESIC,
    FAIL_NONFINITE,
    GEO,
    GEODESIC_FAILURE_LIMIT,
    GUARD,
    I_ACTIVE,
    I_BODY,
    I_CLIPPED,
    I_CODE,
    I_CONSEC,
    I_CONTACTS,
    I_DELAY,
    I_ENDING,
    I_ESTIMATING,
    I_FAIL,
    I_FAIL_K,
    I_FIRST_STEP,
    I_HAS_OUT,
    I_HIT,
    I_K,
    I_K_CUR,
    I_K_HOLD,
    I_KIND,
    I_LAGGED,
    I_LEARNED,
    I_LOG_LAG,
    I_LOG_N,
    I_LOG_NEXT,
    I_MODE,
    I_N_MON,
    I_NOISE,
    I_OK,
    I_PENDING,
    I_PREDICTING,
    I_PY,
    I_Q_COUNT,
    I_Q_HEAD,
    I_STEP,
    I_STEPPED,
    L_ACT1,
    L_ACT2,
    L_CTRL,
    L_L,
    L_QPOS,
    L_QVEL,
    L_S,
    L_TIME,
    L_XFRC,
    PY_CONTACT,
    PY_FINAL,
    PY_INTERRUPTED,
    PY_STEP_ERROR,
    PY_VERDICT,
    ROW_CONV,
    ROW_RRE,
    ROW_SAMPLE,
    ROW_SAT,
    RRE,
    SAT,
    _v2,
    _views,
)


@numba.njit(cache=True, inline="always")
def _read_state(state, lay, f, out):
    """The paper state of flight f from its MuJoCo state row into out (6,) (StateView)."""
    q = lay[L_QPOS]
    v = lay[L_QVEL]
    phi = state[f, q + 2]
    wx = state[f, v]
    wz = state[f, v + 1]
    c = math.cos(phi)
    s = math.sin(phi)
    out[0] = state[f, q]
    out[1] = state[f, q + 1]
    out[2] = phi
    out[3] = c * wx + s * wz
    out[4] = -s * wx + c * wz
    out[5] = state[f, v + 2]


@numba.njit(cache=True, inline="always")
def _apply_wrench(f, fl_i, fl_f, params, gust, state, lay):
    """The disturbance of the physics step flight f takes next (PropellerCallback): the
    matched force (returned, N per rotor) and the wrench written into xfrc_applied."""
    q = lay[L_QPOS]
    v = lay[L_QVEL]
    d1, d2, w0, w2, w4 = callback_wrench(
        fl_i[f, I_KIND], fl_i[f, I_MODE], fl_i[f, I_BODY] != 0, params[f], gust[f],
        fl_f[f, F_ARM], state[f, q], state[f, q + 1], state[f, q + 2], state[f, v],
        state[f, v + 1], state[f, v + 2], state[f, lay[L_TIME]])
    x = lay[L_XFRC]
    state[f, x] = w0
    state[f, x + 2] = w2
    state[f, x + 4] = w4
    return d1, d2


@numba.njit(cache=True, inline="always")
def _clip(a, lo, hi):
    return lo if a < lo else (hi if a > hi else a)


@numba.njit(cache=True, inline="always")
def _set_ctrl(f, state, lay, c1, c2):
    state[f, lay[L_CTRL] + lay[L_ACT1]] = c1
    state[f, lay[L_CTRL] + lay[L_ACT2]] = c2


@numba.njit(cache=True, inline="always")
def _delay_advance(f, fl_i, fl_f, q_step, q_u, step):
    """The delayed input at physics step ``step`` (InputDelayBuffer.advance)."""
    cap = q_step.shape[1]
    while fl_i[f, I_Q_COUNT] > 0 and q_step[f, fl_i[f, I_Q_HEAD]] <= step:
        h = fl_i[f, I_Q_HEAD]
        fl_f[f, F_BAPP] = q_u[f, h, 0]
        fl_f[f, F_BAPP + 1] = q_u[f, h, 1]
        fl_i[f, I_Q_HEAD] = h + 1 if h + 1 < cap else 0
        fl_i[f, I_Q_COUNT] -= 1
    return fl_f[f, F_BAPP], fl_f[f, F_BAPP + 1]


@numba.njit(cache=True, inline="always")
def _hold(f, u1, u2, fl_i, fl_f, q_step, q_u, params, gust, state, lay):
    """The first physics step of a control period (Actuator.hold up to mj_step): the delay
    buffer, the motor guard, ctrl, the disturbance. Returns (d1, d2, clipped)."""
    n = fl_i[f, I_STEP]
    if fl_i[f, I_DELAY] == 0:
        a1 = u1
        a2 = u2
    else:
        cap = q_step.shape[1]
        slot = fl_i[f, I_Q_HEAD] + fl_i[f, I_Q_COUNT]
        if slot >= cap:
            slot -= cap
        q_step[f, slot] = n + fl_i[f, I_DELAY]
        q_u[f, slot, 0] = u1
        q_u[f, slot, 1] = u2
        fl_i[f, I_Q_COUNT] += 1
        a1, a2 = _delay_advance(f, fl_i, fl_f, q_step, q_u, n)
    c1 = _clip(a1, fl_f[f, F_LO], fl_f[f, F_HI])
    c2 = _clip(a2, fl_f[f, F_LO + 1], fl_f[f, F_HI + 1])
    _set_ctrl(f, state, lay, c1, c2)
    d1, d2 = _apply_wrench(f, fl_i, fl_f, params, gust, state, lay)
    clipped = c1 != a1 or c2 != a2
    if clipped:
        fl_i[f, I_CLIPPED] += 1
    if fl_i[f, I_LAGGED] == 0:
        fl_f[f, F_APP] = c1
        fl_f[f, F_APP + 1] = c2
        fl_f[f, F_COST] += (c1 * c1 + c2 * c2) * fl_f[f, F_DT_C]
    fl_i[f, I_STEPPED] = 1
    fl_i[f, I_FIRST_STEP] = 1
    fl_i[f, I_K_HOLD] = fl_i[f, I_K_CUR]  # the sample whose period is stepped
    return d1, d2, clipped


@numba.njit(cache=True, inline="always")
def _substep(f, fl_i, fl_f, q_step, q_u, params, gust, state, lay):
    """A later physics step of the period (Actuator.hold's sub-steps): the delayed input
    clipped into ctrl (the held input otherwise stays), the disturbance."""
    if fl_i[f, I_DELAY] != 0:
        b1, b2 = _delay_advance(f, fl_i, fl_f, q_step, q_u, fl_i[f, I_STEP])
        _set_ctrl(f, state, lay, _clip(b1, fl_f[f, F_LO], fl_f[f, F_HI]),
                  _clip(b2, fl_f[f, F_LO + 1], fl_f[f, F_HI + 1]))
    _apply_wrench(f, fl_i, fl_f, params, gust, state, lay)
    fl_i[f, I_STEPPED] = 1
    fl_i[f, I_FIRST_STEP] = 0


@numba.njit(cache=True, inline="always")
def _post_step(f, fl_i, fl_f, ncon, force, lay, l_u):
    """Book the physics step flight f just took: a contact (counted for a period's first
    step; its obstacle is read by the driver) and, with a motor lag, the thrust received
    (the logged input of the period's first step, the cost of every step)."""
    first = fl_i[f, I_FIRST_STEP] != 0
    if ncon[f] > 0:
        if first:
            fl_i[f, I_CONTACTS] += 1
            fl_i[f, I_PENDING] = 1
            fl_i[f, I_PY] |= PY_CONTACT
        elif fl_i[f, I_HIT] < 0:
            fl_i[f, I_PENDING] = 1
            fl_i[f, I_PY] |= PY_CONTACT
    if fl_i[f, I_LAGGED] != 0:
        f1 = force[f, lay[L_ACT1]]
        f2 = force[f, lay[L_ACT2]]
        if first:
            fl_f[f, F_APP] = f1
            fl_f[f, F_APP + 1] = f2
            r = fl_i[f, I_LOG_LAG]
            if r >= 0:  # the period's sample was logged before its step: its input now
                l_u[f, r, 0] = f1
                l_u[f, r, 1] = f2
                fl_i[f, I_LOG_LAG] = -1
        fl_f[f, F_COST] += (f1 * f1 + f2 * f2) * fl_f[f, F_DT_S]
    fl_i[f, I_STEP] += 1
    fl_i[f, I_STEPPED] = 0


@numba.njit(cache=True, inline="always")
def _phase1(f, k, fl_i, fl_f, state, lay):
    """Step 1 of a control sample: the state read and the inline verdict test (closed_loop
    _fly); False when the driver must decide the verdict (PY_VERDICT)."""
    x = fl_f[f, F_X:F_X + 6]
    _read_state(state, lay, f, x)
    fl_i[f, I_K_CUR] = k
    px = x[0]
    pz = x[1]
    phi = x[2]
    vx = x[3]
    vz = x[4]
    w = x[5]
    lim = fl_f[f, F_LIMITS:F_LIMITS + 7]
    inside = (lim[0] <= px <= lim[1] and lim[2] <= pz <= lim[3] and -lim[4] < phi < lim[4]
              and -lim[5] <= w <= lim[5] and vx * vx + vz * vz <= lim[6])
    if not inside or fl_i[f, I_HIT] >= 0 or fl_i[f, I_PENDING] != 0:
        fl_i[f, I_PY] |= PY_VERDICT
        return False
    return True


@numba.njit(cache=True)
def _command(f, k, i, t, fl_i, fl_f, ctrl_bufs, tables, noise, learned, scratch, s_cmd_us):
    """Step 2 of a control sample: the measured state (with noise) and the controller's
    compiled step (ContractionController.command's kernel call). Returns (code,
    d_hat(x) (2 floats)); a failed step is flagged PY_STEP_ERROR (code < 0)."""
    coef, factor, work, gout, istate, est, fbuf, ibuf, pbuf = ctrl_bufs
    tab_x, tab_u, tab_xdot, tab_dref = tables[2], tables[3], tables[4], tables[5]
    xm, u, dout, dhat, zeros2 = scratch
    act, table, mlp = learned
    xl = fl_f[f, F_X:F_X + 6]
    x_meas = xm[f]
    if fl_i[f, I_NOISE] != 0:
        for j in range(6):
            x_meas[j] = xl[j] + fl_f[f, F_STD + j] * noise[f, i, j]
    else:
        for j in range(6):
            x_meas[j] = xl[j]
    tic = monotonic_ns()
    t0 = fl_f[f, F_T0]
    kk = int((t - t0) * fl_f[f, F_INV_DT] + 0.5)
    # the controller's own argument types (read-only tables and zero learned value), so
    # that its step is the specialization ContractionController.command runs
    if fl_i[f, I_LEARNED] != 0:
        d_hat = dhat[f]
        mlp_forward(act, table, mlp, x_meas, d_hat)
        code = control_step_kernel(x_meas, tab_x[f, i], tab_u[f, i], tab_xdot[f, i], d_hat,
                                   tab_dref[f, i], kk, coef[f], factor[f], work[f], gout[f],
                                   istate[f], est[f], fbuf[f], ibuf[f], u[f], dout[f], pbuf[f])
        dh0 = d_hat[0]
        dh1 = d_hat[1]
    else:
        code = control_step_kernel(x_meas, tab_x[f, i], tab_u[f, i], tab_xdot[f, i],
                                   zeros2, tab_dref[f, i], kk, coef[f], factor[f], work[f],
                                   gout[f], istate[f], est[f], fbuf[f], ibuf[f], u[f], dout[f],
                                   pbuf[f])
        dh0 = 0.0
        dh1 = 0.0
    s_cmd_us[f, k] = (monotonic_ns() - tic) * 1e-3
    if code < 0 or kk != k:
        fl_i[f, I_CODE] = code if code < 0 else -100
        fl_i[f, I_PY] |= PY_STEP_ERROR
        return -1, dh0, dh1
    return code, dh0, dh1


@numba.njit(cache=True)
def _log_row(f, k, i, t, values, x_law, stepping, fl_i, fl_f, tables, coef, u, logs):
    """Log control sample k of flight f (closed_loop _log_sample): ``values`` = (energy,
    eeb, code, d1, d2, d_hat (2), d_est (2))."""
    (l_t, l_x, l_xr, l_u, l_uc, l_ur, l_e, l_dt, l_dl, l_de, l_eeb, l_flags, l_coef, l_xs,
     l_xl) = logs
    now_x, now_u, tab_x = tables[0], tables[1], tables[2]
    energy, eeb, code, d1, d2, dh0, dh1, de0, de1 = values
    xl = fl_f[f, F_X:F_X + 6]
    r = fl_i[f, I_LOG_N]
    l_t[f, r] = t
    for j in range(6):
        l_x[f, r, j] = xl[j]
        l_xr[f, r, j] = now_x[f, i, j]
        l_xs[f, r, j] = tab_x[f, i, j]
        l_xl[f, r, j] = x_law[j]
        fl_f[f, F_LXR + j] = now_x[f, i, j]
    for j in range(2):
        l_u[f, r, j] = fl_f[f, F_APP + j]
        l_uc[f, r, j] = u[f, j]
        l_ur[f, r, j] = now_u[f, i, j]
        fl_f[f, F_LUR + j] = now_u[f, i, j]
    if stepping and fl_i[f, I_LAGGED] != 0:
        fl_i[f, I_LOG_LAG] = r  # the thrust received is known after the step
    l_dl[f, r, 0] = dh0
    l_dl[f, r, 1] = dh1
    l_de[f, r, 0] = de0
    l_de[f, r, 1] = de1
    l_dt[f, r, 0] = d1
    l_dt[f, r, 1] = d2
    l_e[f, r] = energy
    l_eeb[f, r] = eeb
    l_flags[f, r] = ((ROW_SAT if (code & 2) != 0 else 0) | (ROW_CONV if (code & 1) != 0 else 0)
                     | (ROW_RRE if (code & 4) != 0 else 0) | ROW_SAMPLE)
    l_coef[f, r] = coef[f]
    fl_i[f, I_LOG_N] = r + 1


@numba.njit(cache=True)
def _phase2(f, k, tab_start, fl_i, fl_f, lay, ctrl_bufs, tables, noise, learned, q_step, q_u,
            params, gust, state, samples, logs, scratch):
    """Steps 2-4 of control sample k of flight f (closed_loop _fly after the verdict test)."""
    fbuf, pbuf = ctrl_bufs[6], ctrl_bufs[8]
    now_x, now_u = tables[0], tables[1]
    s_energy, s_eeb, s_x, s_d, s_flags, s_dp, s_eoh, s_pred, s_cmd_us, s_geo_us = samples
    xm, u, dout = scratch[0], scratch[1], scratch[2]
    t = fl_f[f, F_T0] + k * fl_f[f, F_DT_C]
    xl = fl_f[f, F_X:F_X + 6]
    i = k - tab_start
    code, dh0, dh1 = _command(f, k, i, t, fl_i, fl_f, ctrl_bufs, tables, noise, learned,
                              scratch, s_cmd_us)
    if code < 0:
        return
    res = fbuf[f, F_RES:F_RES + 4]
    energy = res[0]
    eeb = res[1]
    s_geo_us[f, k] = res[2]
    s_eoh[f, k] = res[3]
    if fl_i[f, I_PREDICTING] != 0:
        x_law = pbuf[f, P_X:P_X + 6]
        for j in range(6):
            s_pred[f, k, j] = x_law[j]
    else:
        x_law = xm[f]
    converged = (code & 1) != 0
    if fl_i[f, I_ESTIMATING] != 0:
        de0 = dout[f, 0]
        de1 = dout[f, 1]
    else:
        de0 = dh0
        de1 = dh1
    u1 = u[f, 0]
    u2 = u[f, 1]
    fl_f[f, F_UC] = u1
    fl_f[f, F_UC + 1] = u2
    for j in range(6):
        fl_f[f, F_OXR + j] = now_x[f, i, j]
    fl_f[f, F_OUR] = now_u[f, i, 0]
    fl_f[f, F_OUR + 1] = now_u[f, i, 1]
    fl_i[f, I_HAS_OUT] = 1
    K = fl_i[f, I_K]
    if not (math.isfinite(u1) and math.isfinite(u2)):
        fl_i[f, I_FAIL] = FAIL_NONFINITE
        fl_i[f, I_FAIL_K] = k
        fl_i[f, I_OK] = 0
    ok = fl_i[f, I_OK] != 0
    stepping = k < K and ok
    if stepping:
        d1, d2, clipped = _hold(f, u1, u2, fl_i, fl_f, q_step, q_u, params, gust, state, lay)
    else:
        d1, d2 = field_value(fl_i[f, I_KIND], params[f], t, xl)
        clipped = False
    # monitors (RunStatistics.sample_lists)
    s_energy[f, k] = energy
    s_eeb[f, k] = eeb
    s_flags[f, k] = (((SAT if (code & 2) != 0 else 0) | (RRE if (code & 4) != 0 else 0)
                      | (GEO if converged else 0)) | (GUARD if clipped else 0))
    for j in range(6):
        s_x[f, k, j] = xl[j]
    s_d[f, k, 0] = de0
    s_d[f, k, 1] = de1
    s_d[f, k, 2] = d1
    s_d[f, k, 3] = d2
    s_dp[f, k, 0] = xl[0] - now_x[f, i, 0]
    s_dp[f, k, 1] = xl[1] - now_x[f, i, 1]
    fl_i[f, I_N_MON] = k + 1
    if converged:
        fl_i[f, I_CONSEC] = 0
    else:
        fl_i[f, I_CONSEC] += 1
        if fl_i[f, I_CONSEC] >= GEODESIC_FAILURE_LIMIT and ok:
            fl_i[f, I_FAIL] = FAIL_GEODESIC
            fl_i[f, I_FAIL_K] = k
            fl_i[f, I_OK] = 0
            ok = False
    log_next = fl_i[f, I_LOG_NEXT]
    if k == log_next or k == K or not ok:
        if k == log_next:
            fl_i[f, I_LOG_NEXT] = log_next + lay[L_L]
        _log_row(f, k, i, t, (energy, eeb, code, d1, d2, dh0, dh1, de0, de1), x_law, stepping,
                 fl_i, fl_f, tables, ctrl_bufs[0], u, logs)
    if k >= K or not ok:
        if stepping:
            fl_i[f, I_ENDING] = 1  # after this period's physics steps
        else:
            fl_i[f, I_ACTIVE] = 0
            fl_i[f, I_PY] |= PY_FINAL


@numba.njit(cache=True, inline="always")
def _finish_call(fl_i, ids_out):
    """(flights with a Python flag, flights that step: their ids into ids_out)."""
    flagged = 0
    stepping = 0
    for f in range(fl_i.shape[0]):
        if fl_i[f, I_PY] != 0:
            flagged += 1
        if fl_i[f, I_STEPPED] != 0:
            ids_out[stepping] = f
            stepping += 1
    return flagged, stepping


@numba.njit(cache=True, parallel=True, nogil=True)
def advance(g, tab_start, interrupt, F, I, U, R, RI, spec, state, ncon, force, ids_out):
    """Physics step g of every active flight (see the module docstring). Returns (flights
    with a Python flag, flights to step: their ids in ids_out (int32)). ``interrupt``
    (Ctrl-C seen before a control sample): the flights book their last physics step and
    stop before the sample (PY_INTERRUPTED)."""
    (fl_i, fl_f, lay, ctrl_bufs, tables, noise, learned, q_step, q_u, params, gust, samples,
     logs, scratch) = _views(F, I, U, R, RI, spec)
    n = fl_i.shape[0]
    S = lay[L_S]
    for f in prange(n):
        if fl_i[f, I_ACTIVE] == 0:
            continue
        if fl_i[f, I_STEPPED] != 0:
            _post_step(f, fl_i, fl_f, ncon, force, lay, logs[3])
        if fl_i[f, I_ENDING] != 0:
            fl_i[f, I_ACTIVE] = 0
            fl_i[f, I_PY] |= PY_FINAL
            continue
        if interrupt != 0 and g % S == 0:
            fl_i[f, I_ACTIVE] = 0
            fl_i[f, I_PY] |= PY_FINAL | PY_INTERRUPTED
            continue
        if g % S != 0:
            _substep(f, fl_i, fl_f, q_step, q_u, params, gust, state, lay)
            continue
        k = g // S
        if _phase1(f, k, fl_i, fl_f, state, lay):
            _phase2(f, k, tab_start, fl_i, fl_f, lay, ctrl_bufs, tables, noise, learned, q_step,
                    q_u, params, gust, state, samples, logs, scratch)
    return _finish_call(fl_i, ids_out)


@numba.njit(cache=True, parallel=True, nogil=True)
def phase2(ids, g, tab_start, F, I, U, R, RI, spec, state, ids_out):
    """Steps 2-4 of sample g / S for the flights ``ids`` whose verdict the driver found
    None; returns what :func:`advance` returns."""
    (fl_i, fl_f, lay, ctrl_bufs, tables, noise, learned, q_step, q_u, params, gust, samples,
     logs, scratch) = _views(F, I, U, R, RI, spec)
    k = g // lay[L_S]
    for j in prange(ids.shape[0]):
        _phase2(ids[j], k, tab_start, fl_i, fl_f, lay, ctrl_bufs, tables, noise, learned,
                q_step, q_u, params, gust, state, samples, logs, scratch)
    return _finish_call(fl_i, ids_out)


@numba.njit(cache=True)
def stepping_ids(I, spec, ids_out):
    """The flights that step next (their ids into ids_out); returns how many."""
    return _finish_call(_v2(I, spec, A_FL_I), ids_out)[1]


__all__ = ["advance", "phase2", "stepping_ids"]
