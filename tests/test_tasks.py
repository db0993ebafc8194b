"""The dm_control task suite: registry, determinism, specs, rewards, action bounds, the
per-substep control and disturbance, and the scoped callback."""

from __future__ import annotations

import math

import dm_env
import mujoco
import numpy as np
import pytest
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control

import tasks
from decm_mj.dynamics.disturbance import PaperDisturbance, time_state_field
from decm_mj.params import EXPLORATION_TASKS, NAVIGATION_TASKS, QuadrotorParams, input_set
from decm_mj.planning.trajectory import Trajectory
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback
from decm_mj.simulation.mjcf import MjcfError, compile_model, ctrl_guard
from decm_mj.simulation.mujoco_plant import MujocoPlant
from decm_mj.suite.quad2d import OBSERVATION_KEYS, Quad2DTracking
from decm_mj.suite.reference import StraightLineReference

PARAMS = QuadrotorParams()
HOVER = PARAMS.hover_thrust
U = input_set()
SUBSTEP_DT = 2e-3  # 10 physics steps per action in the substep tests


def random_actions(n: int, seed: int = 7) -> np.ndarray:
    """Thrusts (n, 2) within U around hover, so the vehicle moves and d(x) is non-zero."""
    rng = np.random.default_rng(seed)
    return np.clip(HOVER + rng.uniform(-1.5, 1.5, (n, 2)), U.lo, U.hi)


def rollout(env: control.Environment, actions: np.ndarray) -> list[dm_env.TimeStep]:
    steps = [env.reset()]
    for a in actions:
        steps.append(env.step(a))
    return steps


# ---------------------------------------------------------------------------- registry
def test_registry_holds_every_task_with_its_tag():
    assert tasks.ALL_TASKS == tuple(t.name for t in NAVIGATION_TASKS + EXPLORATION_TASKS)
    assert set(tasks.NAVIGATION_TASKS) == {"task1", "task2", "task3"}
    assert set(tasks.EXPLORATION_TASKS) == {f"explore{i}" for i in range(1, 10)}
    assert set(tasks.TAGS) == {"navigation", "exploration"}
    assert set(tasks.SUITE.tagged("navigation", "exploration")) == set()


def test_unknown_task_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown task 'task4'") as info:
        tasks.load("task4")
    for name in tasks.ALL_TASKS:
        assert name in str(info.value)


# ---------------------------------------------------------------------- every task
@pytest.mark.parametrize("name", tasks.ALL_TASKS)
def test_task_sweep(name):
    """Same seed -> identical trajectories; other seed -> other start; observations finite
    and matching their specs; reward in [0, 1]; action spec = U = the motors' ctrlrange."""
    spec = {t.name: t for t in NAVIGATION_TASKS + EXPLORATION_TASKS}[name]
    actions = random_actions(40)
    kwargs = {"control_dt": SUBSTEP_DT, "start_noise": 0.3}
    runs = [rollout(tasks.load(name, random=seed, **kwargs), actions) for seed in (3, 3, 4)]
    for a, b in zip(runs[0], runs[1], strict=True):
        for key in OBSERVATION_KEYS:
            np.testing.assert_array_equal(a.observation[key], b.observation[key])
        assert a.reward == b.reward
    assert not np.array_equal(runs[0][0].observation["state"], runs[2][0].observation["state"])

    env = tasks.load(name, random=3, **kwargs)
    obs_spec = env.observation_spec()
    assert tuple(obs_spec) == OBSERVATION_KEYS
    for ts in runs[0]:
        assert tuple(ts.observation) == OBSERVATION_KEYS
        for key, value in ts.observation.items():
            obs_spec[key].validate(value)
            assert np.all(np.isfinite(value))
        np.testing.assert_array_equal(
            ts.observation["tracking_error"],
            ts.observation["state"] - ts.observation["reference"])
    rewards = np.array([ts.reward for ts in runs[0][1:]])
    assert np.all((rewards >= 0.0) & (rewards <= 1.0))
    assert runs[0][0].step_type == dm_env.StepType.FIRST

    # start: the actual start (within the start noise), at rest and level
    x0 = runs[0][0].observation["state"]
    assert np.all(np.abs(x0[:2] - spec.actual_start) <= 0.3)
    np.testing.assert_array_equal(x0[2:], 0.0)
    # the default reference is the nominal plan: it starts at the planned start, at rest
    # (an Ipopt equality constraint, met to ~1e-25)
    np.testing.assert_allclose(runs[0][0].observation["reference"],
                               spec.state(spec.planned_start), rtol=0, atol=1e-12)

    a_spec = env.action_spec()
    np.testing.assert_array_equal(a_spec.minimum, U.lo)
    np.testing.assert_array_equal(a_spec.maximum, U.hi)
    np.testing.assert_allclose(ctrl_guard(env.physics.model.ptr), np.c_[U.lo, U.hi],
                               rtol=1e-6)
    assert env.control_timestep() == pytest.approx(SUBSTEP_DT, rel=1e-12)


