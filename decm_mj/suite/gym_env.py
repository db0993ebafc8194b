"""The task suite as Gymnasium environments (a small adapter over :mod:`decm_mj.suite.quad2d`).

    import gymnasium as gym
    import decm_mj                                      # registers the ids below
    env = gym.make("decm_mj/Task1-v1")                  # 10 ms actions in [-1, 1]
    env = gym.make("decm_mj/Explore3-v1", control_dt=2e-3, start_noise=0.2)
    obs, info = env.reset(seed=0)

    # or without the import: gym.make("decm_mj:decm_mj/Task1-v1")

Ids (:mod:`decm_mj.suite.registration`): ``decm_mj/Task1-v0`` .. ``decm_mj/Task3-v0``
(navigation) and ``decm_mj/Explore1-v0`` .. ``decm_mj/Explore9-v0`` (exploration),
:data:`GYM_IDS` (:class:`Quad2DEnv`), and the same tasks as ``-v1``, :data:`GYM_IDS_V1`
(:class:`ShapedQuad2DEnv`: normalized actions, the shaped reward of
:mod:`decm_mj.suite.gym_reward`, finite observation bounds). Keyword arguments of
``gym.make`` go to :func:`decm_mj.suite.quad2d.make_environment` (``control_dt``,
``time_limit``, ``start_noise``, ``disturbance_sign``, ``reference``, ...), except ``random``:
the start noise is seeded through ``reset(seed=...)``.

``-v0``: the same dynamics, reward and verdicts as the dm_control suite, because each
Gymnasium environment wraps one dm_control environment and only translates its time steps:

- control period: ``control_dt`` (default :data:`DEFAULT_GYM_CONTROL_DT` = 10 ms; the
  dm_control suite's default is the physics step, 0.2 ms, 50,000 actions per 10 s episode);
  each action is held over control_dt / sim_dt physics substeps;
- action: the rotor thrusts u = (u1, u2), N, ``Box`` with the bounds of U (not clipped here,
  as in the suite: the MJCF ctrlrange clamps the force);
- observation: the suite's ``state``, ``reference`` and ``tracking_error`` (each (6,))
  concatenated in that order, a float64 ``Box`` of shape (18,);
- reward: the suite's (in [0, 1]);
- ``terminated``: a physical verdict (``crashed``, ``flipped``, ``diverged``: dm_control's
  last step with discount 0); ``truncated``: the time limit (last step, discount 1);
- ``info``: ``status`` ("ok" or the verdict), ``reason`` (the verdict's sentence, "" while
  ok), ``time_s`` (the physics time, s), and ``crash`` (obstacle, impact speed) after a crash;
- ``reset(seed=s)`` seeds the start noise exactly as ``make_environment(random=s)``; a reset
  without a seed continues the current generator.

Stepping after the end of an episode (without ``reset``) is refused with a RuntimeError
(dm_control would silently start a new episode).
"""

from __future__ import annotations

import math
from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from decm_mj.params import input_set
from decm_mj.simulation.verdicts import DEFAULT_BOUNDS, Arena, PhysicalBounds
from decm_mj.suite.gym_reward import ShapedReward
from decm_mj.suite.quad2d import OBSERVATION_KEYS, make_environment
from decm_mj.suite.registration import (
    ENTRY_POINTS,
    GYM_IDS,
    GYM_IDS_V1,
    NAMESPACE,
    gym_id,
    register_environments,
)

#: Default control period of the Gymnasium environments, s (actions held over 50 substeps).
DEFAULT_GYM_CONTROL_DT = 0.01
ENTRY_POINT = ENTRY_POINTS[0]


def flat_observation(observation) -> np.ndarray:
    """The suite's observation dict as one float64 (18,) array (OBSERVATION_KEYS order)."""
    return np.concatenate([np.asarray(observation[k], dtype=np.float64)
                           for k in OBSERVATION_KEYS])


