"""The planar-quadrotor domain of the dm_control-style task suite (one task per navigation
and exploration flight of ``decm_mj.params``), registered in :data:`SUITE`.

Episode: starts at the task's *actual* start (rest, level; navigation tasks start off the
plan on purpose) at time ``reference.t0``, optionally perturbed by ``start_noise``; ends
after ``time_limit`` (default: the reference's duration) or, with discount 0, on the
physical verdicts of the simulation loop (:mod:`decm_mj.simulation.verdicts`): ``crashed``
(a MuJoCo contact with an obstacle after the action's last substep, a geometric overlap at
the action sample, or the centre outside the arena), ``flipped`` (|phi| >= pi/2) or
``diverged`` (non-finite state or a speed beyond the physical bounds). Leaving the certified
set X does not end an episode. After a step, ``env.task.verdict`` holds the episode's
verdict so far (a :class:`decm_mj.simulation.verdicts.Verdict`; None while it is ``ok``),
``env.task.status`` its status name.

Action: the rotor thrusts u = (u1, u2), N, a ``BoundedArray`` with the bounds of U
(``params.input_set()``). The task does not clip: the MJCF ctrlrange (equal to U) clamps the
force as a last guard, as in ``decm_mj.simulation``.

Observations (``OrderedDict`` of float64 (6,) arrays): ``state`` the paper state x,
``reference`` x*(t) of the reference at the physics time, ``tracking_error`` x - x*(t).

Reward: ``rewards.tolerance`` of the position error ||(p_x, p_z) - (p_x*, p_z*)|| (m), 1
within ``reward_bounds`` and decaying (gaussian) to 0.1 at ``reward_margin`` beyond it; in
[0, 1].

Control and disturbance act exactly as in ``decm_mj.simulation``'s MuJoCo backend: a
:class:`decm_mj.simulation.callback.PropellerCallback` writes the held action into ``ctrl`` and the
disturbance d(t, x) into ``xfrc_applied`` on *every* physics step. With ``motor_tau > 0``
the motors lag the action through the same first-order thrust filter as ``decm-mj run
--motor-tau`` (:func:`decm_mj.simulation.mjcf.apply_motor_lag`), its state starting each
episode at the hover thrust m g / 2 per rotor.

Stepping design (dm_control's ``legacy_step``): with ``legacy_step=True`` dm_control runs
``mj_step2`` first, i.e. it finishes the previous step with the ctrl already in ``data``, so
a callback's ctrl would be ignored on the first substep of every action. :class:`Physics`
therefore steps with plain ``mj_step`` (each substep runs the callback once, before the
actuator forces are computed), and refuses to step when ``legacy_step`` is True; the suite
builds environments with ``legacy_step=False``. Consequence: after a step, qpos/qvel are the
new state, while derived quantities (xpos, contacts, ...) belong to the start of the last
substep; observations use qpos/qvel only.

Callback scope: MuJoCo's ``mjcb_control`` is process-global. :meth:`Physics.step` installs
the environment's callback only for the duration of its ``mj_step`` call
(``decm_mj.simulation.callback.installed_control_callback``), restoring the previous
callback after it, also on error. Between steps nothing is installed, so other MuJoCo users
(model compilation, other environments, the simulation loop) are unaffected, and several
environments can be stepped alternately in one process.

Time: physics step ``sim_dt`` (default 0.2 ms, docs/run-contract.md), action every
``control_dt`` (default 0.2 ms = every physics step, as the DE-CCM law needs; a multiple of
sim_dt; e.g. 2 ms gives 10 substeps per action, a zero-order hold).
"""

from __future__ import annotations

import collections
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_env import specs

from decm_mj.dynamics.disturbance import DEFAULT_SIGN, PaperDisturbance
from decm_mj.params import (
    DEFAULT_ARENA_BOX,
    DEFAULT_MOTOR_TAU,
    DEFAULT_TIME_STEPS,
    EXPLORATION_TASKS,
    INPUT_DIM,
    NAVIGATION_TASKS,
    STATE_DIM,
    QuadrotorParams,
    TaskSpec,
    input_set,
    whole_multiple,
)
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback
from decm_mj.simulation.collision import CollisionAudit
from decm_mj.simulation.mjcf import (
    MODEL_PATH,
    PlantMismatch,
    compile_model,
    motor_time_constant,
    scene_for,
    set_motor_thrust,
)
from decm_mj.simulation.state import StateView
from decm_mj.simulation.verdicts import (
    DEFAULT_ARENA,
    DEFAULT_BOUNDS,
    OK,
    Arena,
    Verdict,
    crash_verdict,
    state_verdict,
)
from decm_mj.suite.headless import no_display_backend
from decm_mj.suite.reference import StraightLineReference
from decm_mj.types import Reference

