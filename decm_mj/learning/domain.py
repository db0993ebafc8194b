"""The learner's inputs and domain: which state coordinates the model sees, and where.

The learned model d_hat maps z = [p_x, p_z, v_x, v_z] (state indices 0, 1, 3, 4; m and
m/s) to a force per rotor (2,), N. The learning domain (the workspace of the tasks) is
p in [0, 10]^2 m, v_x in [-2, 2] m/s, v_z in [-1, 1] m/s; distances (Lipschitz constants,
the uniform error bound) are Euclidean in these four coordinates.
"""

from __future__ import annotations

import numpy as np

from decm_mj.params import STATE_DIM, STATE_SET, Box

INPUT_INDICES: tuple[int, ...] = (0, 1, 3, 4)
INPUT_NAMES: tuple[str, ...] = ("p_x", "p_z", "v_x", "v_z")
INPUT_DIM = len(INPUT_INDICES)
OUTPUT_DIM = 2

#: The learning domain in input coordinates z = [p_x, p_z, v_x, v_z].
LEARNING_DOMAIN = Box(lower=(0.0, 0.0, -2.0, -1.0), upper=(10.0, 10.0, 2.0, 1.0))


def select_inputs(x: np.ndarray) -> np.ndarray:
    """The network inputs z (..., 4) of states x (..., 6); ValueError for another shape."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 0 or x.shape[-1] != STATE_DIM:
        raise ValueError(f"states must have shape (..., {STATE_DIM}), got {x.shape}")
    return x[..., list(INPUT_INDICES)]


def sample_domain_states(n: int, rng: np.random.Generator,
                         domain: Box = LEARNING_DOMAIN) -> np.ndarray:
    """n states (n, 6) uniform over the learning domain in the input coordinates.

    phi and phidot (which the model does not see) are uniform over their ranges in X,
    so the states are plausible full states of the vehicle.
    """
    if not (isinstance(n, (int, np.integer)) and n > 0):
        raise ValueError(f"number of samples must be a positive integer, got {n!r}")
    x = np.empty((int(n), STATE_DIM))
    x[:, list(INPUT_INDICES)] = rng.uniform(domain.lo, domain.hi, size=(int(n), INPUT_DIM))
    for i in (2, 5):
        x[:, i] = rng.uniform(STATE_SET.lo[i], STATE_SET.hi[i], size=int(n))
    return x


__all__ = [
    "INPUT_DIM", "INPUT_INDICES", "INPUT_NAMES", "LEARNING_DOMAIN", "OUTPUT_DIM",
    "sample_domain_states", "select_inputs",
]
