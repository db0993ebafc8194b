"""Uniform error bound (UEB) of a learned model: the paper's Remark after Assumption 2.

With data points z_i (inputs [p_x, p_z, v_x, v_z]) and residuals r_i >= ||d(z_i) - d_hat(z_i)||,
and d, d_hat Lipschitz with constants L_d, L_dhat on the (convex) domain D, every z in D has

    ||d_tilde(z)|| <= F(z) = min_i ( r_i + (L_d + L_dhat) ||z - z_i|| ),

so sup_D ||d_tilde|| <= sup_D F =: UEB. With true labels r_i is the residual at the data;
with estimated labels r_i = ||label_i - d_hat(z_i)|| + EEB (the estimator's error bound),
which is what the artifact records as "labels + EEB".

sup_D F is computed by branch and bound over boxes (an exact method up to a stated gap):
for a box Q with centre c and half-diagonal h,

    F(c)  <=  max_Q F  <=  min( F(c) + L h,  min_{i near c} (r_i + L max_{z in Q} ||z - z_i||) ),

(F is L-Lipschitz, L = L_d + L_dhat; each cone bounds F on the whole box). Best first:
each round bisects (along the longest side) the open boxes with the largest upper bounds;
boxes whose upper bound is within the tolerance of the best lower value are closed. The
result ``value`` is the largest upper bound over closed and open boxes, a certified upper
bound of sup_D F at any stopping point (a box budget keeps the cost bounded); ``lower`` =
max F(c) found is a value F attains, so the UEB of the definition lies in [lower, value].
F(c) itself is evaluated exactly with a KD-tree: the k nearest points give a candidate m,
which is exact if m <= min_i r_i + L * (distance of the k-th neighbour); otherwise all
points within (m - min r)/L are searched.

Dense data with nearly uniform residuals are the hard case: F is then close to its maximum
near every hole between the points, and closing the boxes there needs boxes much smaller
than the data spacing. For data on a complete rectangular grid a second certified bound is
cheap: every point is within the covering radius rho (half a cell diagonal) of a grid
point, so sup F <= max_i r_i + L rho; the smaller of the two is reported.

Expect the bound to be large: it is at least L times the covering radius of the data (1.6 N
for a 0.2-spaced grid and L = 8), and far from the data it grows by L per unit distance.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from decm_mj.learning.domain import INPUT_DIM, LEARNING_DOMAIN
from decm_mj.params import Box


@dataclass(frozen=True)
class UniformErrorBound:
    """The UEB sup_D ||d - d_hat|| <= value, N, and how it was obtained.

    value: certified upper bound; lower: attained value of F (the definition's UEB lies in
    [lower, value]); argmax: the input z = [p_x, p_z, v_x, v_z] where F = lower;
    lipschitz_d, lipschitz_dhat: the constants used; label_error_bound: the EEB added to
    every residual (0 for true labels); max_residual: max_i r_i (EEB included);
    n_data: points used; n_outside: points dropped for lying outside the domain;
    boxes: boxes evaluated; converged: whether every box was closed within the tolerance
    (otherwise value still bounds, with a larger gap); seconds: wall time; method: which
    bound gave value: the branch and bound's (``branch_and_bound_value``) or, for data on a
    complete grid, ``grid_bound`` = max_i r_i + L * covering radius, whichever is smaller
    (both are certified); trivial_bound: b_d + sup ||d_hat|| (when b_d was given), with
    sup_dhat_norm the certified sup ||d_hat|| over the domain.
    """

    value: float
    lower: float
    argmax: tuple[float, ...]
    lipschitz_d: float
    lipschitz_dhat: float
    label_error_bound: float
    max_residual: float
    n_data: int
    n_outside: int
    boxes: int
    converged: bool
    seconds: float
    method: str = "branch-and-bound over boxes, KD-tree cone bounds"
    branch_and_bound_value: float = math.nan
    grid_bound: float | None = None
    trivial_bound: float | None = None
    sup_dhat_norm: float | None = None

    @property
    def tightest(self) -> float:
        """min(value, trivial_bound): both bound sup ||d - d_hat||."""
        return self.value if self.trivial_bound is None else min(self.value, self.trivial_bound)

    @property
    def gap(self) -> float:
        return self.value - self.lower

    def to_dict(self) -> dict:
        return {**asdict(self), "tightest": self.tightest}


class SupResult(NamedTuple):
    """sup F lies in [lower, value]; argmax (4,) is where F = lower; boxes evaluated;
    converged: every box was closed within the tolerance."""

    value: float
    lower: float
    argmax: np.ndarray
    boxes: int
    converged: bool


def _check_constant(name: str, v: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (
            math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(v)


class _ConeField:
    """F(z) = min_i (r_i + L ||z - z_i||) over a KD-tree of the data points."""

    def __init__(self, z: np.ndarray, r: np.ndarray, lipschitz: float, k: int = 16):
        self.z, self.r, self.L = z, r, lipschitz
        self.tree = cKDTree(z)
        self.k = min(k, z.shape[0])
        self.r_min = float(r.min())

    def neighbours(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dist, idx = self.tree.query(c, k=self.k)
        return dist.reshape(len(c), self.k), idx.reshape(len(c), self.k)

    def value(self, c: np.ndarray, dist: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Exact F at points c (M, 4) given their k nearest neighbours."""
        m = (self.r[idx] + self.L * dist).min(axis=1)
        if self.L == 0 or self.k == self.z.shape[0]:
            return m if self.L > 0 else np.full(len(c), self.r_min)
        unsure = np.flatnonzero(m > self.r_min + self.L * dist[:, -1] + 1e-15)
        if unsure.size:
            radius = (m[unsure] - self.r_min) / self.L
            balls = self.tree.query_ball_point(c[unsure], radius)
            for j, members in zip(unsure, balls, strict=True):
                if members:
                    members = np.asarray(members)
                    dj = np.linalg.norm(self.z[members] - c[j], axis=1)
                    m[j] = min(m[j], float((self.r[members] + self.L * dj).min()))
        return m


