"""The shipped disturbance fields as numbers for compiled code (the batched closed loop).

:func:`field_program` turns a field of :mod:`decm_mj.dynamics.catalog` (the paper's field
with its sign and scale, none, constant, gust, push, and any of them times
``--disturbance-scale``) into a :class:`FieldProgram`: a kind code, a parameter row and,
for a gust, its mode table. Two numba kernels evaluate it as
:class:`decm_mj.simulation.callback.PropellerCallback` and
:meth:`decm_mj.simulation.mujoco_plant.MujocoPlant.disturbance_at` do:

* :func:`callback_wrench`: the matched force (d1, d2) N per rotor and the ``xfrc_applied``
  components (force x, force z, torque about y) of one physics step, from the MuJoCo state
  at the step's start and MuJoCo's time, with the callback's operations in its order (the
  paper's scalar path, ``(px - 5) ** 2`` through the C library's ``pow`` as Python does);
* :func:`field_value`: the matched force d(t, x) (``__call__``; the paper's field with its
  own formula) at a control sample that starts no physics step.

Bitwise equal to the Python fields, except the gust: its force sums the modes in index
order, while :class:`~decm_mj.dynamics.body_forces.GustField` sums them with numpy's ``@``
(the BLAS dot product, whose order and use of fused multiply-adds depend on the CPU). The
two sums differ by at most 2 n eps sum_k |a_k| (n modes, eps the float64 epsilon, a_k the
amplitudes): :func:`gust_force_bound`, tested in tests/test_batch_fields.py.

A field that is none of these (a plugin, a sum of fields) has no program: :func:`field_program`
raises :class:`NotBatchable` naming it, and the flight takes the unbatched loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from decm_mj.dynamics.body_forces import GustField, Push
from decm_mj.dynamics.catalog import ScaledField
from decm_mj.dynamics.disturbance import ConstantDisturbance, PaperDisturbance, ZeroDisturbance

#: Kind codes of a field program.
KIND_ZERO, KIND_PAPER, KIND_CONSTANT, KIND_PUSH, KIND_GUST = 0, 1, 2, 3, 4

# parameter row (P_SIZE,)
P_SCALE = 0  # the factor of ScaledField (1.0 for an unscaled field; the paper's own scale)
P_SIGN = 1  # the paper's sign
P_C1, P_C2 = 2, 3  # constant value (N per rotor)
P_T0, P_T1 = 4, 5  # push window [t0, t1) s
P_BX, P_BZ = 6, 7  # push body force (world, N)
P_HALF = 8  # a matched push's force per rotor (N)
P_MATCHED = 9  # 1.0: a matched push
P_MX, P_MZ, P_TA = 10, 11, 12  # gust mean force (N) and torque arm (m)
P_TWO = 13  # 2.0, read at run time: (p - 5) ** 2 goes through pow() as in Python
P_SIZE = 14

# gust table rows (4, n_modes): omega (rad/s), amplitude (N), phase x, phase z (rad)
G_OMEGA, G_AMP, G_PX, G_PZ = 0, 1, 2, 3


class NotBatchable(ValueError):
    """A flight the batched loop cannot fly (the reason in the message)."""


@dataclass(frozen=True)
class FieldProgram:
    """A disturbance field for the compiled kernels: ``kind`` (KIND_*), ``mode`` (the
    callback's evaluation mode: 0 none, 1 the paper's scalar path, 2 generic), ``body``
    (the field has a body-force part), ``params`` (P_SIZE,) and ``gust`` (4, n_modes)."""

    kind: int
    mode: int
    body: bool
    params: np.ndarray
    gust: np.ndarray


def _row(**values) -> np.ndarray:
    row = np.zeros(P_SIZE)
    row[P_SCALE] = 1.0
    row[P_TWO] = 2.0
    for name, value in values.items():
        row[globals()[name]] = value
    return row


def field_program(field) -> FieldProgram:
    """The program of a shipped field (see the module docstring); NotBatchable otherwise."""
    no_modes = np.zeros((4, 0))
    if field is None or type(field) is ZeroDisturbance:
        return FieldProgram(KIND_ZERO, 0, False, _row(), no_modes)
    if type(field) is PaperDisturbance:
        return FieldProgram(KIND_PAPER, 1, False,
                            _row(P_SIGN=field.sign, P_SCALE=field.scale), no_modes)
    scale = 1.0
    inner = field
    if type(field) is ScaledField:
        scale, inner = float(field.scale), field.field
    if type(inner) is ZeroDisturbance:
        return FieldProgram(KIND_CONSTANT, 2, False, _row(P_SCALE=scale), no_modes)
    if type(inner) is ConstantDisturbance:
        v = np.array(inner.value, dtype=float)
        return FieldProgram(KIND_CONSTANT, 2, False,
                            _row(P_SCALE=scale, P_C1=v[0], P_C2=v[1]), no_modes)
    if type(inner) is Push:
        a = math.radians(inner.angle_deg)  # the operations of Push.body
        return FieldProgram(KIND_PUSH, 2, True, _row(
            P_SCALE=scale, P_T0=inner.time, P_T1=inner.time + inner.duration,
            P_BX=inner.magnitude * math.cos(a), P_BZ=inner.magnitude * math.sin(a),
            P_HALF=0.5 * inner.magnitude, P_MATCHED=1.0 if inner.channel == "matched" else 0.0),
            no_modes)
    if type(inner) is GustField:
        omega, amplitude, phases = inner._table
        gust = np.ascontiguousarray(np.stack([omega, amplitude, phases[0], phases[1]]))
        return FieldProgram(KIND_GUST, 2, True, _row(
            P_SCALE=scale, P_MX=inner.mean[0], P_MZ=inner.mean[1], P_TA=inner.torque_arm),
            gust)
    raise NotBatchable(f"disturbance field {field!r} is not one the batched loop compiles "
                       "(paper, none, constant, gust, push, optionally scaled)")


def gust_force_bound(field: GustField) -> float:
    """The largest difference (N) between two float64 evaluations of a gust's force that sum
    its modes in different orders: 2 n eps (sum_k |a_k| + |mean|) for n modes (each order's
    error is at most (n - 1) eps sum |a_k| plus the rounding of the mean's addition)."""
    amplitude = field._table[1]
    n = amplitude.size
    return 2.0 * (n + 1) * np.finfo(float).eps * (float(np.sum(np.abs(amplitude)))
                                                  + max(abs(v) for v in field.mean))


@numba.njit(cache=True)
def gust_force(gust, t):
    """(F_x, F_z) N of a gust table (4, n) at time t s, modes summed in index order."""
    sx = 0.0
    sz = 0.0
    for k in range(gust.shape[1]):
        arg = gust[G_OMEGA, k] * t
        sx += gust[G_AMP, k] * math.sin(arg + gust[G_PX, k])
        sz += gust[G_AMP, k] * math.sin(arg + gust[G_PZ, k])
    return sx, sz


@numba.njit(cache=True)
def _matched(kind, p, t):
    """The matched part (d1, d2) N of a generic field (mode 2) at time t, unscaled."""
    if kind == KIND_CONSTANT:
        return p[P_C1], p[P_C2]
    if kind == KIND_PUSH:
        if p[P_MATCHED] != 0.0 and p[P_T0] <= t < p[P_T1]:
            return p[P_HALF], p[P_HALF]
    return 0.0, 0.0


@numba.njit(cache=True)
def _body(kind, p, gust, t):
    """The body part (F_x, F_z, tau) of a generic field at time t, unscaled."""
    if kind == KIND_PUSH:
        if p[P_MATCHED] == 0.0 and p[P_T0] <= t < p[P_T1]:
            return p[P_BX], p[P_BZ], 0.0
        return 0.0, 0.0, 0.0
    if kind == KIND_GUST:
        sx, sz = gust_force(gust, t)
        fx = p[P_MX] + sx
        fz = p[P_MZ] + sz
        return fx, fz, p[P_TA] * fx
    return 0.0, 0.0, 0.0


@numba.njit(cache=True)
def callback_wrench(kind, mode, body, p, gust, arm, px, pz, phi, wx, wz, w, tm):
    """One physics step's disturbance as PropellerCallback applies it: returns
    (d1, d2, w0, w2, w4), the matched force (N per rotor) and the ``xfrc_applied``
    components 0 (force x), 2 (force z) and 4 (torque about y, N m), from the MuJoCo state
    (qpos px, pz, phi; qvel wx, wz, w) at the step's start and MuJoCo's time tm (s)."""
    if mode == 0:
        d1 = 0.0
        d2 = 0.0
    else:
        c = math.cos(phi)
        s = math.sin(phi)
        vx = c * wx + s * wz
        vz = -s * wx + c * wz
        if mode == 1:
            two = p[P_TWO]
            d1 = (p[P_SIGN] * 0.5 * (vx * vx + vz * vz)
                  / ((px - 5.0) ** two + (pz - 5.0) ** two + 1.0)) * p[P_SCALE]
            d2 = d1
        else:
            m1, m2 = _matched(kind, p, tm)
            d1 = p[P_SCALE] * m1
            d2 = p[P_SCALE] * m2
    total = d1 + d2
    w0 = -math.sin(phi) * total
    w2 = math.cos(phi) * total
    w4 = -arm * (d1 - d2)
    if body:
        fx, fz, tau = _body(kind, p, gust, tm)
        w0 += p[P_SCALE] * fx
        w2 += p[P_SCALE] * fz
        w4 -= p[P_SCALE] * tau
    return d1, d2, w0, w2, w4


@numba.njit(cache=True)
def field_value(kind, p, t, x):
    """d(t, x) (d1, d2) N of the field at loop time t and paper state x (6,): the field's
    ``__call__`` (the paper's field with its own formula, as MujocoPlant.disturbance_at)."""
    if kind == KIND_ZERO:
        return 0.0, 0.0
    if kind == KIND_PAPER:
        two = p[P_TWO]
        rho = 1.0 / ((x[0] - 5.0) ** two + (x[1] - 5.0) ** two + 1.0)
        v = p[P_SIGN] * rho * 0.5 * (x[3] * x[3] + x[4] * x[4]) * p[P_SCALE]
        return v, v
    m1, m2 = _matched(kind, p, t)
    return p[P_SCALE] * m1, p[P_SCALE] * m2


__all__ = ["KIND_CONSTANT", "KIND_GUST", "KIND_PAPER", "KIND_PUSH", "KIND_ZERO", "P_SIZE",
           "FieldProgram", "NotBatchable", "callback_wrench", "field_program", "field_value",
           "gust_force", "gust_force_bound"]
