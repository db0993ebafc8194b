"""Returns of three baseline policies on a ``-v1`` Gymnasium environment (docs/gymnasium.md).

    MUJOCO_GL=egl python examples/gymnasium_policies.py [ID] [--seeds N] [--control-dt S]
        [--time-limit S]

DE-CCM's own commands (``decm_mj.suite.gym_baselines.DeCcmPolicy``), the hover thrust and
uniform random actions, each for N seeded episodes with a 0.2 m start noise; one line per
episode: return, length, status. The defaults (``decm_mj/Task1-v1``, 2 ms actions: DE-CCM's
estimator runs every 2 ms, 3 s episodes, 2 seeds) take a few seconds.
"""

from __future__ import annotations

import argparse

import gymnasium

import decm_mj  # noqa: F401  (registers the ids)
from decm_mj.suite.gym_baselines import DeCcmPolicy, HoverPolicy, RandomPolicy, episode_return


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("id", nargs="?", default="decm_mj/Task1-v1", help="a -v1 id")
    parser.add_argument("--seeds", type=int, default=2, help="episodes per policy, count")
    parser.add_argument("--control-dt", type=float, default=2e-3, help="action period, s")
    parser.add_argument("--time-limit", type=float, default=3.0, help="episode length, s")
    args = parser.parse_args()
    env = gymnasium.make(args.id, control_dt=args.control_dt, time_limit=args.time_limit,
                         start_noise=0.2)
    policies = {"de-ccm": DeCcmPolicy(env), "hover": HoverPolicy(env)}
    print(f"{args.id}, {args.control_dt * 1e3:g} ms actions, {args.time_limit:g} s episodes")
    print(f"{'policy':8s} {'seed':>4s} {'return':>9s} {'steps':>6s}  status")
    for seed in range(args.seeds):
        policies["random"] = RandomPolicy(seed)
        for name, policy in policies.items():
            r = episode_return(env, policy, seed)
            print(f"{name:8s} {seed:4d} {r.total_reward:9.1f} {r.steps:6d}  {r.status}")
    env.close()


if __name__ == "__main__":
    main()
