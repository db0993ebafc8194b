"""Your own disturbance field (a constant gust) against DE-CCM holding a hover.

A field is any callable ``d(t, x) -> (2,)`` (N per rotor, added to the rotor thrusts);
an optional ``batch(x)`` evaluates states (..., 6) at once. DE-CCM is built from the
synthesized metric and flown with ``decm_mj.simulate``; its estimate converges to the field.

    .venv/bin/python examples/own_disturbance.py [OUT_DIR]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

import decm_mj
from decm_mj.controllers.contraction import make_controller  # DEEP IMPORT (not in the facade)


class Gust:
    """d = value per rotor while t >= onset (s), else zero; value in N."""

    def __init__(self, value=(-0.4, -0.25), onset=0.5):
        self.value, self.onset = np.array(value, float), onset

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.value.copy() if t >= self.onset else np.zeros(2)


class Hover:
    """A reference (decm_mj.types.Reference): level hover at (p_x, p_z) from t = 0."""

    def __init__(self, p_x: float, p_z: float, duration: float):
        self.t0, self.t_final = 0.0, duration
        self.x = np.array([p_x, p_z, 0.0, 0.0, 0.0, 0.0])
        self.u = decm_mj.PlanarQuadrotor().hover_input()

    def sample(self, t):
        n = np.size(t)
        return np.tile(self.x, (n, 1)), np.tile(self.u, (n, 1))


def main(out_dir: Path) -> int:
    reference, gust = Hover(5.0, 5.0, 2.0), Gust()
    controller = make_controller("de-ccm", decm_mj.load_metric(), reference)
    rollout = decm_mj.simulate(controller, reference, x0=[4.8, 4.9, 0, 0, 0, 0],
                               disturbance=gust, duration=2.0)
    s = rollout.summary
    print(f"status {s['status']}, final_position_error_m {s['final_position_error_m']:.4f}, "
          f"energy_bound_ratio_max {s['energy_bound_ratio_max']}")
    print(f"d_true  at t = 2 s: {rollout.d_true[-1].round(3)} N")
    print(f"d_est   at t = 2 s: {rollout.d_est[-1].round(3)} N (EEB {rollout.eeb[-1]:.3g} N)")
    print(f"wrote {rollout.save(out_dir / 'rollout.npz')}")
    return 0 if s["status"] == "ok" else 1


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="decm-"))
    out.mkdir(parents=True, exist_ok=True)
    sys.exit(main(out))