def test_without_noise_the_start_is_exactly_the_actual_start():
    for spec in NAVIGATION_TASKS:
        ts = tasks.load(spec.name).reset()
        np.testing.assert_array_equal(ts.observation["state"], spec.state(spec.actual_start))


# -------------------------------------------------------- control and disturbance per step
def test_every_substep_applies_the_action_and_the_disturbance():
    """A probe disturbance field (called by the callback after it wrote ctrl) records ctrl
    and the time on every physics step: 10 calls per action, each with that action's ctrl."""
    log = []
    env_box = {}

    def probe(t, x):
        log.append((t, env_box["env"].physics.data.ctrl.copy()))
        return PaperDisturbance(-1.0)(t, x)

    env = tasks.load("explore1", control_dt=SUBSTEP_DT, disturbance=time_state_field(probe))
    env_box["env"] = env
    env.reset()
    actions = random_actions(6)
    sim_dt = env.physics.model.opt.timestep
    for k, a in enumerate(actions):
        log.clear()
        t_start = env.physics.time()
        env.step(a)
        assert len(log) == 10, f"action {k}: callback ran {len(log)} times, expected 10"
        for j, (t, ctrl) in enumerate(log):
            np.testing.assert_array_equal(ctrl, a)
            assert t == pytest.approx(t_start + j * sim_dt, abs=1e-12)
        # the actuator force of the last substep is the action (gear 1, within ctrlrange)
        np.testing.assert_array_equal(env.physics.data.actuator_force, a)


def test_environment_matches_the_simulation_backend_exactly():
    """Same model, same actions held for 10 physics steps: the env and the simulation's
    MuJoCo backend (decm_mj.simulation.mujoco_plant) give bitwise identical states."""
    actions = random_actions(30, seed=11)
    env = tasks.load("task3", control_dt=SUBSTEP_DT)
    obs = [ts.observation["state"] for ts in rollout(env, actions)]

    plant = MujocoPlant(compile_model(sim_dt=2e-4), PaperDisturbance(-1.0))
    spec = NAVIGATION_TASKS[2]
    plant.reset(0.0, spec.state(spec.actual_start))
    x = np.empty(6)
    states = [plant.read_state(x).copy()]
    with plant.activate():
        for a in actions:
            plant.set_input(*a)
            for _ in range(10):
                plant.step()
            states.append(plant.read_state(x).copy())
    np.testing.assert_array_equal(np.array(obs), np.array(states))
    assert np.ptp(np.array(states)[:, 4]) > 1e-3  # the vehicle did move


def test_legacy_stepping_would_ignore_the_first_substep_ctrl():
    """dm_control's legacy step (mj_step2 first) applies the *previous* ctrl on the first
    substep: the trajectory differs from the per-substep design, which is why the suite
    refuses legacy_step=True."""
    actions = random_actions(5, seed=2)
    env = tasks.load("explore2", control_dt=SUBSTEP_DT)
    ours = [ts.observation["state"] for ts in rollout(env, actions)][-1]

    model = compile_model(sim_dt=2e-4)
    physics = dm_mujoco.Physics.from_model(wrapper.MjModel(model))
    physics.legacy_step = True
    callback = PropellerCallback(model, physics.data.ptr, PaperDisturbance(-1.0))
    with physics.reset_context():
        physics.data.qpos[:2] = EXPLORATION_TASKS[1].actual_start
    with installed_control_callback(callback):
        for a in actions:
            callback.set_input(*a)
            physics.step(10)
    legacy = np.concatenate([physics.data.qpos[:2], [physics.data.qpos[2]]])
    assert np.max(np.abs(legacy - ours[:3])) > 1e-9

    legacy_env = control.Environment(env.physics, env.task, legacy_step=True, n_sub_steps=10)
    legacy_env.reset()
    with pytest.raises(ValueError, match="legacy_step=True is not supported"):
        legacy_env.step(actions[0])


