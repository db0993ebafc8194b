"""Baseline policies for the ``-v1`` Gymnasium environments, and one episode's return.

A policy here is an object with ``reset(obs, info)`` (at the start of an episode) and
``__call__(obs, info) -> action`` (a float32 (2,) in [-1, 1]); it sees only what a learned
policy sees: the observation and ``info["time_s"]``.

- :class:`DeCcmPolicy`: the paper's DE-CCM law (the project's metric, no learned model, the
  estimator every 2 ms) commanding from the observed state, its thrusts normalized: the
  environment's ``control_dt`` must divide the estimator period (2 ms: 0.2, 0.4, 1 or 2 ms);
- :class:`HoverPolicy`: the hover thrust m g / 2 on both rotors;
- :class:`RandomPolicy`: uniform actions in [-1, 1]^2 from a seeded generator.

:func:`episode_return` flies one episode and returns its return, length and status.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decm_mj.params import QuadrotorParams


def _shaped(env):
    from decm_mj.suite.gym_env import ShapedQuad2DEnv

    base = getattr(env, "unwrapped", env)
    if not isinstance(base, ShapedQuad2DEnv):
        raise TypeError(f"a -v1 environment (ShapedQuad2DEnv) is needed, got {base!r}")
    return base


class DeCcmPolicy:
    """DE-CCM's commands as actions (see the module docstring); ``metric``: a name or path
    for :func:`decm_mj.ccm.metric.load_metric` (default the project's)."""

    def __init__(self, env, metric: str | None = None) -> None:
        from decm_mj.ccm.metric import load_metric

        self.env = _shaped(env)
        self.metric = load_metric(metric)
        self.controller = None

    def reset(self, obs: np.ndarray, info: dict) -> None:
        from decm_mj.controllers.contraction import make_controller

        reference = self.env.dm_env.task.reference
        self.controller = make_controller("de-ccm", self.metric, reference)
        self.controller.reset(float(info["time_s"]), np.array(obs[:6], dtype=float),
                              self.env.control_dt)

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        if self.controller is None:
            raise RuntimeError("call reset(obs, info) at the start of an episode")
        out = self.controller.command(float(info["time_s"]), np.array(obs[:6], dtype=float))
        # the law keeps u in U: the normalized thrusts are in [-1, 1] up to rounding
        return np.clip(self.env.normalized(out.u), -1.0, 1.0).astype(np.float32)


@dataclass
class HoverPolicy:
    """The hover thrust m g / 2 on both rotors (nominal parameters), normalized."""

    env: object

    def reset(self, obs: np.ndarray, info: dict) -> None:
        hover = QuadrotorParams().hover_thrust
        self.action = _shaped(self.env).normalized(np.full(2, hover)).astype(np.float32)

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        return self.action.copy()


@dataclass
class RandomPolicy:
    """Uniform actions in [-1, 1]^2; ``seed`` seeds the generator at each reset."""

    seed: int = 0

    def reset(self, obs: np.ndarray, info: dict) -> None:
        self.rng = np.random.default_rng(self.seed)

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, 2).astype(np.float32)


@dataclass(frozen=True)
class EpisodeResult:
    """One episode: its return (the sum of the rewards), its length (actions) and how it
    ended (``info["status"]``: ok or the verdict)."""

    total_reward: float
    steps: int
    status: str


def episode_return(env, policy, seed: int) -> EpisodeResult:
    """Fly one episode of ``env`` (reset with ``seed``) under ``policy``."""
    obs, info = env.reset(seed=seed)
    policy.reset(obs, info)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    return EpisodeResult(total, steps, info["status"])


__all__ = ["DeCcmPolicy", "EpisodeResult", "HoverPolicy", "RandomPolicy", "episode_return"]