def cone_field_value(z_query: np.ndarray, z_data: np.ndarray, residuals: np.ndarray,
                     lipschitz: float) -> np.ndarray:
    """F(z) = min_i (r_i + L ||z - z_i||) at query points (M, 4), exactly (KD-tree)."""
    field = _ConeField(np.asarray(z_data, float), np.asarray(residuals, float), float(lipschitz))
    zq = np.atleast_2d(np.asarray(z_query, float))
    dist, idx = field.neighbours(zq)
    return field.value(zq, dist, idx)


def _bisect_longest(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every box (rows of lo, hi) in two across the middle of its longest side."""
    if not lo.shape[0]:
        return lo, hi
    rows = np.arange(lo.shape[0])
    axis = np.argmax(hi - lo, axis=1)
    mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
    left_hi = hi.copy()
    left_hi[rows, axis] = mid
    right_lo = lo.copy()
    right_lo[rows, axis] = mid
    return np.concatenate([lo, right_lo]), np.concatenate([left_hi, hi])


def _spatial_order(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A permutation putting boxes in lexicographic order of their centres (KD-tree queries
    of nearby points in a row are several times faster)."""
    c = 0.5 * (lo + hi)
    return np.lexsort(c.T[::-1])


def branch_and_bound_max(box_bounds, domain: Box, initial_side: float = 1.0,
                         rel_tol: float = 0.02, abs_tol: float = 1e-3,
                         max_boxes: int = 10_000_000, batch: int = 50_000) -> SupResult:
    """Best-first branch and bound for the maximum of a function over the box ``domain``.

    ``box_bounds(lo, hi)`` takes boxes (M, n) and returns (upper (M,), value at the centre
    (M,)): a bound of the function on each box and a value it attains there. Each round
    bisects the ``batch`` open boxes with the largest upper bounds; boxes whose upper bound is
    within max(abs_tol, rel_tol * lower) of the best attained value are closed. The search
    ends when every box is closed (converged) or the next round would evaluate more than
    max_boxes boxes in total; value is then the largest upper bound of an open box (an
    anytime certified bound: it only decreases with more boxes).
    """
    if not (isinstance(max_boxes, int) and max_boxes >= 1):
        raise ValueError(f"max_boxes must be a positive integer, got {max_boxes!r}")
    lo, hi = domain.lo, domain.hi
    counts = np.maximum(1, np.ceil((hi - lo) / initial_side).astype(int))
    edges = [np.linspace(a, b, n + 1) for a, b, n in zip(lo, hi, counts, strict=True)]
    grids = np.meshgrid(*[np.arange(n) for n in counts], indexing="ij")
    cells = np.stack([g.ravel() for g in grids], axis=1)
    open_lo = np.stack([edges[j][cells[:, j]] for j in range(len(lo))], axis=1)
    open_hi = np.stack([edges[j][cells[:, j] + 1] for j in range(len(lo))], axis=1)
    open_ub, at_centre = box_bounds(open_lo, open_hi)
    j = int(np.argmax(at_centre))
    best_lower, argmax = float(at_centre[j]), 0.5 * (open_lo[j] + open_hi[j])
    evaluated, closed_upper = open_lo.shape[0], -math.inf
    while True:
        tol = max(abs_tol, rel_tol * abs(best_lower))
        done = open_ub <= best_lower + tol
        if done.any():
            closed_upper = max(closed_upper, float(open_ub[done].max()))
            keep = ~done
            open_lo, open_hi, open_ub = open_lo[keep], open_hi[keep], open_ub[keep]
        n_open = open_ub.shape[0]
        if n_open == 0 or evaluated + 2 * min(batch, n_open) > max_boxes:
            break
        if n_open > batch:
            pick = np.zeros(n_open, dtype=bool)
            pick[np.argpartition(-open_ub, batch - 1)[:batch]] = True
        else:
            pick = np.ones(n_open, dtype=bool)
        child_lo, child_hi = _bisect_longest(open_lo[pick], open_hi[pick])
        parent_ub = np.concatenate([open_ub[pick], open_ub[pick]])
        order = _spatial_order(child_lo, child_hi)
        child_lo, child_hi, parent_ub = child_lo[order], child_hi[order], parent_ub[order]
        child_ub, at_centre = box_bounds(child_lo, child_hi)
        j = int(np.argmax(at_centre))
        if at_centre[j] > best_lower:
            best_lower, argmax = float(at_centre[j]), 0.5 * (child_lo[j] + child_hi[j])
        evaluated += child_lo.shape[0]
        keep = ~pick
        open_lo = np.concatenate([open_lo[keep], child_lo])
        open_hi = np.concatenate([open_hi[keep], child_hi])
        open_ub = np.concatenate([open_ub[keep], np.minimum(child_ub, parent_ub)])
    converged = open_ub.shape[0] == 0
    value = max(best_lower, closed_upper, float(open_ub.max()) if not converged else -math.inf)
    return SupResult(value, best_lower, argmax, evaluated, converged)


def sup_cone_field(z_data: np.ndarray, residuals: np.ndarray, lipschitz: float,
                   domain: Box = LEARNING_DOMAIN, k: int = 8, **search) -> SupResult:
    """sup over the box ``domain`` of F (see the module docstring) by
    :func:`branch_and_bound_max`; value bounds sup F from above, lower is a value F attains.
    """
    field = _ConeField(z_data, residuals, lipschitz, k=k)
    return branch_and_bound_max(lambda lo, hi: _cone_box_bounds(field, lo, hi), domain,
                                **search)


def _cone_box_bounds(field: _ConeField, blo: np.ndarray, bhi: np.ndarray,
                     chunk: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """Upper bounds of F on each box (M,) and F at the box centres (M,)."""
    uppers = np.empty(blo.shape[0])
    centre = np.empty(blo.shape[0])
    L = field.L
    for s in range(0, blo.shape[0], chunk):
        lo_s, hi_s = blo[s:s + chunk], bhi[s:s + chunk]
        c = 0.5 * (lo_s + hi_s)
        half = 0.5 * (hi_s - lo_s)
        dist, idx = field.neighbours(c)
        fc = field.value(c, dist, idx)
        # the farthest point of the box from z_i: coordinatewise |z_i - c| + half side
        far = np.abs(field.z[idx] - c[:, None, :]) + half[:, None, :]
        cone = (field.r[idx] + L * np.sqrt((far * far).sum(axis=2))).min(axis=1)
        uppers[s:s + chunk] = np.minimum(fc + L * np.linalg.norm(half, axis=1), cone)
        centre[s:s + chunk] = fc
    return uppers, centre


def grid_covering_radius(z: np.ndarray, domain: Box = LEARNING_DOMAIN) -> float | None:
    """The covering radius of ``domain`` by points z (N, 4) if they form a complete
    rectangular grid spanning it (every combination of the unique coordinate values present,
    the extreme values on the domain's faces); None otherwise.

    Every z in a grid cell is within half the cell's diagonal of the nearest corner
    (coordinatewise the nearer end), so the radius is 0.5 sqrt(sum_j (largest gap_j)^2).
    """
    z = np.asarray(z, dtype=float)
    axes = [np.unique(z[:, j]) for j in range(z.shape[1])]
    if any(len(a) < 2 for a in axes):
        return None
    if not (np.allclose([a[0] for a in axes], domain.lo, rtol=0, atol=1e-12)
            and np.allclose([a[-1] for a in axes], domain.hi, rtol=0, atol=1e-12)):
        return None
    if math.prod(len(a) for a in axes) != len(np.unique(z, axis=0)):
        return None
    return 0.5 * math.sqrt(sum(float(np.diff(a).max()) ** 2 for a in axes))


def sup_norm_bound(model, lipschitz: float, domain: Box = LEARNING_DOMAIN,
                   **search) -> SupResult:
    """A certified bound on sup over the domain of ||d_hat||, N, by branch and bound:
    ||d_hat|| is L-Lipschitz, so on a box it is at most its value at the centre plus L times
    the half-diagonal (``model``: states (M, 6) -> (M, 2); phi = phidot = 0)."""
    lipschitz = _check_constant("lipschitz", lipschitz)

    def bounds(lo, hi):
        c = 0.5 * (lo + hi)
        x = np.zeros((len(c), 6))
        x[:, [0, 1, 3, 4]] = c
        f = np.linalg.norm(np.asarray(model(x)), axis=1)
        return f + lipschitz * np.linalg.norm(0.5 * (hi - lo), axis=1), f

    return branch_and_bound_max(bounds, domain, **search)


def uniform_error_bound(model, x_data: np.ndarray, labels: np.ndarray, *,
                        lipschitz_d: float, lipschitz_dhat: float | None = None,
                        label_error_bound: float = 0.0, domain: Box = LEARNING_DOMAIN,
                        bound_d: float | None = None, **search) -> UniformErrorBound:
    """The UEB of a learned model (callable on states (N, 6) -> (N, 2)) from its data.

    x_data (N, 6) states; labels (N, 2): the true d there, or estimates whose error is at
    most ``label_error_bound`` (the EEB; it is added to every residual). lipschitz_dhat
    defaults to ``model.lipschitz_bound()``. Data outside ``domain`` are not used (the
    Lipschitz constants hold on the convex domain). ``search`` goes to :func:`sup_cone_field`.
    With ``bound_d`` (b_d of Assumption 1, sup ||d|| <= b_d) the data-free bound
    ``trivial_bound`` = b_d + sup ||d_hat|| (:func:`sup_norm_bound`) is computed too: far from
    the data it is the smaller one (``tightest`` is the smaller of the two).
    """
    start = time.perf_counter()
    lipschitz_d = _check_constant("lipschitz_d", lipschitz_d)
    if lipschitz_dhat is None:
        lipschitz_dhat = model.lipschitz_bound()
    lipschitz_dhat = _check_constant("lipschitz_dhat", lipschitz_dhat)
    eeb = _check_constant("label_error_bound", label_error_bound)
    x_data = np.asarray(x_data, dtype=float)
    labels = np.asarray(labels, dtype=float)
    if x_data.ndim != 2 or x_data.shape[1] != 6 or labels.shape != (x_data.shape[0], 2):
        raise ValueError(
            f"x_data (N, 6) and labels (N, 2) expected, got {x_data.shape} and {labels.shape}")
    z = x_data[:, [0, 1, 3, 4]]
    inside = domain.contains(z)
    if not inside.any():
        raise ValueError("no data point lies in the domain: the bound is undefined")
    z, x_in, lab = z[inside], x_data[inside], labels[inside]
    r = np.linalg.norm(lab - np.asarray(model(x_in)), axis=1) + eeb
    assert z.shape[1] == INPUT_DIM
    L = lipschitz_d + lipschitz_dhat
    sup = sup_cone_field(z, r, L, domain, **search)
    value, method = sup.value, "branch-and-bound over boxes, KD-tree cone bounds"
    radius = grid_covering_radius(z, domain)
    grid_bound = None if radius is None else float(r.max()) + L * radius
    if grid_bound is not None and grid_bound < value:
        value, method = grid_bound, "complete grid: max residual + L * covering radius"
    trivial = sup_dhat = None
    if bound_d is not None:
        nb_search = {k: v for k, v in search.items() if k != "k"}
        sup_dhat = sup_norm_bound(model, lipschitz_dhat, domain, **nb_search).value
        trivial = _check_constant("bound_d", bound_d) + sup_dhat
    return UniformErrorBound(
        trivial_bound=trivial, sup_dhat_norm=sup_dhat,
        value=value, lower=sup.lower, method=method, branch_and_bound_value=sup.value,
        grid_bound=grid_bound, argmax=tuple(float(v) for v in sup.argmax),
        lipschitz_d=lipschitz_d, lipschitz_dhat=lipschitz_dhat,
        label_error_bound=eeb, max_residual=float(r.max()), n_data=int(inside.sum()),
        n_outside=int((~inside).sum()), boxes=sup.boxes, converged=sup.converged,
        seconds=time.perf_counter() - start)


__all__ = [
    "SupResult", "UniformErrorBound", "branch_and_bound_max", "cone_field_value",
    "grid_covering_radius",
    "sup_cone_field", "sup_norm_bound", "uniform_error_bound",
]
