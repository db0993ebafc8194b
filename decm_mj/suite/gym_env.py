"""The task suite as Gymnasium environments (a small adapter over :mod:`decm_mj.suite.quad2d`).

    import gymnasium as gym
    import decm_mj.suite.gym_env                       # registers the ids below
    env = gym.make("decm_mj/Task1-v0")                  # 10 ms actions
    env = gym.make("decm_mj/Explore3-v0", control_dt=2e-3, start_noise=0.2)
    obs, info = env.reset(seed=0)

    # or without the import: gym.make("decm_mj.suite.gym_env:decm_mj/Task1-v0")

Ids: ``decm_mj/Task1-v0`` .. ``decm_mj/Task3-v0`` (navigation) and ``decm_mj/Explore1-v0`` ..
``decm_mj/Explore9-v0`` (exploration), :data:`GYM_IDS`. Keyword arguments of ``gym.make`` go
to :func:`decm_mj.suite.quad2d.make_environment` (``control_dt``, ``time_limit``,
``start_noise``, ``disturbance_sign``, ``reference``, ...), except ``random``: the start noise
is seeded through ``reset(seed=...)``.

Same dynamics, reward and verdicts as the dm_control suite, because each Gymnasium
environment wraps one dm_control environment and only translates its time steps:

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

from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from decm_mj.params import EXPLORATION_TASKS, NAVIGATION_TASKS
from decm_mj.suite.quad2d import OBSERVATION_KEYS, make_environment

#: Default control period of the Gymnasium environments, s (actions held over 50 substeps).
DEFAULT_GYM_CONTROL_DT = 0.01
NAMESPACE = "decm_mj"
ENTRY_POINT = "decm_mj.suite.gym_env:Quad2DEnv"


def gym_id(task: str) -> str:
    """The Gymnasium id of a suite task: "task1" -> "decm_mj/Task1-v0"."""
    return f"{NAMESPACE}/{task[:1].upper()}{task[1:]}-v0"


#: {Gymnasium id: suite task name} for every task of the suite.
GYM_IDS: dict[str, str] = {gym_id(t.name): t.name for t in NAVIGATION_TASKS + EXPLORATION_TASKS}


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


def register_environments() -> tuple[str, ...]:
    """Register every id of :data:`GYM_IDS` (idempotent); returns the ids."""
    for env_id, task in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=ENTRY_POINT, kwargs={"task": task})
    return tuple(GYM_IDS)


register_environments()

__all__ = ["DEFAULT_GYM_CONTROL_DT", "GYM_IDS", "Quad2DEnv", "flat_observation", "gym_id",
           "register_environments"]
