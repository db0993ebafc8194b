"""Plug in your own controller: a hover PD law flown with ``decm_mj.simulate``.

A controller has ``name``, ``rate`` (contraction rate, nan if none), ``reset(t0, x0,
control_dt)`` and ``command(t, x) -> ControlOutput``; the input is held between samples.

    .venv/bin/python examples/own_controller.py [OUT_DIR]
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

import decm_mj
from decm_mj.types import ControlOutput


class HoverPD:
    """Hold a level hover at a set-point: PD on position, PD on the roll angle."""

    name = "hover-pd"
    rate = math.nan  # no contraction rate: the summary's energy fields stay null

    def __init__(self, setpoint=(2.0, 2.0), kp=4.0, kd=4.0, k_phi=100.0, k_w=20.0):
        p = decm_mj.PlanarQuadrotor().params
        self.m, self.g, self.j_over_l = p.mass, p.gravity, p.inertia / p.arm
        self.x_ref = np.array([setpoint[0], setpoint[1], 0.0, 0.0, 0.0, 0.0])
        self.u_ref = np.full(2, 0.5 * p.mass * p.gravity)  # hover thrust per rotor, N
        self.gains = (kp, kd, k_phi, k_w)

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        """Called once before the flight; this law keeps no state."""

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        kp, kd, k_phi, k_w = self.gains
        e = x - self.x_ref  # state (p_x, p_z, phi, v_x, v_z, phidot); body-frame velocities
        # near level flight v_x' = -g phi and v_z' = (u1 + u2) / m - g
        phi_des = float(np.clip((kp * e[0] + kd * e[3]) / self.g, -0.3, 0.3))
        collective = self.m * (self.g - kp * e[1] - kd * e[4])  # u1 + u2, N
        roll_acc = -k_phi * (x[2] - phi_des) - k_w * x[5]  # phidot' = (l / J)(u1 - u2)
        diff = roll_acc * self.j_over_l  # u1 - u2, N
        u = np.array([0.5 * (collective + diff), 0.5 * (collective - diff)])
        return ControlOutput(u=u, x_ref=self.x_ref, u_ref=self.u_ref)


def main(out_dir: Path) -> int:
    x0 = [1.7, 1.8, 0.0, 0.0, 0.0, 0.0]  # 0.36 m from the set-point
    rollout = decm_mj.simulate(HoverPD(), x0=x0, disturbance=None, duration=2.0)
    error = np.hypot(*(rollout.x[:, :2] - rollout.x_ref[:, :2]).T)
    s = rollout.summary
    print(f"status {s['status']}, cost_J {s['cost_J']:.3f}, position error "
          f"{error[0]:.3f} m at t = 0 -> {s['final_position_error_m']:.4f} m at t = 2 s")
    print(f"wrote {rollout.save(out_dir / 'rollout.npz')}")
    return 0 if s["status"] == "ok" else 1


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="decm-"))
    out.mkdir(parents=True, exist_ok=True)
    sys.exit(main(out))