with no_display_backend():  # dm_control picks its OpenGL backend at import (suite/headless.py)
    from dm_control import mujoco as dm_mujoco
    from dm_control.mujoco import wrapper
    from dm_control.rl import control
    from dm_control.utils import containers, rewards

SUITE = containers.TaggedTasks()

DEFAULT_SIM_DT = DEFAULT_TIME_STEPS.sim_dt
DEFAULT_CONTROL_DT = DEFAULT_TIME_STEPS.control_dt
DEFAULT_REFERENCE_DURATION = 10.0
OBSERVATION_KEYS = ("state", "reference", "tracking_error")
#: The references made from the task's plan (``reference=`` names; the first is the default).
PLANNED_REFERENCES = ("consistent", "plan")


class Physics(dm_mujoco.Physics):
    """dm_control physics of the quadrotor; stepping applies the propeller callback.

    Call :meth:`set_disturbance` once after construction (the factories do). ``step``
    installs the callback for its duration only (see the module docstring).
    """

    legacy_step = False  # see the module docstring; control.Environment overrides per instance

    _propeller: PropellerCallback | None = None
    _propeller_data: mujoco.MjData | None = None
    _disturbance = None
    _view: StateView | None = None
    _view_data: mujoco.MjData | None = None

    def set_disturbance(self, disturbance) -> None:
        """The field d(t, x) applied on every physics step (None: none)."""
        self._disturbance = disturbance
        self._propeller = None

    @property
    def propeller(self) -> PropellerCallback:
        """The callback bound to the current ``MjData`` (rebuilt if dm_control reloaded it)."""
        if self._propeller is None or self._propeller_data is not self.data.ptr:
            self._propeller = PropellerCallback(self.model.ptr, self.data.ptr,
                                                self._disturbance)
            self._propeller_data = self.data.ptr
        return self._propeller

    def set_thrust(self, u: np.ndarray) -> None:
        """Hold u = (u1, u2) N from the next physics step on."""
        self.propeller.set_input(float(u[0]), float(u[1]))

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps with plain ``mj_step``, the callback installed."""
        if self.legacy_step:
            raise ValueError(
                "legacy_step=True is not supported: dm_control would finish each step with "
                "mj_step2 and ignore the callback's ctrl on the first substep; build the "
                "Environment with legacy_step=False")
        callback = self.propeller
        with self.check_invalid_state(), installed_control_callback(callback):
            mujoco.mj_step(self.model.ptr, self.data.ptr, nstep)

    @property
    def _state_view(self) -> StateView:
        if self._view is None or self._view_data is not self.data.ptr:
            self._view = StateView(self.data.ptr)
            self._view_data = self.data.ptr
        return self._view

    def state(self) -> np.ndarray:
        """The paper state x (6,), a new array (``decm_mj.simulation.state.paper_state``)."""
        return self._state_view.read(np.empty(STATE_DIM))

    def set_state(self, x: np.ndarray) -> None:
        """Set qpos/qvel from a paper state (6,)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (STATE_DIM,) or not np.all(np.isfinite(x)):
            raise ValueError(f"state must be a finite array of shape (6,), got {x!r}")
        self._state_view.write(x)

    def applied_disturbance(self) -> np.ndarray:
        """d (2,) N applied in the latest physics step."""
        return np.array(self.propeller.last_disturbance)


def _as_generator(random) -> np.random.Generator:
    if isinstance(random, np.random.Generator):
        return random
    if random is None or isinstance(random, (int, np.integer)):
        return np.random.default_rng(random)
    raise TypeError(f"random must be a seed (int), a numpy Generator or None, got {random!r}")


