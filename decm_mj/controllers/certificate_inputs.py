"""What a contraction controller adds to its flight's certificate, computed after the flight
from the samples it flew (none of it runs in the control loop):

* the reference's unmatched defect weighted by the metric, per sample (the span hypothesis
  H_ref, :mod:`decm_mj.simulation.certificate_diagnostics`);
* with predictor feedback, the true state's Riemann energy against the present reference
  (the energy the certificate checks) and the predictor's error.

Units: states in the paper's units (m, rad, m/s, rad/s), times in s.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from decm_mj.ccm.metric import Metric
from decm_mj.dynamics.defect import unmatched_defect, unmatched_projector
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.geodesic.solver import GeodesicSolver
from decm_mj.params import STATE_DIM

#: Step of the central difference of a reference without ``sample_xdot`` (s).
DERIVATIVE_STEP_S = 1e-6
#: Samples evaluated at once by :func:`weighted_unmatched_defect`: each sample's value is
#: its own (row-wise operations), so the chunk bounds the flight's memory peak (the (N, 6, 6)
#: metric and the solve's work arrays) without changing a bit of the result.
DEFECT_CHUNK = 4096


def reference_derivative(reference, t: np.ndarray) -> np.ndarray:
    """d x*/dt at times t (N,), (N, 6): the reference's own ``sample_xdot`` where it has
    one, else a central difference of its ``sample`` (step :data:`DERIVATIVE_STEP_S`)."""
    t = np.asarray(t, dtype=float)
    xdot = getattr(reference, "sample_xdot", None)
    if callable(xdot):
        return np.asarray(xdot(t), dtype=float).reshape(len(t), STATE_DIM)
    h = DERIVATIVE_STEP_S
    ahead = np.asarray(reference.sample(t + h)[0], dtype=float)
    behind = np.asarray(reference.sample(t - h)[0], dtype=float)
    return (ahead - behind) / (2.0 * h)


def metric_norms(metric: Metric, at: np.ndarray, v: np.ndarray) -> np.ndarray:
    """sqrt(v_i^T M(at_i) v_i) (N,) for states at (N, 6) and vectors v (N, 6), M = W^{-1}
    (a solve with W, no inverse)."""
    at = np.asarray(at, dtype=float).reshape(-1, STATE_DIM)
    v = np.asarray(v, dtype=float).reshape(-1, STATE_DIM)
    out = np.full(len(v), np.nan)
    ok = np.all(np.isfinite(at), axis=1) & np.all(np.isfinite(v), axis=1)
    if ok.any():
        w = metric.W(at[ok])
        mv = np.linalg.solve(w, v[ok][..., None])[..., 0]
        out[ok] = np.sqrt(np.maximum(np.einsum("ni,ni->n", v[ok], mv), 0.0))
    return out


def weighted_unmatched_defect(metric: Metric, plant: PlanarQuadrotor, reference,
                              t: np.ndarray, learned_model: Callable | None = None
                              ) -> np.ndarray:
    """delta(t) = sqrt(r^T M(x*) r) (N,) at times t (N,), r = (I - B B^+)(xdot* -
    f(x*) - B (u* + d_hat(x*))) the part of the reference's defect that no input can
    follow (:func:`decm_mj.dynamics.defect.unmatched_defect`; B constant: the rows of p_x,
    p_z, phi, v_x), xdot* the reference's own time derivative (a central difference of its
    ``sample`` when it has no ``sample_xdot``), d_hat the learned model (zero without).
    Evaluated in chunks of :data:`DEFECT_CHUNK` samples."""
    t = np.asarray(t, dtype=float).reshape(-1)
    parts = [_weighted_unmatched_defect(metric, plant, reference, t[a:a + DEFECT_CHUNK],
                                        learned_model)
             for a in range(0, len(t), DEFECT_CHUNK)]
    return np.concatenate(parts) if parts else np.zeros(0)


def _weighted_unmatched_defect(metric: Metric, plant: PlanarQuadrotor, reference,
                               t: np.ndarray, learned_model: Callable | None) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    x_ref = np.asarray(reference.sample(t)[0], dtype=float).reshape(len(t), STATE_DIM)
    if callable(getattr(reference, "sample_xdot", None)):
        unmatched = unmatched_defect(reference, t, learned_model, plant.params)
    else:
        u_ref = np.asarray(reference.sample(t)[1], dtype=float).reshape(len(t), 2)
        d_ref = (None if learned_model is None
                 else np.asarray(learned_model(x_ref), dtype=float).reshape(len(t), 2))
        defect = reference_derivative(reference, t) - plant.xdot(x_ref, u_ref, d_ref)
        unmatched = defect @ unmatched_projector(plant.params).T
    return metric_norms(metric, x_ref, unmatched)


class SharedDefects:
    """:func:`weighted_unmatched_defect` on a control-sample grid, computed once for the
    flights that share its inputs (the batched loop hands one to the flights of a batch:
    random starts of one task fly the same reference). Each sample's value is its own
    (row-wise operations, the same chunks from the first sample on), so the first n values
    of a longer flight's grid are a shorter flight's, bit for bit. Shared only without a
    learned model and for references with a content ``key``
    (:class:`decm_mj.planning.consistent.ConsistentReference`); otherwise computed as is."""

    def __init__(self) -> None:
        self._values: dict[tuple, np.ndarray] = {}
        #: how many times the defect was computed (the rest were shared)
        self.computed = 0

    def defect(self, metric: Metric, plant: PlanarQuadrotor, reference, t0: float,
               control_dt: float, n: int, delay: int = 0,
               learned_model: Callable | None = None) -> np.ndarray:
        """delta at t0 + k control_dt + delay control_dt, k = 0..n-1 (s), (n,)."""
        key = getattr(reference, "key", None)
        if learned_model is not None or not isinstance(key, str):
            self.computed += 1
            return weighted_unmatched_defect(metric, plant, reference,
                                             _grid(t0, control_dt, n, delay), learned_model)
        full = (key, metric.feature_kind, metric.exponents.tobytes(), metric.coeffs.tobytes(),
                repr(plant.params), float(t0), float(control_dt), int(delay))
        have = self._values.get(full)
        if have is None or len(have) < n:
            self.computed += 1
            have = weighted_unmatched_defect(metric, plant, reference,
                                             _grid(t0, control_dt, n, delay), None)
            self._values[full] = have
        return have[:n].copy()


def _grid(t0: float, control_dt: float, n: int, delay: int) -> np.ndarray:
    """The times a contraction controller's certificate weighs its reference's defect at:
    (t0 + k control_dt) + delay control_dt (s), the operations of its own grid."""
    return (t0 + np.arange(n) * control_dt) + delay * control_dt


def true_energies(metric: Metric, x_ref: np.ndarray, x: np.ndarray, degree: int,
                  nodes: int) -> np.ndarray:
    """E(x*_k, x_k) (N,) by a geodesic solve per sample, warm-started along the sequence
    (nan where a state is not finite or the solve does not converge)."""
    solver = GeodesicSolver(metric, degree, nodes)
    out = np.full(len(x), np.nan)
    for k in range(len(x)):
        a, b = x_ref[k], x[k]
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and solver.solve(a, b):
            out[k] = solver.energy
    return out


__all__ = ["DEFECT_CHUNK", "DERIVATIVE_STEP_S", "SharedDefects", "metric_norms",
           "reference_derivative",
           "true_energies", "weighted_unmatched_defect"]