def test_hover_at_rest_is_an_exact_fixed_point():
    """At rest d(x) = 0 and u = (m g / 2, m g / 2) balances gravity exactly."""
    env = tasks.load("explore5", control_dt=SUBSTEP_DT)
    x0 = env.reset().observation["state"]
    for _ in range(50):
        ts = env.step(np.array([HOVER, HOVER]))
    np.testing.assert_array_equal(ts.observation["state"], x0)


def test_out_of_bound_actions_are_clamped_by_the_motor_guard():
    env = tasks.load("explore1")
    env.reset()
    env.step(np.array([10.0, -1.0]))
    np.testing.assert_allclose(env.physics.data.actuator_force, [U.hi[0], 0.0], rtol=1e-6)


@pytest.mark.parametrize("action, match", [
    (np.zeros(3), r"shape \(2,\), got shape \(3,\)"),
    (np.array([np.nan, 1.0]), "finite"),
])
def test_bad_actions_are_refused(action, match):
    env = tasks.load("task1")
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(action)


# ------------------------------------------------------------------- callback scope
def test_callback_is_installed_only_while_stepping():
    def sentinel(model, data):
        pass

    env = tasks.load("task1", control_dt=SUBSTEP_DT)
    env.reset()
    with installed_control_callback(sentinel):
        env.step(np.array([HOVER, HOVER]))
        assert mujoco.get_mjcb_control() is sentinel
    assert mujoco.get_mjcb_control() is None
    env.step(np.array([HOVER, HOVER]))
    assert mujoco.get_mjcb_control() is None
    compile_model()  # compiling between steps works: nothing is installed


def test_exception_in_the_field_reaches_the_caller_and_restores_the_callback():
    class FieldError(RuntimeError):
        pass

    def failing(t, x):
        raise FieldError(f"field failed at t={t}")

    env = tasks.load("task2", disturbance=time_state_field(failing))
    env.reset()
    with pytest.raises(FieldError, match="field failed at t=0"):
        env.step(np.array([HOVER, HOVER]))
    assert mujoco.get_mjcb_control() is None


def test_interleaved_environments_do_not_interfere():
    actions = random_actions(20, seed=5)
    alone = [rollout(tasks.load(n, control_dt=SUBSTEP_DT), actions)[-1].observation["state"]
             for n in ("task1", "explore7")]
    env_a, env_b = (tasks.load(n, control_dt=SUBSTEP_DT) for n in ("task1", "explore7"))
    env_a.reset()
    env_b.reset()
    for a in actions:
        ts_a = env_a.step(a)
        ts_b = env_b.step(a)
    np.testing.assert_array_equal(ts_a.observation["state"], alone[0])
    np.testing.assert_array_equal(ts_b.observation["state"], alone[1])


# ---------------------------------------------------------------- reward, termination
def test_reward_is_the_tolerance_of_the_position_error():
    env = tasks.load("task1")
    env.reset()  # actual start (0, 0), reference at the planned start (2, 0)
    reward = env.task.get_reward(env.physics)
    # gaussian tolerance: 0.1 ** ((d - bound) / margin) ** 2 outside the bounds
    assert reward == pytest.approx(0.1 ** ((2.0 - 0.05) / 1.0) ** 2, rel=1e-12)
    env = tasks.load("explore1")  # starts on its reference
    env.reset()
    assert env.task.get_reward(env.physics) == 1.0


def test_observation_follows_a_state_set_without_stepping():
    """Observation, reward and termination share one evaluation per physics state; setting
    the state (same time) must not return the previous one."""
    env = tasks.load("explore1")
    env.reset()
    assert env.task.get_reward(env.physics) == 1.0
    x = np.array([1.0, 0.5, 0.2, 0.3, -0.1, 0.05])
    env.physics.set_state(x)
    obs = env.task.get_observation(env.physics)
    np.testing.assert_allclose(obs["state"], x, rtol=0, atol=1e-15)
    assert env.task.get_reward(env.physics) < 1.0
    x[2] = 2.0
    env.physics.set_state(x)
    assert env.task.get_termination(env.physics) == 0.0