class Quad2DTracking(control.Task):
    """Track a reference from the task's actual start (see the module docstring).

    spec: the task (``decm_mj.params.TaskSpec``); reference: any ``decm_mj.types.Reference``;
    start_noise: uniform perturbation of the start position, up to this many metres per
    coordinate; random: seed or ``numpy.random.Generator`` for it; reward_bounds (m) and
    reward_margin (m): the tolerance reward's parameters.
    """

    def __init__(self, spec: TaskSpec, reference: Reference, start_noise: float = 0.0,
                 random=None, reward_bounds: float = 0.05, reward_margin: float = 1.0):
        if not isinstance(reference, Reference):
            raise TypeError(f"reference must have sample(t), t0 and t_final (the "
                            f"decm_mj.types.Reference protocol), got {reference!r}")
        for name, value in (("start_noise", start_noise), ("reward_bounds", reward_bounds)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number of metres, got "
                                 f"{value!r}")
        if not (math.isfinite(reward_margin) and reward_margin > 0):
            raise ValueError(f"reward_margin must be a positive number of metres, got "
                             f"{reward_margin!r}")
        self.spec = spec
        self.arena = (DEFAULT_ARENA if tuple(spec.arena) == DEFAULT_ARENA_BOX
                      else Arena(*spec.arena))
        self.reference = reference
        self.start_noise = float(start_noise)
        self.random = _as_generator(random)
        self.reward_bounds = float(reward_bounds)
        self.reward_margin = float(reward_margin)
        bounds = input_set()
        self._action_spec = specs.BoundedArray(
            (INPUT_DIM,), np.float64, minimum=bounds.lo, maximum=bounds.hi, name="thrust")
        self._observation_spec = collections.OrderedDict(
            (key, specs.Array((STATE_DIM,), np.float64, name=key)) for key in OBSERVATION_KEYS)
        self.verdict: Verdict | None = None
        self._audit: CollisionAudit | None = None
        self._audit_model = None
        self._snapshot_key: tuple | None = None
        self._snapshot: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # -- episode ------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """The start state (6,) of the next episode (draws the start noise)."""
        x0 = self.spec.state(self.spec.actual_start)
        if self.start_noise > 0:
            x0[:2] += self.random.uniform(-self.start_noise, self.start_noise, 2)
        return x0

    @property
    def status(self) -> str:
        """The episode's status so far: "ok", or the verdict that ended it."""
        return OK if self.verdict is None else self.verdict.status

    def initialize_episode(self, physics: Physics) -> None:
        physics.data.time = float(self.reference.t0)
        x0 = self.initial_state()
        self.arena.check_start(x0)
        self.verdict = None
        physics.set_state(x0)
        physics.set_thrust(np.zeros(INPUT_DIM))
        model = physics.model.ptr
        if motor_time_constant(model) > 0:  # the thrust state starts at hover, not at 0
            hover = QuadrotorParams().hover_thrust  # nominal, as decm_mj.simulation
            set_motor_thrust(model, physics.data.ptr, hover, hover)

    def before_step(self, action, physics: Physics) -> None:
        u = np.asarray(action, dtype=float)
        if u.shape != (INPUT_DIM,):
            raise ValueError(f"action must be the thrusts (u1, u2) of shape (2,), got shape "
                             f"{u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u}")
        physics.set_thrust(u)

    # -- specs --------------------------------------------------------------------------
    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        return self._action_spec

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        return self._observation_spec

    # -- observation, reward, termination -----------------------------------------------
    def reference_state(self, physics: Physics) -> np.ndarray:
        """x*(t) (6,) at the physics time."""
        return self._reference_sample(physics)[0]

    def _reference_sample(self, physics: Physics) -> tuple[np.ndarray, np.ndarray]:
        """(x*(t) (6,), u*(t) (2,) N) at the physics time, from one ``sample`` call."""
        x_ref, u_ref = self.reference.sample(np.array([physics.data.time]))
        return (np.asarray(x_ref, dtype=float).reshape(STATE_DIM),
                np.asarray(u_ref, dtype=float).reshape(INPUT_DIM))

    def _state_and_reference(self, physics: Physics) -> tuple[np.ndarray, np.ndarray]:
        """(x, x*(t)), computed once per physics state (reward, observation and termination
        of one step share them); recomputed whenever time, qpos or qvel changed."""
        return self._snapshot_of(physics)[:2]

    def reference_input(self, physics: Physics) -> np.ndarray:
        """u*(t) (2,) N of the reference at the physics time (shares the step's sample)."""
        return self._snapshot_of(physics)[2]

    def _snapshot_of(self, physics: Physics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        data = physics.data.ptr
        key = (id(data), data.time, *data.qpos.tolist(), *data.qvel.tolist())
        if key != self._snapshot_key:
            self._snapshot = (physics.state(), *self._reference_sample(physics))
            self._snapshot_key = key
        return self._snapshot

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        x, x_ref = self._state_and_reference(physics)
        return collections.OrderedDict(
            (("state", x.copy()), ("reference", x_ref.copy()), ("tracking_error", x - x_ref)))

    def get_reward(self, physics: Physics) -> float:
        x, x_ref = self._state_and_reference(physics)
        error = math.hypot(x[0] - x_ref[0], x[1] - x_ref[1])
        return float(rewards.tolerance(error, bounds=(0.0, self.reward_bounds),
                                       margin=self.reward_margin, sigmoid="gaussian"))

    def _collision_audit(self, physics: Physics) -> CollisionAudit:
        if self._audit is None or self._audit_model is not physics.model.ptr:
            self._audit = CollisionAudit(physics.model.ptr)
            self._audit_model = physics.model.ptr
        return self._audit

    def get_termination(self, physics: Physics) -> float | None:
        """0 (discount 0) on a physical verdict, else None (the time limit ends it)."""
        if self.verdict is not None:
            return 0.0
        x, _ = self._state_and_reference(physics)
        t = float(physics.data.time)
        verdict = state_verdict(x, t, self.arena, DEFAULT_BOUNDS)
        if verdict is None:
            audit = self._collision_audit(physics)
            hit = audit.contact_obstacle(physics.data.ptr)
            how = "MuJoCo contact"
            if hit is None:
                hit = audit.overlapping_obstacle(float(x[0]), float(x[1]), float(x[2]))
                how = "geometric overlap"
            if hit is not None:
                verdict = crash_verdict(t, audit.obstacle_names[hit],
                                        math.hypot(x[3], x[4]), how)
        self.verdict = verdict
        return None if verdict is None else 0.0


def planned_reference(spec: TaskSpec, kind: str = "consistent") -> Reference:
    """The reference of the task's nominal plan (the committed cache; planned on a miss):
    ``consistent`` (default: the plan re-integrated on the model, a trajectory of it,
    :mod:`decm_mj.planning.consistent`) or ``plan`` (the collocation interpolant held at the
    goal with the hover input after its arrival time)."""
    from decm_mj.planning.cache import cached_plan, for_task
    from decm_mj.planning.consistent import flight_reference
    from decm_mj.planning.planner import PlannerSettings

    plan = cached_plan(spec, settings=for_task(PlannerSettings(), spec))[0]
    return flight_reference(plan.trajectory, kind)


@dataclass(frozen=True)
class EnvironmentSettings:
    """The settings of one environment (the keyword arguments of :func:`make_environment`,
    which see): reference, disturbance field or sign, clocks (s), time limit (s), start
    perturbation, plant mismatch and motor lag, MJCF file, reward shaping, observation."""

    reference: Reference | str | None = None
    disturbance: object = None
    disturbance_sign: float = DEFAULT_SIGN
    sim_dt: float = DEFAULT_SIM_DT
    control_dt: float = DEFAULT_CONTROL_DT
    time_limit: float | None = None
    start_noise: float = 0.0
    random: object = None
    mismatch: PlantMismatch | None = None
    motor_tau: float = DEFAULT_MOTOR_TAU
    model_path: str | os.PathLike = MODEL_PATH
    reward_bounds: float = 0.05
    reward_margin: float = 1.0
    flat_observation: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.control_dt, (int, float)) and math.isfinite(self.control_dt)
                and self.control_dt > 0):
            raise ValueError(f"control_dt must be a positive number of seconds, got "
                             f"{self.control_dt!r}")


