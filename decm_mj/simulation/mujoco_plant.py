"""The MuJoCo plant for the simulation loop: one ``MjData`` stepped with ``mj_step``.

The plant's input and the propeller disturbance are written per physics step by a
:class:`decm_mj.simulation.callback.PropellerCallback`; :meth:`MujocoPlant.activate` installs it
for the duration of a run (restoring the previous callback afterwards). Same interface as
:class:`decm_mj.simulation.ode_plant.OdePlant`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from decm_mj.dynamics.disturbance import checked_value
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback
from decm_mj.simulation.mjcf import model_ids, motor_time_constant, set_motor_thrust
from decm_mj.simulation.state import StateView


class MujocoPlant:
    """The quadrotor simulated by MuJoCo.

    model: compiled by ``decm_mj.simulation.mjcf.compile_model`` (its timestep is sim_dt; with
    ``motor_tau > 0`` its motors lag: ``lagged`` is True and :meth:`read_force` gives the
    thrust the plant actually receives); disturbance: a field d(t, x) or None.
    """

    backend = "mujoco"

    def __init__(self, model: mujoco.MjModel, disturbance=None) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.callback = PropellerCallback(model, self.data, disturbance)
        self.disturbance = disturbance
        self.sim_dt = float(model.opt.timestep)
        self._state = StateView(self.data)
        self.motor_tau = motor_time_constant(model)
        self.lagged = self.motor_tau > 0
        self._force_mv = memoryview(self.data.actuator_force)
        self._act1, self._act2 = model_ids(model).actuators

    def activate(self):
        """Context manager installing this plant's control callback."""
        return installed_control_callback(self.callback)

    def reset(self, t0: float, x0: np.ndarray, thrust0: tuple[float, float] | None = None
              ) -> None:
        """Start at time t0 (s) in paper state x0 (6,), input zero, no applied wrench; a
        lagged model's motor thrust state starts at thrust0 (N per rotor; default 0, the
        state ``mj_resetData`` leaves)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.time = float(t0)
        self._state.write(x0)
        if self.lagged and thrust0 is not None:
            set_motor_thrust(self.model, self.data, thrust0[0], thrust0[1])
        self.callback.set_input(0.0, 0.0)
        self.callback.calls = 0

    def read_force(self) -> tuple[float, float]:
        """The thrust (N per rotor) the motors applied in the latest step
        (``actuator_force``: the commanded input without a lag, the filtered one with it)."""
        f = self._force_mv
        return f[self._act1], f[self._act2]

    def set_input(self, u1: float, u2: float) -> None:
        """Hold (u1, u2) N from the next step on."""
        held = self.callback.held_input
        held[0] = u1
        held[1] = u2

    def step(self) -> None:
        """One physics step of sim_dt (the callback runs exactly once)."""
        mujoco.mj_step(self.model, self.data)

    def read_state(self, out: np.ndarray) -> np.ndarray:
        """Fill out (6,) with the paper state."""
        return self._state.read(out)

    def read_list(self) -> list[float]:
        """The paper state as a list of 6 floats (cheapest for the loop)."""
        return self._state.read_list()

    @property
    def last_disturbance(self) -> list[float]:
        """d (N per rotor) applied in the latest step, evaluated at its start."""
        return self.callback.last_disturbance

    @property
    def last_body_wrench(self) -> list[float]:
        """The body-force part (F_x, F_z, tau) applied in the latest step (N, N, N m)."""
        return self.callback.last_body_wrench

    def in_contact(self) -> bool:
        """Whether the latest step found a contact (the only collidable pairs in the scene are
        vehicle-obstacle; contacts have zero margin, so a contact means overlap)."""
        return self.data.ncon > 0

    def disturbance_at(self, t: float, x: np.ndarray) -> np.ndarray:
        """d(t, x) (2,) N, validated; zeros without a field."""
        if self.disturbance is None:
            return np.zeros(2)
        return checked_value(self.disturbance, t, x)


__all__ = ["MujocoPlant"]
