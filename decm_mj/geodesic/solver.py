"""Minimal-energy curves (geodesics) of the contraction metric M(x) = W(x)^{-1}.

The geodesic gamma(s), s in [0, 1], joins the desired state gamma(0) = x* to the actual
state gamma(1) = x and minimizes the Riemann energy

    E = int_0^1 gamma_s^T M(gamma) gamma_s ds.

Method: Chebyshev pseudospectral (Leung & Manchester 2017): the curve is a Chebyshev
polynomial of degree D with the endpoints built in, and E is discretized with a quadrature
rule (:mod:`decm_mj.geodesic.discretization`). Newton's method on the free coefficients
uses the exact Hessian (derivative formulas in :mod:`decm_mj.geodesic.reference`).

Tangents: the control law needs gamma_s(0) and gamma_s(1). They are computed from the
first variation of the energy, dE/dx = 2 M(x) gamma_s(1) and dE/dx* = -2 M(x*) gamma_s(0),
with the endpoint derivatives of the discrete energy at the optimal coefficients (the
envelope theorem makes them the exact derivatives of the computed E). They converge much
faster with the degree than the polynomial's derivative at s = 0, 1 (at degree 8, worst
relative error 1.6e-2 against 4e-1 on random pairs), and they are consistent with E, which
is what the energy condition of the controller differentiates.

Defaults (benchmarks/bench_geodesic.py, synthesized metric, random pairs of X with position
offsets up to 2 m): degree 12 on 15 CGL nodes is the lowest setting whose worst energy
error over 3 x 1,000 pairs stays below 1e-5 (6.5e-6 on the hardest pair, whose geodesic
swings to phi = 1.3 rad; typically < 1e-7), with tangents within 4e-4. The energy, not the
tangents, sets the degree here. Warm-started solves 0.2 ms apart cost about one energy
evaluation plus one triangular solve pair.

Domain: W is certified positive definite on X only (the synthesized one turns indefinite
near |v_x| = 2.4). Far-apart endpoints can have geodesics that leave X; a trial curve
through a node where W is not positive definite has infinite energy and is rejected.

Modules: this one holds the public API (:func:`solve_geodesic`, :class:`GeodesicSolver`,
:class:`Geodesic`); :mod:`decm_mj.geodesic.reference` a plain numpy reference
implementation (readable, full Newton with a backtracking line search); the numba hot path
with warm starts and chord Newton is :mod:`decm_mj.geodesic.kernels`, wrapped by
:class:`GeodesicSolver`.

Fallback when a solve does not converge (iteration limit, failed line search, W not
positive definite along a trial curve): the best iterate found (lowest energy; the solver
is monotone, so never above its starting curve) is returned with ``converged=False``. The
caller decides (the run contract, docs/run-contract.md, *How a flight ends*: the run reuses
the previous sample's curve, counts the failure and ends after 5 in a row). If even the
starting curve has no finite energy, ``energy`` is ``inf`` and the tangents are nan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from decm_mj.ccm.metric import Metric
from decm_mj.geodesic import kernels as gk
from decm_mj.geodesic.discretization import (
    Discretization,
    chebyshev_coefficients,
    evaluate_curve,
)
from decm_mj.geodesic.energy_kernels import MAX_EXPONENT
from decm_mj.geodesic.linalg_kernels import pack_symmetric
from decm_mj.params import STATE_DIM

#: Default settings, chosen by the accuracy/speed study in benchmarks/bench_geodesic.py.
DEFAULT_DEGREE = 12
DEFAULT_NODES = 15
DEFAULT_TOL = 1e-8
DEFAULT_MAX_ITER = 50
#: Solves after which a reused Hessian factor is recomputed regardless (0.1 s at 0.2 ms).
DEFAULT_MAX_FACTOR_AGE = 500
DEFAULT_SAMPLES = 17


class GeodesicInputError(ValueError):
    """Geodesic endpoints that are not finite states of shape (6,)."""


def check_endpoints(x_star: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate the endpoints: float arrays (6,), all finite; GeodesicInputError otherwise."""
    out = []
    for name, v in (("x_star", x_star), ("x", x)):
        arr = np.asarray(v, dtype=float)
        if arr.shape != (STATE_DIM,):
            raise GeodesicInputError(
                f"geodesic endpoint {name} must have shape (6,), got {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise GeodesicInputError(
                f"geodesic endpoint {name} has non-finite entries at indices "
                f"{bad.tolist()}: {arr.tolist()}")
        out.append(arr)
    return out[0], out[1]