def make_environment(spec: TaskSpec, *, reference: Reference | str | None = None,
                     disturbance=None, disturbance_sign: float = DEFAULT_SIGN,
                     sim_dt: float = DEFAULT_SIM_DT, control_dt: float = DEFAULT_CONTROL_DT,
                     time_limit: float | None = None, start_noise: float = 0.0, random=None,
                     mismatch: PlantMismatch | None = None, motor_tau: float = DEFAULT_MOTOR_TAU,
                     model_path: str | os.PathLike = MODEL_PATH,
                     reward_bounds: float = 0.05, reward_margin: float = 1.0,
                     flat_observation: bool = False) -> control.Environment:
    """The environment of one task.

    reference: a Reference, ``None``/``"consistent"`` (default: the task's nominal plan made
    a trajectory of the model, see :func:`planned_reference`), ``"plan"`` (the plan's own
    interpolant held at the goal) or ``"straight"`` (a
    :class:`decm_mj.suite.reference.StraightLineReference` from the planned start to the target in
    10 s, no planner needed); disturbance: a field d(t, x) (default the paper's field with
    ``disturbance_sign``, -1 = the authors' code); sim_dt, control_dt: s (control_dt a
    multiple of sim_dt); time_limit: s (default the reference's duration); start_noise,
    random: see :class:`Quad2DTracking`; mismatch: plant-parameter scale factors;
    motor_tau: the rotors' first-order thrust lag (s, 0 = ideal thrust);
    model_path: the MJCF file. The arguments make an :class:`EnvironmentSettings`
    (:func:`environment_from_settings`).
    """
    return environment_from_settings(spec, EnvironmentSettings(
        reference=reference, disturbance=disturbance, disturbance_sign=disturbance_sign,
        sim_dt=sim_dt, control_dt=control_dt, time_limit=time_limit, start_noise=start_noise,
        random=random, mismatch=mismatch, motor_tau=motor_tau, model_path=model_path,
        reward_bounds=reward_bounds, reward_margin=reward_margin,
        flat_observation=flat_observation))


