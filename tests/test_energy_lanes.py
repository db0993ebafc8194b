"""The gradient-only geodesic energy with the quadrature nodes in SIMD lanes
(decm_mj/geodesic/energy_lanes.py) is the per-node kernel's, bitwise: E and every entry of
the gradient are the same floats on random curves of both shipped metrics, several
discretizations, and curves through states where W is not positive definite (E = inf)."""

from __future__ import annotations

import numpy as np
import pytest

from decm_mj.ccm.metric import load_metric
from decm_mj.geodesic import kernels as gk
from decm_mj.geodesic.discretization import Discretization
from decm_mj.geodesic.energy_kernels import energy_and_derivatives
from decm_mj.geodesic.energy_lanes import (
    LANES,
    energy_and_gradient_lanes,
    lanes_fit,
    lanes_scratch_size,
)
from decm_mj.geodesic.linalg_kernels import pack_symmetric


@pytest.mark.parametrize("metric_name", ["own", "authors"])
@pytest.mark.parametrize("degree, nodes", [(12, 15), (8, 9), (5, 9), (12, 16), (3, 3)])
def test_lanes_energy_is_the_per_node_kernels_bitwise(metric_name, degree, nodes):
    metric = load_metric(metric_name)
    K = metric.exponents.shape[0]
    sc, kind, exps = pack_symmetric(metric.coeffs), metric.kind_code, metric.exponents
    disc = Discretization.build(degree, nodes).packed()
    m = degree - 1
    n = 6 * m
    work = np.zeros(gk.work_size(K, m))
    H_gn, H_c = np.zeros((n, n)), np.zeros((n, n))
    scratch = np.zeros(lanes_scratch_size(K, m))
    rng = np.random.default_rng(degree * 100 + nodes)
    finite = 0
    for trial in range(150):
        x_star = np.concatenate([rng.uniform(0, 10, 2), rng.uniform(-0.6, 0.6, 1),
                                 rng.uniform(-1.5, 1.5, 3)])
        x = x_star + rng.normal(0, [0.5, 0.5, 0.3, 0.8, 0.8, 0.5])
        a = rng.normal(0, 0.05 if trial % 2 else 0.4, (m, 6))
        mid, half = 0.5 * (x_star + x), 0.5 * (x - x_star)
        g1, g2 = np.zeros(n + 12), np.zeros(n + 12)
        E1 = energy_and_derivatives(kind, exps, sc, disc, mid, half, a, g1, False, H_gn, H_c,
                                    work)
        E2 = energy_and_gradient_lanes(kind, exps, sc, disc, mid, half, a, g2, scratch)
        if np.isfinite(E1):
            finite += 1
            assert E1.hex() == E2.hex()
            assert g1.tobytes() == g2.tobytes()
        else:
            assert E1 == E2  # both inf: W is not positive definite at a node
    assert finite >= 50  # many curves inside the metric's domain (the authors' is smaller)


def test_the_solver_uses_the_lanes_for_its_default_discretization(metric):
    """The default discretization fits the lanes in the solver's Hessian buffers; more
    nodes than lanes take the per-node kernel."""
    K = metric.exponents.shape[0]
    m = 11
    assert lanes_fit(K, m, 15, 2 * (6 * m) ** 2)
    assert not lanes_fit(K, m, LANES + 1, 2 * (6 * m) ** 2)
    assert not lanes_fit(K, 4, 9, 2 * 24 ** 2)  # a small degree: the buffers are too small


def test_a_zero_pivot_is_not_positive_definite_and_raises_nothing():
    """A W whose pivot is exactly zero (here W = 0 at every node: all metric coefficients
    zero) gives E = inf in both kernels; the lanes kernel divided every lane's pivot and
    raised ZeroDivisionError inside the compiled control step."""
    metric = load_metric("own")
    K = metric.exponents.shape[0]
    kind, exps = metric.kind_code, metric.exponents
    sc = np.zeros_like(pack_symmetric(metric.coeffs))
    disc = Discretization.build(12, 15).packed()
    m, n = 11, 66
    x_star, x = np.array([1.0, 1.0, 0.1, 0.2, 0.0, 0.0]), np.array([1.5, 1.2, 0.0, 0.1, 0, 0])
    mid, half = 0.5 * (x_star + x), 0.5 * (x - x_star)
    a = np.zeros((m, 6))
    E_lanes = energy_and_gradient_lanes(kind, exps, sc, disc, mid, half, a, np.zeros(n + 12),
                                        np.zeros(lanes_scratch_size(K, m)))
    E_node = energy_and_derivatives(kind, exps, sc, disc, mid, half, a, np.zeros(n + 12),
                                    False, np.zeros((n, n)), np.zeros((n, n)),
                                    np.zeros(gk.work_size(K, m)))
    assert E_lanes == np.inf and E_node == np.inf
