"""Predictor feedback for an input delay: the state tau ahead from the controller's model.

A plant with an input delay tau applies at t the command issued at t - tau. At a control
sample t_k the commands issued at t_k - tau, ..., t_k - h (h = control_dt) are already on
their way and fix the input over [t_k, t_k + tau); the command computed now acts from
t_k + tau on. The predictor integrates the controller's own model over that window,

    x' = f(x) + B (u_applied(t) + d),  x(t_k) = x_k (the measured state),

with d held constant at the present disturbance estimate (DE-CCM's filtered estimate, the
learned value d_hat(x_k) for CCM / RCCM, 0 without learning), and the contraction law is
evaluated at the predicted state x_p ~ x(t_k + tau) against the reference tau ahead
(x*(t_k + tau), u*(t_k + tau), the held goal beyond the plan's end).

Steps. The delay is D = tau / h control periods (a whole number, :func:`delay_samples`).
RK4 steps span q = max(1, round(PREDICTOR_STEP_S / h)) control periods (1 ms at the
default h = 0.2 ms), the last step the remaining D mod q periods; over each step the input
is the mean of the commands it spans (the input enters x' linearly through the constant B,
so the input's integral over the step is exact). The local error of one RK4 step is
O(h_p^5); its bound is derived in tests/test_predictor.py.

What the plant gets (decm_mj.simulation.delay): the command issued D periods earlier, or
the nominal hover input m g / 2 per rotor before the first delayed command arrives, then
clipped to the motors' ctrlrange, which equals U = [0, 1.5 m g]^2. The predictor's input
history (the ring buffer below) therefore starts filled with the controller's nominal
hover input and stores each new command clipped to U: during the first tau it predicts
the hover input, the same as the plant receives.

Buffer ``pbuf`` (float64), layout ``P_*``: the control period h (s), the predicted state
(6), RK4 scratch (5 x 6), the step's mean input (2), then the ring of the last D commands
(D, 2), the oldest first from the head index kept by the caller.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from decm_mj.estimation.estimator import planar_drift_kernel
from decm_mj.params import DEFAULT_MOTOR_TAU, whole_multiple

#: The predictor's RK4 step (s): a whole number of control periods (at least one).
PREDICTOR_STEP_S = 1e-3
#: The predictor settings of the contraction controllers.
PREDICTORS = ("none", "model")

P_DT = 0
P_X = 1
P_WORK = 7  # RK4 scratch: 5 x 8 (the lag-aware prediction integrates 8 states)
P_U = P_WORK + 40
# motor-lag model (tau_m > 0): 1 / tau_m, the per-period blend 1 - exp(-h / tau_m), the
# shaping gain tau_m / t_s, the modelled thrust now (2) and the predicted thrust (2)
P_LAG_INV_TAU = P_U + 2
P_LAG_BLEND = P_LAG_INV_TAU + 1
P_LAG_GAIN = P_LAG_BLEND + 1
P_THRUST = P_LAG_GAIN + 1
P_THRUST_PRED = P_THRUST + 2
P_Z = P_THRUST_PRED + 2  # the lag-aware prediction's state (x, T) (8)
P_RING = P_Z + 8


def delay_samples(assumed_delay: float, control_dt: float) -> int:
    """D = assumed_delay / control_dt (>= 0); ValueError unless a whole number."""
    if assumed_delay == 0.0:
        return 0
    return whole_multiple("assumed delay", assumed_delay, "control_dt", control_dt)


def samples_per_step(control_dt: float) -> int:
    """q: control periods per RK4 step of the predictor (PREDICTOR_STEP_S rounded, >= 1)."""
    return max(1, round(PREDICTOR_STEP_S / control_dt))


def make_predictor_buffer(delay: int, control_dt: float, hover: np.ndarray,
                          motor_tau: float = DEFAULT_MOTOR_TAU, shaping_time: float = 0.0
                          ) -> np.ndarray:
    """A fresh ``pbuf`` for D = ``delay`` periods of ``control_dt`` s, the ring filled with
    the hover input (2,) N (what the plant gets before the first delayed command); with a
    modelled motor lag ``motor_tau`` > 0 (s) the thrust state starts at hover (as the
    plant's) and commands are shaped with the gain motor_tau / shaping_time."""
    pbuf = np.zeros(P_RING + 2 * max(delay, 0))
    pbuf[P_DT] = control_dt
    pbuf[P_THRUST:P_THRUST + 2] = hover
    pbuf[P_THRUST_PRED:P_THRUST_PRED + 2] = hover
    if motor_tau > 0:
        pbuf[P_LAG_INV_TAU] = 1.0 / motor_tau
        pbuf[P_LAG_BLEND] = -math.expm1(-control_dt / motor_tau)
        pbuf[P_LAG_GAIN] = motor_tau / shaping_time
    for j in range(delay):
        pbuf[P_RING + 2 * j:P_RING + 2 * j + 2] = hover
    return pbuf


@numba.njit(cache=True)
def _deriv(x, u, d, B, gravity, out) -> None:
    """out = f(x) + B (u + d) (6,) of the planar quadrotor."""
    planar_drift_kernel(x, gravity, out)
    a0 = u[0] + d[0]
    a1 = u[1] + d[1]
    for i in range(6):
        out[i] += B[i, 0] * a0 + B[i, 1] * a1


@numba.njit(cache=True)
def rk4_step(x, u, d, B, gravity, h, work, x_out) -> None:
    """One classical RK4 step of x' = f(x) + B (u + d) with u, d held, step h (s).
    x, x_out (6,) (may be the same array); work (>= 30,) scratch."""
    k1 = work[0:6]
    k2 = work[6:12]
    k3 = work[12:18]
    k4 = work[18:24]
    xt = work[24:30]
    _deriv(x, u, d, B, gravity, k1)
    for i in range(6):
        xt[i] = x[i] + 0.5 * h * k1[i]
    _deriv(xt, u, d, B, gravity, k2)
    for i in range(6):
        xt[i] = x[i] + 0.5 * h * k2[i]
    _deriv(xt, u, d, B, gravity, k3)
    for i in range(6):
        xt[i] = x[i] + h * k3[i]
    _deriv(xt, u, d, B, gravity, k4)
    for i in range(6):
        x_out[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@numba.njit(cache=True)
def _lag_deriv(z, u, d, B, gravity, inv_tau, out) -> None:
    """out = (f(x) + B (T + d), (u - T) / tau_m) (8,) for z = (x, T) (8,)."""
    planar_drift_kernel(z[0:6], gravity, out[0:6])
    a0 = z[6] + d[0]
    a1 = z[7] + d[1]
    for i in range(6):
        out[i] += B[i, 0] * a0 + B[i, 1] * a1
    out[6] = (u[0] - z[6]) * inv_tau
    out[7] = (u[1] - z[7]) * inv_tau


@numba.njit(cache=True)
def rk4_lag_step(z, u, d, B, gravity, inv_tau, h, work) -> None:
    """One RK4 step, in place, of the state with the thrusts z = (x, T) (8,) through the
    first-order lag T' = (u - T) / tau_m, u and d held. work (>= 40,) scratch."""
    k1 = work[0:8]
    k2 = work[8:16]
    k3 = work[16:24]
    k4 = work[24:32]
    zt = work[32:40]
    _lag_deriv(z, u, d, B, gravity, inv_tau, k1)
    for i in range(8):
        zt[i] = z[i] + 0.5 * h * k1[i]
    _lag_deriv(zt, u, d, B, gravity, inv_tau, k2)
    for i in range(8):
        zt[i] = z[i] + 0.5 * h * k2[i]
    _lag_deriv(zt, u, d, B, gravity, inv_tau, k3)
    for i in range(8):
        zt[i] = z[i] + h * k3[i]
    _lag_deriv(zt, u, d, B, gravity, inv_tau, k4)
    for i in range(8):
        z[i] = z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@numba.njit(cache=True, inline="always")
def _mean_input(pbuf, head, j, n, delay, u) -> None:
    """u (2,) = the mean of the ring's commands j..j+n-1 after the oldest (at ``head``)."""
    s0 = 0.0
    s1 = 0.0
    for m in range(n):
        slot = head + j + m
        if slot >= delay:
            slot -= delay
        s0 += pbuf[P_RING + 2 * slot]
        s1 += pbuf[P_RING + 2 * slot + 1]
    u[0] = s0 / n
    u[1] = s1 / n


@numba.njit(cache=True)
def predict_lag_kernel(x, d, B, gravity, pbuf, head, delay, per_step) -> None:
    """The lag-aware prediction: (x, T) ``delay`` periods ahead from x and the
    modelled thrust pbuf[P_THRUST:], the ring's commands through the lag; writes
    pbuf[P_X:] and pbuf[P_THRUST_PRED:]. Steps as in :func:`predict_kernel`."""
    dt = pbuf[P_DT]
    work = pbuf[P_WORK:P_WORK + 40]
    u = pbuf[P_U:P_U + 2]
    z = pbuf[P_Z:P_Z + 8]
    for i in range(6):
        z[i] = x[i]
    z[6] = pbuf[P_THRUST]
    z[7] = pbuf[P_THRUST + 1]
    j = 0
    while j < delay:
        n = per_step if delay - j >= per_step else delay - j
        _mean_input(pbuf, head, j, n, delay, u)
        rk4_lag_step(z, u, d, B, gravity, pbuf[P_LAG_INV_TAU], n * dt, work)
        j += n
    for i in range(6):
        pbuf[P_X + i] = z[i]
    pbuf[P_THRUST_PRED] = z[6]
    pbuf[P_THRUST_PRED + 1] = z[7]


@numba.njit(cache=True)
def predict_kernel(x, d, B, gravity, pbuf, head, delay, per_step) -> None:
    """pbuf[P_X:P_X + 6] = the state ``delay`` control periods ahead of x (6,) under the
    ring's commands (oldest at ``head``) and the disturbance d (2,) N held; RK4 steps of
    ``per_step`` periods (the last one shorter), each with the mean input it spans."""
    dt = pbuf[P_DT]
    xp = pbuf[P_X:P_X + 6]
    work = pbuf[P_WORK:P_WORK + 30]
    u = pbuf[P_U:P_U + 2]
    for i in range(6):
        xp[i] = x[i]
    j = 0
    while j < delay:
        n = per_step if delay - j >= per_step else delay - j
        _mean_input(pbuf, head, j, n, delay, u)
        rk4_step(xp, u, d, B, gravity, n * dt, work, xp)
        j += n


__all__ = [
    "PREDICTORS",
    "PREDICTOR_STEP_S",
    "P_LAG_BLEND",
    "P_LAG_GAIN",
    "P_RING",
    "P_THRUST",
    "P_THRUST_PRED",
    "P_X",
    "delay_samples",
    "make_predictor_buffer",
    "predict_kernel",
    "predict_lag_kernel",
    "rk4_step",
    "samples_per_step",
]
