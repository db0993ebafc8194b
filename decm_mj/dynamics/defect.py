"""How far a reference (x*(t), u*(t)) is from being a trajectory of the planning dynamics.

The planning (learned) dynamics are F_l(x, u) = f(x) + B (u + d_hat(x)) (d_hat = 0 without
learning). A reference is a trajectory of F_l when its own time derivative equals F_l along
it; the *defect*

    e(t) = xdot*(t) - F_l(x*(t), u*(t))    (N, 6), units of the state derivative,

measures the difference. B is constant here, so a defect in the span of B (the rows v_z and
phidot) is *matched*: some other input u* + B^+ e would remove it. The *unmatched* part

    (I - B B^+) e(t)    (rows p_x, p_z, phi, v_x; v_z and phidot are zero)

is what no input can follow: a contraction law that tracks such a reference has to fight it
(the term -(M(x*) gamma_s(0))^T xdot* of dE/dt). These are pure functions of the reference,
the learned model and the plant parameters, usable by the planning and the controllers layer
alike.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, QuadrotorParams


def _times(t) -> np.ndarray:
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    if tt.ndim != 1:
        raise ValueError(f"defect times must have shape (N,), got {np.shape(t)}")
    if not np.all(np.isfinite(tt)):
        raise ValueError("defect times must be finite")
    return tt


def model_derivative(x: np.ndarray, u: np.ndarray,
                     learned_model: Callable[[np.ndarray], np.ndarray] | None = None,
                     params: QuadrotorParams | None = None) -> np.ndarray:
    """F_l(x, u) = f(x) + B (u + d_hat(x)), (N, 6), for states x (N, 6) and inputs u (N, 2) N;
    ``learned_model`` maps states (N, 6) to d_hat (N, 2) N (None: d_hat = 0)."""
    model = PlanarQuadrotor(params)
    d = None if learned_model is None else np.asarray(learned_model(x), dtype=float)
    return model.xdot(x, u, d)


def reference_defect(reference, t, learned_model: Callable[[np.ndarray], np.ndarray] | None
                     = None, params: QuadrotorParams | None = None) -> np.ndarray:
    """xdot*(t) - F_l(x*(t), u*(t)) (N, 6) at times t (N,) s.

    ``reference`` needs ``sample(t) -> (x (N, 6), u (N, 2))`` and ``sample_xdot(t) -> (N, 6)``
    (its own time derivative); ValueError naming the reference otherwise. ``learned_model``:
    the d_hat of the planning dynamics (None: no learning); ``params``: the plant (default
    the nominal one).
    """
    sample_xdot = getattr(reference, "sample_xdot", None)
    if sample_xdot is None or not callable(sample_xdot):
        raise ValueError(f"the reference {reference!r} has no sample_xdot: its time derivative "
                         "is needed for the defect")
    tt = _times(t)
    x, u = reference.sample(tt)
    x = np.asarray(x, dtype=float).reshape(tt.size, STATE_DIM)
    u = np.asarray(u, dtype=float).reshape(tt.size, -1)
    xdot = np.asarray(sample_xdot(tt), dtype=float).reshape(tt.size, STATE_DIM)
    return xdot - model_derivative(x, u, learned_model, params)


def unmatched_projector(params: QuadrotorParams | None = None) -> np.ndarray:
    """I - B B^+ (6, 6): the projection onto the directions no input reaches."""
    B = PlanarQuadrotor(params).B_const
    return np.eye(STATE_DIM) - B @ np.linalg.pinv(B)


def unmatched_defect(reference, t, learned_model: Callable[[np.ndarray], np.ndarray] | None
                     = None, params: QuadrotorParams | None = None) -> np.ndarray:
    """(I - B B^+) (xdot*(t) - F_l(x*(t), u*(t))) (N, 6): :func:`reference_defect` without its
    matched part (the rows v_z and phidot are zero; B u* drops out, so the input of the
    reference does not enter)."""
    e = reference_defect(reference, t, learned_model, params)
    return e @ unmatched_projector(params).T


def metric_norm(e: np.ndarray, M: np.ndarray) -> np.ndarray:
    """sqrt(e^T M e) (N,) for defects e (N, 6) and metrics M (N, 6, 6) (e.g. M(x*(t)))."""
    e = np.asarray(e, dtype=float)
    q = np.einsum("ni,nij,nj->n", e, np.asarray(M, dtype=float), e)
    return np.sqrt(np.maximum(q, 0.0))


__all__ = ["metric_norm", "model_derivative", "reference_defect", "unmatched_defect",
           "unmatched_projector"]
