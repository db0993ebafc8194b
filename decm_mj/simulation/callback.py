"""The MuJoCo control callback: the plant's input and the propeller disturbance, per step.

MuJoCo calls ``mjcb_control(model, data)`` once inside every ``mj_step`` (and every
``mj_forward``) with the Euler/implicitfast integrators. :class:`PropellerCallback` writes

* the held input u (N, what the plant receives) into ``data.ctrl`` of motors u1, u2, and
* the disturbance d(t, x) (N per rotor, matched: x' += B d) as an external wrench on body
  ``quad`` through ``data.xfrc_applied``: force (d1 + d2) along body z and torque
  l (d1 - d2) about the hinge axis (0, -1, 0). This is exactly B d for the paper's model, and
  keeps ctrl free of d, so the ctrlrange guard never clips the disturbance;
* a field's body-force part (:mod:`decm_mj.dynamics.body_forces`: world-frame force (F_x, F_z)
  and torque tau in the sense of positive phi), added to the same wrench.

The callback is process-global in MuJoCo; install it only through
:func:`installed_control_callback`, a context manager that restores the previous callback on
exit, also when an exception escapes. An exception raised inside the callback (e.g. by a user
disturbance field) propagates out of ``mj_step`` unchanged (same object; MuJoCo 4.0.1
behaviour, asserted in tests/test_callback.py). Compile models *before* installing: MuJoCo
cannot compile while a Python callback is installed.

The callback ignores calls for any ``MjData`` other than its own, so other simulations
(e.g. scratch data of the collision audit) are unaffected while it is installed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import mujoco
import numpy as np

from decm_mj.dynamics.body_forces import checked_body, has_body_force
from decm_mj.dynamics.disturbance import checked_value, evaluation_mode
from decm_mj.params import INPUT_DIM
from decm_mj.simulation.mjcf import model_ids
from decm_mj.simulation.state import StateView

_cos, _sin = math.cos, math.sin

ControlCallback = Callable[[mujoco.MjModel, mujoco.MjData], None]


@contextmanager
def installed_control_callback(callback: ControlCallback | None) -> Iterator[None]:
    """Install ``callback`` as MuJoCo's ``mjcb_control`` for the ``with`` block.

    The previously installed callback (or None) is restored on exit, also on error.
    """
    if callback is not None and not callable(callback):
        raise TypeError(f"control callback must be callable or None, got {callback!r}")
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(callback)
    try:
        yield
    finally:
        mujoco.set_mjcb_control(previous)


class PropellerCallback:
    """``mjcb_control`` for one (model, data) of the quadrotor: held input + disturbance.

    Parameters
    ----------
    model, data : the compiled quadrotor (``decm_mj.simulation.mjcf.compile_model``) and its data.
    disturbance : a field d(t, x) (``decm_mj.dynamics.disturbance``); None = no disturbance. The
        paper field takes a scalar fast path; any other field is evaluated once per step and
        validated (shape (2,), finite: ValueError naming the value and time).
    apply_control : write :attr:`held_input` into ``data.ctrl`` every step (False leaves ctrl
        to someone else, e.g. dm_control's ``set_control``).

    Attributes (read/written by the simulation loop)
    ----------
    held_input : list [u1, u2] (N), zero-order hold of the plant's input; initially zeros.
    last_disturbance : list [d1, d2] (N), the disturbance applied in the latest step.
    last_body_wrench : list [F_x, F_z, tau] (N, N, N m), the body-force part applied in the
        latest step (zeros for a field without one).
    calls : number of callback invocations for this data.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, disturbance=None,
                 apply_control: bool = True) -> None:
        ids = model_ids(model)
        self._data = data
        self._state = StateView(data)
        self._act1, self._act2 = ids.actuators
        # memoryviews of MuJoCo's buffers (the wrench: the body's row of xfrc_applied):
        # element reads/writes without numpy's per-item overhead
        self._qpos_mv = memoryview(data.qpos)
        self._ctrl_mv = memoryview(data.ctrl)
        self._wrench_mv = memoryview(data.xfrc_applied[ids.body])
        site = int(model.actuator_trnid[ids.actuators[0], 0])
        self._arm = float(model.site_pos[site, 0])
        self.apply_control = bool(apply_control)
        self.held_input = [0.0, 0.0]
        self.last_disturbance = [0.0, 0.0]
        self.last_body_wrench = [0.0, 0.0, 0.0]
        self.calls = 0
        self.set_disturbance(disturbance)

    def set_disturbance(self, disturbance) -> None:
        """Replace the disturbance field (None = zero)."""
        self._mode = evaluation_mode(disturbance)
        self._body = has_body_force(disturbance)
        self.disturbance = disturbance

    def set_input(self, u1: float, u2: float) -> None:
        """Hold (u1, u2) (N) from the next physics step on."""
        self.held_input[0] = u1
        self.held_input[1] = u2

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        # the hot path (once per physics step): locals, memoryviews for the element writes,
        # the paper state from StateView (the one MuJoCo -> paper conversion)
        if data is not self._data:
            return
        self.calls += 1
        if self.apply_control:
            held = self.held_input
            ctrl = self._ctrl_mv
            ctrl[self._act1] = held[0]
            ctrl[self._act2] = held[1]
        mode = self._mode
        if mode == 0:
            d1 = d2 = 0.0
            phi = self._qpos_mv[2]
        else:
            x = self._state.read_list()
            phi = x[2]
            if mode == 1:
                d1 = d2 = self.disturbance.scalar(x)
            else:
                d1, d2 = checked_value(self.disturbance, float(data.time), np.array(x)).tolist()
        last = self.last_disturbance
        last[0] = d1
        last[1] = d2
        total = d1 + d2
        wrench = self._wrench_mv
        wrench[0] = -_sin(phi) * total
        wrench[2] = _cos(phi) * total
        wrench[4] = -self._arm * (d1 - d2)
        if self._body:  # world force and torque outside the matched channel
            fx, fz, tau = checked_body(self.disturbance, float(data.time), np.array(x)).tolist()
            body = self.last_body_wrench
            body[0], body[1], body[2] = fx, fz, tau
            wrench[0] += fx
            wrench[2] += fz
            wrench[4] -= tau  # the hinge axis is (0, -1, 0)


def disturbance_wrench(phi: float, d: np.ndarray, arm: float) -> np.ndarray:
    """The xfrc_applied row (6,) [force_world (3), torque_world (3)] equivalent to B d.

    phi (rad), d (2,) N per rotor, arm l (m). Force (d1 + d2) along body z = (-sin phi, 0,
    cos phi); torque l (d1 - d2) about the hinge axis (0, -1, 0).
    """
    d = np.asarray(d, dtype=float)
    if d.shape != (INPUT_DIM,):
        raise ValueError(f"disturbance must have shape (2,), got {d.shape}")
    total = d[0] + d[1]
    return np.array([-math.sin(phi) * total, 0.0, math.cos(phi) * total,
                     0.0, -arm * (d[0] - d[1]), 0.0])


__all__ = ["ControlCallback", "PropellerCallback", "disturbance_wrench",
           "installed_control_callback"]