@dataclass(frozen=True)
class Geodesic:
    """A solved geodesic from x* (s = 0) to x (s = 1).

    energy: Riemann energy E (discretized), metric units (inf if no curve of finite energy
    was found); gamma_s0, gamma_s1: tangents d gamma / ds at s = 0 and s = 1, (6,), from
    the first variation of the energy (:func:`first_variation_tangents`; nan if the
    energy is not finite); converged: whether the Newton decrement fell below tol * E
    (False: the best iterate); iterations: accepted Newton steps; s (S,) and samples
    (S, 6): the curve at uniform s; coefficients: Chebyshev coefficients (D + 1, 6) of
    gamma(2 s - 1) (``evaluate_curve(coefficients, [0, 1])`` gives the polynomial's own end
    tangents, which converge more slowly); decrement: the last Newton decrement
    g^T H^{-1} g (units of E).
    """

    energy: float
    gamma_s0: np.ndarray
    gamma_s1: np.ndarray
    converged: bool
    iterations: int
    s: np.ndarray
    samples: np.ndarray
    coefficients: np.ndarray
    decrement: float

    @classmethod
    def from_solution(cls, x_star, x, a, energy, tangents, converged, iterations, decrement,
                      n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
        """Assemble the result from the free coefficients a (D - 1, 6) and the tangents
        (gamma_s0, gamma_s1)."""
        c = chebyshev_coefficients(x_star, x, a)
        s = np.linspace(0.0, 1.0, n_samples)
        samples, _ = evaluate_curve(c, s)
        g0, g1 = (np.array(v, dtype=float) for v in tangents)
        return cls(float(energy), g0, g1, bool(converged), int(iterations), s, samples, c,
                   float(decrement))


def first_variation_tangents(metric: Metric, x_star: np.ndarray, x: np.ndarray,
                             dE_dx_star: np.ndarray, dE_dx: np.ndarray):
    """Tangents from the endpoint derivatives of the energy (first variation):
    dE/dx = 2 M(x) gamma_s(1) and dE/dx* = -2 M(x*) gamma_s(0), so
    gamma_s(1) = W(x) dE/dx / 2 and gamma_s(0) = -W(x*) dE/dx* / 2.

    For the discrete minimizer, dE/dx at fixed coefficients is the total derivative of the
    computed energy (dE/da = 0, envelope theorem); these tangents converge much faster with
    the degree than the polynomial's derivative at the ends (benchmarks/bench_geodesic.py
    measures both). Returns (gamma_s0, gamma_s1), (6,) each.
    """
    return -0.5 * metric.W(x_star) @ dE_dx_star, 0.5 * metric.W(x) @ dE_dx


# --------------------------------------------------------------------------- numba solver

class GeodesicSolver:
    """Stateful, allocation-free geodesic solver for the control loop (numba hot path).

    Each :meth:`solve` warm-starts from the previous solution and reuses the previous
    Hessian factor (chord Newton, refactored only when a step fails or stops contracting;
    see :mod:`decm_mj.geodesic.kernels`). The first solve, and the first after
    :meth:`reset`, starts from the straight line. Results are read without creating
    Python objects from :attr:`out` (``out[OUT_ENERGY]``; tangents are the views
    :attr:`gamma_s0`, :attr:`gamma_s1`) or through the properties below; :meth:`result`
    returns a :class:`Geodesic` (a copy). Compiled callers use :attr:`kernel_args`.

    Parameters: degree D of the curve (>= 2); n_nodes quadrature nodes (>= D); tol the
    relative Newton-decrement tolerance (stop when g^T H^{-1} g <= tol * E); max_iter the
    step limit per solve; max_factor_age the number of solves after which a reused Hessian
    factor is recomputed; quadrature "cgl" (Clenshaw-Curtis, the solver's rule) or
    "gauss-legendre" (used by the tests for an independent high-order reference);
    line_check: compare each warm start with the straight line and start from the lower
    (costs one energy evaluation per solve; off by default: a cold start is the line, so
    E <= E_line always holds then, and along a tracked trajectory the warm start is the
    continuation of such a solution).

    Accuracy of reused factors: the decrement is measured with the factored Hessian H_f,
    so the energy excess over the discrete optimum is about (1/2) g^T H^{-1} g
    <= (kappa / 2) tol E with kappa = lambda_max(H_f H^{-1}), bounded by the metric's
    condition number when the 2 Q^T M Q term dominates H.
    """

    def __init__(self, metric: Metric, degree: int = DEFAULT_DEGREE,
                 n_nodes: int = DEFAULT_NODES, tol: float = DEFAULT_TOL,
                 max_iter: int = DEFAULT_MAX_ITER,
                 max_factor_age: int = DEFAULT_MAX_FACTOR_AGE,
                 quadrature: str = "cgl", line_check: bool = False) -> None:
        if not (isinstance(tol, (int, float)) and 0.0 < tol < 1.0):
            raise ValueError(f"tol must be a number in (0, 1), got {tol!r}")
        for name, v in (("max_iter", max_iter), ("max_factor_age", max_factor_age)):
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if int(metric.exponents.max(initial=0)) > MAX_EXPONENT:
            raise ValueError(
                f"metric feature exponents up to {MAX_EXPONENT} are supported, got "
                f"{int(metric.exponents.max())}")
        self.metric = metric
        self.discretization = Discretization.build(degree, n_nodes, quadrature)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.max_factor_age = int(max_factor_age)
        self.line_check = bool(line_check)
        m = self.discretization.n_free
        n = STATE_DIM * m
        self.coef = np.zeros((m, STATE_DIM))
        self.factor = np.zeros((n, n))
        self.work = np.zeros(gk.work_size(metric.exponents.shape[0], m))
        self.out = np.full(gk.OUT_SIZE, np.nan)
        self.istate = np.zeros(gk.ISTATE_SIZE, dtype=np.int64)
        self._disc = self.discretization.packed()
        self._sym_coeffs = pack_symmetric(metric.coeffs)
        self.kernel_args = (metric.kind_code, metric.exponents, self._sym_coeffs, self._disc)
        """(kind, exps, sym_coeffs, disc): the leading constant arguments of
        :func:`~decm_mj.geodesic.kernels.solve_geodesic_kernel`, followed by x_star, x,
        tol, max_iter, max_factor_age, line_check and the state
        (coef, factor, work, out, istate)."""

    def reset(self) -> None:
        """Forget the warm start and the Hessian factor (next solve starts straight)."""
        self.coef[:] = 0.0
        self.istate[:] = 0
        self.out[:] = np.nan

    def warm_start(self, coefficients: np.ndarray) -> None:
        """Start the next solve from a curve given by its Chebyshev coefficients
        (D' + 1, 6) of any degree D' (e.g. another solver's :meth:`coefficients`): the
        coefficients of degree 2..D are kept (missing ones zero, higher ones dropped); the
        endpoints of the next solve replace degrees 0 and 1. The Hessian factor is dropped.
        """
        c = np.asarray(coefficients, dtype=float)
        if c.ndim != 2 or c.shape[1] != STATE_DIM or not np.all(np.isfinite(c)):
            raise ValueError(f"coefficients must be finite with shape (D + 1, 6), got {c.shape}")
        self.coef[:] = 0.0
        k = min(self.coef.shape[0], max(c.shape[0] - 2, 0))
        self.coef[:k] = c[2:2 + k]
        self.istate[gk.IST_HAS_FACTOR] = 0

    def solve(self, x_star: np.ndarray, x: np.ndarray) -> bool:
        """Solve from x_star (s = 0) to x (s = 1), float arrays (6,); returns converged.

        Raises GeodesicInputError for non-finite endpoints or a wrong shape.
        """
        if not (type(x_star) is np.ndarray and x_star.dtype == np.float64
                and x_star.flags.c_contiguous):
            x_star = np.ascontiguousarray(x_star, dtype=float)
        if not (type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous):
            x = np.ascontiguousarray(x, dtype=float)
        code = gk.solve_geodesic_kernel(
            self.kernel_args[0], self.kernel_args[1], self._sym_coeffs, self._disc, x_star,
            x, self.tol, self.max_iter, self.max_factor_age, self.line_check, self.coef,
            self.factor, self.work, self.out, self.istate)
        if code == gk.CODE_BAD_ENDPOINT:
            check_endpoints(x_star, x)  # raises with the offending values
            raise GeodesicInputError(f"bad geodesic endpoints {x_star!r}, {x!r}")
        return code == gk.CODE_CONVERGED

    def _tangents(self) -> np.ndarray:
        """out's tangent slots (12,), filled from the last solve's endpoint partials when a
        caller solved without them (:func:`~decm_mj.geodesic.kernels.solve_geodesic_core`,
        the fused control step)."""
        tangents = self.out[gk.OUT_GAMMA_S0:gk.OUT_GAMMA_S0 + 2 * STATE_DIM]
        if np.isnan(tangents[0]) and np.isfinite(self.out[gk.OUT_ENERGY]):
            gk.write_tangents(self.kernel_args[0], self.kernel_args[1], self._sym_coeffs,
                              self.work, self.out)
        return tangents

    @property
    def gamma_s0(self) -> np.ndarray:
        """Tangent d gamma / ds at s = 0 of the last solve, (6,) view into :attr:`out`
        (nan if its energy is not finite)."""
        return self._tangents()[:STATE_DIM]

    @property
    def gamma_s1(self) -> np.ndarray:
        """Tangent d gamma / ds at s = 1 of the last solve, (6,) view into :attr:`out`."""
        return self._tangents()[STATE_DIM:]

    @property
    def endpoint_partials(self) -> tuple[np.ndarray, np.ndarray]:
        """(dE/dx*, dE/dx) of the last solve, (6,) views into :attr:`out`: the first
        variation, dE/dx = 2 M(x) gamma_s(1) and dE/dx* = -2 M(x*) gamma_s(0)."""
        return (self.out[gk.OUT_DE_DX_STAR:gk.OUT_DE_DX_STAR + STATE_DIM],
                self.out[gk.OUT_DE_DX:gk.OUT_DE_DX + STATE_DIM])

    @property
    def energy(self) -> float:
        """Riemann energy of the last solve (inf if no finite-energy curve was found)."""
        return float(self.out[gk.OUT_ENERGY])

    @property
    def converged(self) -> bool:
        return bool(self.istate[gk.IST_CONVERGED])

    @property
    def iterations(self) -> int:
        return int(self.istate[gk.IST_ITERATIONS])

    @property
    def factorizations(self) -> int:
        """Hessian evaluations in the last solve."""
        return int(self.istate[gk.IST_FACTORIZATIONS])

    @property
    def decrement(self) -> float:
        return float(self.out[gk.OUT_DECREMENT])

    @property
    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """(x_star, x) of the last solve (views into :attr:`out`)."""
        return (self.out[gk.OUT_X_STAR:gk.OUT_X_STAR + STATE_DIM],
                self.out[gk.OUT_X:gk.OUT_X + STATE_DIM])

    def coefficients(self) -> np.ndarray:
        """Chebyshev coefficients (D + 1, 6) of the last curve gamma(2 s - 1)."""
        return chebyshev_coefficients(*self.endpoints, self.coef)

    def curve(self, s: np.ndarray) -> np.ndarray:
        """The last curve at parameters s (S,) in [0, 1], (S, 6)."""
        return evaluate_curve(self.coefficients(), s)[0]

    def result(self, n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
        """The last solve as a :class:`Geodesic` (copies)."""
        return Geodesic.from_solution(
            *self.endpoints, self.coef, self.energy, (self.gamma_s0, self.gamma_s1),
            self.converged, self.iterations, self.decrement, n_samples)


def solve_geodesic(metric: Metric, x_star: np.ndarray, x: np.ndarray, *,
                   degree: int = DEFAULT_DEGREE, n_nodes: int = DEFAULT_NODES,
                   tol: float = DEFAULT_TOL, max_iter: int = DEFAULT_MAX_ITER,
                   n_samples: int = DEFAULT_SAMPLES) -> Geodesic:
    """The geodesic of ``metric`` from the desired state x_star (s = 0) to the actual state
    x (s = 1), each (6,), from a cold start (the straight line).

    Returns a :class:`Geodesic` with .energy, .gamma_s0, .gamma_s1, .converged,
    .iterations, .samples (n_samples, 6) at uniform s. Raises GeodesicInputError (a
    ValueError) naming non-finite endpoints. For repeated solves use
    :class:`GeodesicSolver` (warm starts).
    """
    x_star, x = check_endpoints(x_star, x)
    solver = GeodesicSolver(metric, degree, n_nodes, tol, max_iter)
    solver.solve(x_star, x)
    return solver.result(n_samples)


__all__ = [
    "DEFAULT_DEGREE", "DEFAULT_MAX_FACTOR_AGE", "DEFAULT_MAX_ITER", "DEFAULT_NODES",
    "DEFAULT_SAMPLES", "DEFAULT_TOL", "Geodesic", "GeodesicInputError", "GeodesicSolver",
    "check_endpoints", "first_variation_tangents", "solve_geodesic",
]
