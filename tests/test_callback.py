"""The control callback: scoping, exceptions, once per step, and exact free-fall motion.

Free fall under a constant disturbance force with zero control. MuJoCo's Euler integrator is
semi-implicit: v_{n+1} = v_n + h a_n, q_{n+1} = q_n + h v_{n+1}. For a constant acceleration
a this gives v_n = v_0 + a t_n exactly and q_n = q_0 + v_0 t_n + a t_n^2 / 2 + a h t_n / 2,
so the position error of the integrator is exactly a h t / 2 (the O(sim_dt) bound
|q_n - q(t_n)| <= |a| h t_n / 2) and the velocity is exact. The tests assert the MuJoCo
trajectory equals that closed form to round-off, and that it is within the bound of the
continuous solution.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from decm_mj.dynamics.disturbance import ConstantDisturbance, PaperDisturbance, state_field
from decm_mj.params import QuadrotorParams
from decm_mj.simulation import mjcf
from decm_mj.simulation import state as ms
from decm_mj.simulation.callback import (
    PropellerCallback,
    disturbance_wrench,
    installed_control_callback,
)
from decm_mj.simulation.loop import simulate
from decm_mj.types import ControlOutput

P = QuadrotorParams()
H = 2e-4


class ZeroThrust:
    """No control thrust (ctrl 0)."""

    name = "zero"
    rate = float("nan")

    def reset(self, t0, x0, control_dt):
        pass

    def command(self, t, x):
        return ControlOutput(u=np.zeros(2), x_ref=np.zeros(6), u_ref=np.zeros(2))


class Boom(RuntimeError):
    pass


@pytest.fixture(scope="module")
def model():
    return mjcf.compile_model(sim_dt=H, contacts=False)


def sentinel(m, d):  # a previously installed callback
    pass


def test_previous_callback_is_restored_after_normal_exit_and_after_an_error():
    mujoco.set_mjcb_control(sentinel)
    try:
        with installed_control_callback(lambda m, d: None):
            assert mujoco.get_mjcb_control() is not sentinel
        assert mujoco.get_mjcb_control() is sentinel
        with pytest.raises(Boom), installed_control_callback(lambda m, d: None):
            raise Boom("inside the block")
        assert mujoco.get_mjcb_control() is sentinel
    finally:
        mujoco.set_mjcb_control(None)


def test_exception_in_a_disturbance_field_leaves_mj_step_unchanged(model):
    raised = Boom("field exploded at the wind tunnel")

    def field(x):
        raise raised

    data = mujoco.MjData(model)
    with installed_control_callback(PropellerCallback(model, data, state_field(field))):
        with pytest.raises(Boom) as info:
            mujoco.mj_step(model, data)
    assert info.value is raised
    assert mujoco.get_mjcb_control() is None


def test_exception_in_a_user_field_reaches_the_caller_of_simulate_with_its_message():
    mujoco.set_mjcb_control(sentinel)
    try:
        def field(x):
            if x[1] < 0.99:
                raise Boom(f"bad field value at p_z = {x[1]:.3f}")
            return np.zeros(2)

        with pytest.raises(Boom, match="bad field value at p_z") as info:
            simulate(ZeroThrust(), x0=[1, 1, 0, 0, 0, 0], disturbance=state_field(field),
                     duration=0.5)
        assert mujoco.get_mjcb_control() is sentinel
        partial = info.value.partial_rollout
        assert partial.summary["status"] == "error"
        assert len(partial) >= 1 and partial.x[-1, 1] >= 0.99
    finally:
        mujoco.set_mjcb_control(None)


@pytest.mark.parametrize("bad,needle", [
    (lambda x: np.zeros(3), "shape"),
    (lambda x: np.array([0.0, np.nan]), "non-finite"),
])
def test_field_returning_wrong_shape_or_nan_is_a_value_error(bad, needle):
    with pytest.raises(ValueError, match=needle):
        simulate(ZeroThrust(), x0=[1, 1, 0, 0, 0, 0], disturbance=state_field(bad),
                 duration=0.01)


def test_callback_runs_exactly_once_per_physics_step():
    seen = []

    def field(t, x):
        seen.append(t)
        return np.zeros(2)

    from decm_mj.dynamics.disturbance import time_state_field
    r = simulate(ZeroThrust(), x0=[1, 1, 0, 0, 0, 0], disturbance=time_state_field(field),
                 duration=0.1, control_dt=4 * H, sim_dt=H, log_dt=8 * H)
    steps = r.summary["physics_steps"]
    assert steps == 500
    assert r.summary["callback_calls"] == steps
    # one evaluation per step at the step's start time, plus the logged final sample
    np.testing.assert_allclose(seen[:steps], np.arange(steps) * H, atol=1e-12)
    assert len(seen) == steps + 1


def test_callback_ignores_other_data(model):
    data, other = mujoco.MjData(model), mujoco.MjData(model)
    cb = PropellerCallback(model, data, ConstantDisturbance((1.0, 1.0)))
    with installed_control_callback(cb):
        mujoco.mj_step(model, other)
    assert cb.calls == 0
    assert np.all(other.xfrc_applied == 0)


def test_wrench_equals_B_d_for_the_paper_field(model):
    data = mujoco.MjData(model)
    cb = PropellerCallback(model, data, PaperDisturbance(-1.0))
    x = np.array([4.0, 4.5, 0.4, 1.5, -0.8, 0.2])
    ms.write_state(data, x)
    cb(model, data)
    d = PaperDisturbance(-1.0)(0.0, x)
    np.testing.assert_allclose(data.xfrc_applied[mjcf.model_ids(model).body],
                               disturbance_wrench(0.4, d, P.arm), atol=1e-15)
    np.testing.assert_allclose(cb.last_disturbance, d, atol=1e-15)


def run_free_fall(model, d, x0, n):
    data = mujoco.MjData(model)
    cb = PropellerCallback(model, data, ConstantDisturbance(d))
    ms.write_state(data, x0)
    traj = np.empty((n + 1, 6))
    traj[0] = x0
    with installed_control_callback(cb):
        for k in range(n):
            mujoco.mj_step(model, data)
            traj[k + 1] = ms.read_state(data)
    assert cb.calls == n
    return traj


def test_constant_thrust_disturbance_on_a_tilted_vehicle_gives_euler_free_fall(model):
    n, phi0, d = 5000, 0.3, (1.0, 1.0)
    x0 = np.array([2.0, 3.0, phi0, 0.5, 0.2, 0.0])
    traj = run_free_fall(model, d, x0, n)
    t = np.arange(n + 1) * H
    force = (d[0] + d[1]) / P.mass
    acc = np.array([-np.sin(phi0) * force, np.cos(phi0) * force - P.gravity])
    _, qvel0 = ms.mujoco_coordinates(x0)
    v0 = qvel0[:2]
    exact = x0[:2] + v0 * t[:, None] + 0.5 * acc * t[:, None] ** 2
    euler = exact + 0.5 * acc * H * t[:, None]
    np.testing.assert_allclose(traj[:, :2], euler, rtol=0, atol=1e-10)
    assert np.all(np.abs(traj[:, :2] - exact) <= np.abs(acc) * H * t[:, None] / 2 + 1e-10)
    np.testing.assert_allclose(traj[:, 2], phi0, atol=1e-12)  # no torque: attitude held
    _, qvel = ms.mujoco_coordinates(traj)
    np.testing.assert_allclose(qvel[:, :2], v0 + acc * t[:, None], atol=1e-10)


def test_differential_disturbance_spins_the_vehicle_with_zero_net_force(model):
    n, c = 5000, 0.01
    x0 = np.array([5.0, 8.0, 0.0, 0.0, 0.0, 0.0])
    traj = run_free_fall(model, (c, -c), x0, n)
    t = np.arange(n + 1) * H
    alpha = 2 * P.arm * c / P.inertia  # phi'' = l (d1 - d2) / J
    np.testing.assert_allclose(traj[:, 2], 0.5 * alpha * t ** 2 + 0.5 * alpha * H * t,
                               atol=1e-10)
    np.testing.assert_allclose(traj[:, 5], alpha * t, atol=1e-10)
    z_exact = 8.0 - 0.5 * P.gravity * t ** 2
    np.testing.assert_allclose(traj[:, 1], z_exact - 0.5 * P.gravity * H * t, atol=1e-10)
    np.testing.assert_allclose(traj[:, 0], 5.0, atol=1e-12)


@pytest.mark.parametrize("backend,atol", [("mujoco", None), ("ode", 1e-10)])
def test_constant_force_free_fall_through_simulate(backend, atol):
    d = (2.2, 2.2)  # nearly cancels gravity: a = -0.757 m/s^2, so the run stays in X
    r = simulate(ZeroThrust(), x0=[2, 3, 0, 0, 0, 0], disturbance=ConstantDisturbance(d),
                 duration=1.0, backend=backend)
    acc = (d[0] + d[1]) / P.mass - P.gravity
    exact = 3.0 + 0.5 * acc * r.t ** 2
    err = np.abs(r.x[:, 1] - exact)
    if backend == "mujoco":
        np.testing.assert_allclose(err, np.abs(acc) * H * r.t / 2, atol=1e-9)
    else:  # RK4 is exact for constant acceleration
        assert err.max() < atol
    assert r.summary["status"] == "ok" and r.t[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(r.d_true, np.broadcast_to(d, r.d_true.shape))


def test_installing_a_non_callable_is_a_type_error():
    with pytest.raises(TypeError, match="callable"), installed_control_callback(42):
        pass


def reference_callback_writes(model, data, disturbance, held, apply_control=True):
    """What the callback writes, computed the plain way (numpy reads, StateView, the
    field's own value): (ctrl, wrench row, d)."""
    ids = mjcf.model_ids(model)
    ctrl = data.ctrl.copy()
    if apply_control:
        ctrl[ids.actuators[0]], ctrl[ids.actuators[1]] = held
    x = ms.StateView(data).read_list()
    if disturbance is None:
        d1 = d2 = 0.0
    elif isinstance(disturbance, PaperDisturbance):
        d1 = d2 = disturbance.scalar(x)
    else:
        d1, d2 = np.asarray(disturbance(float(data.time), np.array(x)), float).tolist()
    phi = float(data.qpos[2])
    arm = float(model.site_pos[int(model.actuator_trnid[ids.actuators[0], 0]), 0])
    wrench = data.xfrc_applied[ids.body].copy()
    wrench[0] = -math.sin(phi) * (d1 + d2)
    wrench[2] = math.cos(phi) * (d1 + d2)
    wrench[4] = -arm * (d1 - d2)
    return ctrl, wrench, [d1, d2]


@pytest.mark.parametrize("field", [None, PaperDisturbance(-1.0), PaperDisturbance(1.0),
                                   ConstantDisturbance((0.3, -0.1)),
                                   state_field(lambda x: np.array([x[3], -x[5]]))],
                         ids=["none", "paper-", "paper+", "constant", "user"])
@pytest.mark.parametrize("apply_control", [True, False])
def test_callback_writes_are_bitwise_the_plain_computation(model, field, apply_control):
    rng = np.random.default_rng(4)
    data = mujoco.MjData(model)
    cb = PropellerCallback(model, data, field, apply_control=apply_control)
    body = mjcf.model_ids(model).body
    for _ in range(200):
        x = rng.uniform([0, 0, -np.pi, -3, -3, -5], [10, 10, np.pi, 3, 3, 5])
        ms.write_state(data, x)
        data.time = rng.uniform(0, 10)
        held = rng.uniform(0, 6, 2).tolist()
        cb.set_input(*held)
        ctrl, wrench, d = reference_callback_writes(model, data, field, held, apply_control)
        cb(model, data)
        assert data.ctrl.tobytes() == ctrl.tobytes()
        assert data.xfrc_applied[body].tobytes() == wrench.tobytes()
        assert cb.last_disturbance == d
    assert cb.calls == 200
