"""decm-mj: a MuJoCo testbed for DE-CCM (disturbance-estimation-based contraction control).

The stable Python API (docs/api.md) is exported here; heavy submodules (mujoco,
torch, cvxpy, casadi) are imported lazily on first use.
"""

from __future__ import annotations

import importlib

from decm_mj.ccm.metric import Metric, load_metric
from decm_mj.dynamics.disturbance import PaperDisturbance, true_disturbance
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import QuadrotorParams
from decm_mj.version import __version__

_LAZY = {
    "solve_geodesic": "decm_mj.geodesic.solver",
    "simulate": "decm_mj.simulation.loop",
    "load_learned_model": "decm_mj.learning",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'decm_mj' has no attribute {name!r}")


__all__ = [
    "Metric", "PaperDisturbance", "PlanarQuadrotor", "QuadrotorParams", "__version__",
    "load_learned_model", "load_metric", "simulate", "solve_geodesic", "true_disturbance",
]
