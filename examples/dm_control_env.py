"""Drive the dm-control environment of task 1 with the hover thrust and print the rewards.

``tasks.load(name)`` returns a ``dm_control.rl.control.Environment``: actions are the two
rotor thrusts (N, bounded by ``env.action_spec()``), observations hold the state, the
reference state and the tracking error, the reward is 1 on the reference and decays
with the position error. The paper's disturbance acts inside every physics step.

    .venv/bin/python examples/dm_control_env.py [N_STEPS]
"""

from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # nothing renders; silences GLFW on headless hosts

import numpy as np

import decm_mj
import tasks


def main(n_steps: int) -> int:
    env = tasks.load("task1", control_dt=2e-3)  # one action every 2 ms (10 physics steps)
    spec = env.action_spec()
    print(f"action {spec.name}: shape {spec.shape}, min {spec.minimum}, max {spec.maximum} N")
    print(f"observations: {', '.join(env.observation_spec())}; "
          f"control step {env.control_timestep():g} s")
    action = np.clip(decm_mj.PlanarQuadrotor().hover_input(), spec.minimum, spec.maximum)
    step = env.reset()
    total = 0.0
    for i in range(n_steps):
        step = env.step(action)
        total += step.reward
        if i % 10 == 0 or step.last():
            x, r = step.observation["state"], step.observation["reference"]
            print(f"step {i:3d}  reward {step.reward:.4f}  p = ({x[0]:.3f}, {x[1]:.3f}) m"
                  f"  p* = ({r[0]:.3f}, {r[1]:.3f}) m")
        if step.last():
            break
    print(f"total reward {total:.4f} over {i + 1} steps")
    return 0 if math.isfinite(total) else 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 50))
