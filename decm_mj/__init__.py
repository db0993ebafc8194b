"""decm-mj: a MuJoCo testbed for DE-CCM (disturbance-estimation-based contraction control).

The stable Python API (docs/api.md) is exported here, every name imported on first use:
importing ``decm_mj`` loads none of numba, mujoco, torch, cvxpy or casadi. It registers the
task suite's Gymnasium ids (``gymnasium.make("decm_mj/Task1-v1")``, docs/gymnasium.md) by
their entry-point strings, which import nothing until an environment is made: now if
Gymnasium is imported, else as soon as it is (without importing it). It points numba's
kernel cache at a folder of this version of the sources (:mod:`decm_mj.numba_cache`).
"""

from __future__ import annotations

import importlib

from decm_mj.numba_cache import use_versioned_cache
from decm_mj.version import __version__

# numba's compiled kernels in a folder of this version of the sources (before any kernel
# module is imported): its own cache misses a change of a called kernel's file
use_versioned_cache()

_LAZY = {
    "Metric": "decm_mj.ccm.metric",
    "load_metric": "decm_mj.ccm.metric",
    "PaperDisturbance": "decm_mj.dynamics.disturbance",
    "true_disturbance": "decm_mj.dynamics.disturbance",
    "PlanarQuadrotor": "decm_mj.dynamics.model",
    "QuadrotorParams": "decm_mj.params",
    "solve_geodesic": "decm_mj.geodesic.solver",
    "simulate": "decm_mj.simulation.loop",
    "load_learned_model": "decm_mj.learning",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'decm_mj' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


def _register_gymnasium_ids() -> None:
    from decm_mj.suite.registration import register_when_imported

    register_when_imported()


_register_gymnasium_ids()

__all__ = [
    "Metric", "PaperDisturbance", "PlanarQuadrotor", "QuadrotorParams", "__version__",
    "load_learned_model", "load_metric", "simulate", "solve_geodesic", "true_disturbance",
]