class Quad2DEnv(gymnasium.Env):
    """One suite task as a Gymnasium environment (see the module docstring).

    task: a suite task name ("task1", "explore3", ...), a task file's path or a task plugin;
    control_dt: s, a multiple of the physics step; other keyword arguments:
    :func:`decm_mj.suite.quad2d.make_environment`.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, task: str = "task1", *, control_dt: float = DEFAULT_GYM_CONTROL_DT,
                 **kwargs):
        if "random" in kwargs:
            raise ValueError("random is not an argument of the Gymnasium environment: seed the "
                             "start noise with reset(seed=...)")
        self.task_name = task
        from decm_mj.task_files import resolve_task  # a built-in, a task file or a plugin

        self._dm = make_environment(resolve_task(task)[0], control_dt=control_dt, random=None,
                                    **kwargs)
        self.control_dt = float(control_dt)
        spec = self._dm.action_spec()
        self.action_space = spaces.Box(low=np.asarray(spec.minimum, dtype=np.float64),
                                       high=np.asarray(spec.maximum, dtype=np.float64),
                                       dtype=np.float64)
        n = sum(int(np.prod(s.shape)) for s in self._dm.observation_spec().values())
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self._done = True

    @property
    def dm_env(self):
        """The wrapped dm_control environment (its ``task`` holds the verdict)."""
        return self._dm

    def _info(self) -> dict:
        task = self._dm.task
        verdict = task.verdict
        info = {"status": task.status, "reason": "" if verdict is None else verdict.reason,
                "time_s": float(self._dm.physics.data.time)}
        if verdict is not None and verdict.crash is not None:
            info["crash"] = dict(verdict.crash)
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._dm.task.random = np.random.default_rng(seed)
        step = self._dm.reset()
        self._done = False
        return flat_observation(step.observation), self._info()

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        step = self._dm.step(np.asarray(action, dtype=np.float64))
        terminated = truncated = False
        if step.last():
            self._done = True
            terminated = step.discount == 0.0
            truncated = not terminated
        return (flat_observation(step.observation), float(step.reward), terminated, truncated,
                self._info())


#: How far beyond [-1, 1] a ``-v1`` action may lie and still be read as the bound (the
#: rounding of a float32 action computed from a thrust in U).
ACTION_TOLERANCE = 1e-6


def state_bounds(arena: Arena, bounds: PhysicalBounds = DEFAULT_BOUNDS
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (6,) of the states in which an episode goes on: the centre in the arena
    (else ``crashed``), |phi| <= the flip angle (``flipped`` at it), |v_x|, |v_z| <= the
    speed bound and |phidot| <= the roll-rate bound (``diverged`` beyond them: the speed
    bound is on ||(v_x, v_z)||, so each component is within it)."""
    high = np.array([arena.x_max, arena.z_max, bounds.flip_angle, bounds.max_speed,
                     bounds.max_speed, bounds.max_roll_rate])
    low = np.array([arena.x_min, arena.z_min, -bounds.flip_angle, -bounds.max_speed,
                    -bounds.max_speed, -bounds.max_roll_rate])
    return low, high