def test_time_limit_defaults_to_the_reference_duration():
    ref = StraightLineReference((0.0, 2.0), (0.0, 2.0), duration=0.01)
    env = tasks.load("explore2", reference=ref, control_dt=SUBSTEP_DT)
    steps = rollout(env, random_actions(5))
    assert [ts.step_type for ts in steps[-2:]] == [dm_env.StepType.MID, dm_env.StepType.LAST]
    assert steps[-1].discount == 1.0  # truncation, not termination


# -------------------------------------------------------------------- references
def test_any_reference_protocol_object_is_accepted():
    t = np.array([0.0, 1.0])
    x = np.zeros((2, 6))
    x[:, :2] = [[0.0, 2.0], [0.0, 2.0]]
    hover = np.full((2, 2), HOVER)
    traj = Trajectory(t=t, x=x, u=hover, xdot=np.zeros((2, 6)), u_mid=hover[:1])
    env = tasks.load("explore2", reference=traj, control_dt=SUBSTEP_DT)
    ts = rollout(env, random_actions(3))[-1]
    np.testing.assert_array_equal(ts.observation["reference"], x[0])
    with pytest.raises(TypeError, match="Reference protocol"):
        Quad2DTracking(EXPLORATION_TASKS[0], reference=object())


def test_straight_line_reference_is_rest_to_rest_and_consistent():
    ref = StraightLineReference((2.0, 0.0), (8.0, 10.0), duration=10.0, t0=1.0)
    t = np.linspace(0.0, 12.0, 2401)
    x, _ = ref.sample(t)
    before, after = t <= 1.0, t >= 11.0
    assert before.sum() > 100 and after.sum() > 100
    np.testing.assert_array_equal(x[before], np.tile([2.0, 0.0, 0, 0, 0, 0], (before.sum(), 1)))
    np.testing.assert_array_equal(x[after][:, :2], np.tile([8.0, 10.0], (after.sum(), 1)))
    np.testing.assert_array_equal(x[:, 2], 0.0)
    np.testing.assert_array_equal(x[after][:, 3:], 0.0)
    # velocities are the derivative of the positions (central differences, O(h^2))
    h = 1e-5
    tm = np.linspace(1.1, 10.9, 50)
    xp, _ = ref.sample(tm + h)
    xm, _ = ref.sample(tm - h)
    xc, uc = ref.sample(tm)
    np.testing.assert_allclose(xc[:, 3:5], (xp[:, :2] - xm[:, :2]) / (2 * h), atol=1e-8)
    # thrust balances gravity plus the vertical acceleration
    az = (xp[:, 4] - xm[:, 4]) / (2 * h)
    np.testing.assert_allclose(uc[:, 0], 0.5 * PARAMS.mass * (PARAMS.gravity + az), atol=1e-7)
    np.testing.assert_array_equal(uc[:, 0], uc[:, 1])
    assert ref.t_final == 11.0
    # the scalar one-time path (used per env step) equals the vectorized one
    for ti in (0.5, 1.0, 3.3, 6.0, 10.99, 11.0, 12.0):
        x1, u1 = ref.sample(np.array([ti]))
        xv, uv = ref.sample(np.array([ti, 0.0]))
        np.testing.assert_allclose(x1[0], xv[0], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(u1[0], uv[0], rtol=1e-14, atol=0)


# --------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, error, match", [
    ({"control_dt": 3e-4}, ValueError, r"control_dt = 0.0003 s is not a whole multiple"),
    ({"control_dt": 0.0}, ValueError, "control_dt must be a positive"),
    ({"sim_dt": -1e-4}, ValueError, "sim_dt must be a positive"),
    ({"time_limit": -1.0}, ValueError, "time_limit"),
    ({"start_noise": -0.1}, ValueError, "start_noise"),
    ({"disturbance_sign": 2.0}, ValueError, "sign must be"),
    ({"model_path": "/nonexistent/quad2d.xml"}, MjcfError, "not found"),
    ({"random": "seed"}, TypeError, "random must be"),
])
def test_bad_arguments_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        tasks.load("task1", **kwargs)


def test_bad_reference_arguments_are_refused():
    with pytest.raises(ValueError, match="duration"):
        StraightLineReference((0.0, 0.0), (1.0, 1.0), duration=0.0)
    with pytest.raises(ValueError, match="start must be a finite position"):
        StraightLineReference((0.0, math.nan), (1.0, 1.0))