def environment_from_settings(spec: TaskSpec, settings: EnvironmentSettings
                              ) -> control.Environment:
    """The environment of task ``spec`` with these settings."""
    s = settings
    model_path, obstacles = s.model_path, spec.obstacles
    if Path(model_path) == Path(MODEL_PATH) and not spec.is_reference_scene:
        model_path = scene_for(spec)  # a task file's own obstacle field
    model = compile_model(model_path, sim_dt=s.sim_dt, mismatch=s.mismatch,
                          motor_tau=s.motor_tau, obstacles=obstacles)
    n_sub_steps = whole_multiple("control_dt", s.control_dt, "sim_dt", s.sim_dt)
    reference = s.reference
    if reference is None or (isinstance(reference, str) and reference in PLANNED_REFERENCES):
        reference = planned_reference(spec, reference or PLANNED_REFERENCES[0])
    elif isinstance(reference, str) and reference == "straight":
        reference = StraightLineReference(spec.planned_start, spec.target,
                                          DEFAULT_REFERENCE_DURATION)
    elif isinstance(reference, str):
        raise ValueError(f"unknown reference {reference!r}; valid: 'consistent', 'plan', "
                         "'straight' or a Reference object")
    disturbance = s.disturbance
    if disturbance is None:
        disturbance = PaperDisturbance(s.disturbance_sign)
    physics = Physics.from_model(wrapper.MjModel(model))
    physics.set_disturbance(disturbance)
    task = Quad2DTracking(spec, reference, start_noise=s.start_noise, random=s.random,
                          reward_bounds=s.reward_bounds, reward_margin=s.reward_margin)
    time_limit = s.time_limit
    if time_limit is None:
        time_limit = float(reference.t_final) - float(reference.t0)
    if not (math.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    return control.Environment(physics, task, time_limit=time_limit,
                               n_sub_steps=n_sub_steps,
                               flat_observation=s.flat_observation, legacy_step=False)


def _register(spec: TaskSpec) -> None:
    def factory(**kwargs) -> control.Environment:
        return make_environment(spec, **kwargs)

    factory.__name__ = factory.__qualname__ = spec.name
    factory.__doc__ = (f"Task {spec.name}: planned start {spec.planned_start} -> target "
                       f"{spec.target}, actual start {spec.actual_start}. Keyword arguments: "
                       f"see make_environment.")
    SUITE.add(*spec.tags)(factory)


for _spec in NAVIGATION_TASKS + EXPLORATION_TASKS:
    _register(_spec)
del _spec

__all__ = ["DEFAULT_CONTROL_DT", "DEFAULT_SIM_DT", "OBSERVATION_KEYS", "SUITE",
           "EnvironmentSettings", "Physics", "Quad2DTracking", "environment_from_settings",
           "make_environment"]