def observation_bounds(arena: Arena, bounds: PhysicalBounds = DEFAULT_BOUNDS
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (18,) of the ``-v1`` observation: the state and the reference within
    :func:`state_bounds`, so the tracking error x - x* within their difference."""
    low, high = state_bounds(arena, bounds)
    return (np.concatenate([low, low, low - high]), np.concatenate([high, high, high - low]))


class ShapedQuad2DEnv(Quad2DEnv):
    """A suite task for learning (the ``-v1`` ids): actions in [-1, 1] mapped onto U, the
    shaped reward of :class:`decm_mj.suite.gym_reward.ShapedReward`, finite observation
    bounds (:func:`observation_bounds`); dynamics, verdicts, ``terminated``/``truncated``,
    ``info`` and seeding as :class:`Quad2DEnv` (see docs/gymnasium.md).

    Action a (2,) float32 in [-1, 1]: the thrusts u = mid + a * half-width of U, N (a = -1:
    no thrust, 1: 1.5 m g per rotor). An action beyond [-1, 1] (by more than
    :data:`ACTION_TOLERANCE`) or not finite is refused with a ValueError
    (``gymnasium.wrappers.ClipAction`` clips a policy's actions first).

    Observation: as ``-v0`` (state, reference, tracking error; float64 (18,)), within
    :func:`observation_bounds` while the episode goes on. The step that ends an episode on a
    verdict returns the state as simulated, which has just left the bounds (that is the
    verdict): its observation is clipped to them, ``info["clipped"]`` is True and
    ``info["observation"]`` holds the unclipped one. The reference must stay within the
    bounds at every action time of an episode (checked when the environment is made).

    reward: the reward's parameters (a :class:`ShapedReward`); other arguments:
    :class:`Quad2DEnv`.
    """

    def __init__(self, task: str = "task1", *, control_dt: float = DEFAULT_GYM_CONTROL_DT,
                 reward: ShapedReward | None = None, **kwargs):
        super().__init__(task, control_dt=control_dt, **kwargs)
        self.reward = ShapedReward() if reward is None else reward
        if not isinstance(self.reward, ShapedReward):
            raise TypeError(f"reward must be a ShapedReward, got {self.reward!r}")
        u = input_set()
        self._u_mid, self._u_half = (u.hi + u.lo) / 2.0, (u.hi - u.lo) / 2.0
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        dm_task = self._dm.task
        low, high = observation_bounds(dm_task.arena, DEFAULT_BOUNDS)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._check_reference(dm_task.reference, low[:6], high[:6])

    def _check_reference(self, reference, low: np.ndarray, high: np.ndarray) -> None:
        """ValueError naming the time and the state if the reference leaves the state
        bounds at an action time of an episode (t0 + k control_dt up to the time limit)."""
        limit = self._dm._step_limit  # actions per episode (dm_control 1.0.52's attribute)
        n = math.ceil(limit) if math.isfinite(limit) else 0
        t = float(reference.t0) + self.control_dt * np.arange(n + 1)
        x_ref, _ = reference.sample(t)
        outside = ~np.all((x_ref >= low) & (x_ref <= high), axis=1)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise ValueError(f"the reference leaves the observation bounds at t = {t[k]:.4g} "
                             f"s: x* = {np.round(x_ref[k], 6).tolist()} (bounds {low.tolist()}"
                             f" .. {high.tolist()})")

    def thrust(self, action) -> np.ndarray:
        """The thrusts u (2,) N of an action in [-1, 1] (ValueError naming a bad one)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1.0 + ACTION_TOLERANCE):
            raise ValueError(f"action must lie in [-1, 1] (normalized thrusts), got "
                             f"{a.tolist()}; wrap the environment in "
                             "gymnasium.wrappers.ClipAction to clip a policy's actions")
        return np.clip(self._u_mid + self._u_half * a, self._u_mid - self._u_half,
                       self._u_mid + self._u_half)

    def normalized(self, u) -> np.ndarray:
        """The action (2,) in [-1, 1] of thrusts u (2,) N in U (the inverse of
        :meth:`thrust`)."""
        return (np.asarray(u, dtype=np.float64) - self._u_mid) / self._u_half

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        u = self.thrust(action)
        u_ref = self._dm.task.reference_input(self._dm.physics)  # at the action's start
        input_error = float(np.linalg.norm(self.normalized(u) - self.normalized(u_ref))
                            / math.sqrt(2.0))
        obs, _, terminated, truncated, info = super().step(u)
        position_error = math.hypot(obs[12], obs[13])
        reward = self.reward(position_error, input_error)
        low, high = self.observation_space.low, self.observation_space.high
        clipped = bool(np.any((obs < low) | (obs > high)) or not np.all(np.isfinite(obs)))
        info["clipped"] = clipped
        if clipped:  # the verdict's step (see the class docstring)
            info["observation"] = obs
            obs = np.clip(np.nan_to_num(obs, nan=0.0, posinf=np.inf, neginf=-np.inf), low,
                          high)
        return obs, reward, terminated, truncated, info


register_environments()

__all__ = ["ACTION_TOLERANCE", "DEFAULT_GYM_CONTROL_DT", "GYM_IDS", "GYM_IDS_V1", "NAMESPACE",
           "Quad2DEnv", "ShapedQuad2DEnv", "ShapedReward", "flat_observation", "gym_id",
           "observation_bounds", "register_environments", "state_bounds"]
