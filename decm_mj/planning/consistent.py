"""A plan turned into a reference that is a trajectory of the controller's model.

The planner's Hermite-Simpson plan satisfies the planning dynamics
F_l(x, u) = f(x) + B (u + d_hat(x)) only at its knots and segment midpoints; between them,
and most in the plan's last second where it brakes, the interpolant's derivative has an
*unmatched* defect (:func:`decm_mj.dynamics.defect.unmatched_defect`) that no input can
follow. Theorem 1 assumes a reference that is a trajectory of F_l, so the flown reference is
made one, once per plan, by *closed-loop re-integration* (the trajectory projection of
optimal control): integrate the model itself, steered along the plan by the hover LQR gain K
(:func:`decm_mj.controllers.hover.hover_lqr_gain`),

    x' = f(x) + B (u_c(t) + d_hat(x)),    u_c(t) = u_plan(t) + K (x_plan(t) - x(t)),

from the plan's start, and take (x(t), u_c(t)) as the reference. It is a solution of the
model's ODE by construction, whatever the plan's defect; the feedback keeps it within about
a millimetre of the plan (measured: docs/planner.md). After the arrival time T_a the tracking
target is the goal at rest with the equilibrium input u_eq = hover - d_hat(goal) (the
planning model's), and the integration continues until the state has settled on the goal
(to ``settle_tol``); after that the reference is the held goal (x_goal, u_eq), itself an
equilibrium of the model.

Accuracy. The samples lie on a grid that subdivides every plan segment uniformly, at most
``sample_dt`` apart (the plan's input is a quadratic per segment, so the forcing is smooth
between samples), with ``rk4_substeps`` classical RK4 steps per sample interval; the state
derivative stored at a sample is the model's exact F_l(x, u_c) there. The interpolant
(cubic Hermite in x, linear in u: :class:`decm_mj.planning.reference.SampledReference`) then
differs from a trajectory by interpolation error only: its unmatched defect, measured at the
interval midpoints and quarter points at build time, is kept in :attr:`ConsistentReference.info`.

The input set U. The feedback can push u_c out of U where the plan rides a bound (task 1's
plan brakes to u* = 0 N at its end). ``input_limit="saturate"`` (the default) clips u_c to U
inside the integration: the reference stays an exact trajectory of the model with an input
in U, and the clipped samples and the largest excess are counted in ``info`` (and in the
flight's summary). ``input_limit="error"`` raises a ValueError naming the time and value.

Cached beside the plan (:func:`consistent_reference`): the file
``consistent-<key[:16]>.npz`` (+ ``.json`` with the info) in the plan cache's write
directory, keyed by the trajectory's arrays, the learned model's fingerprint, every setting
of :class:`ConsistencySettings`, :data:`CONSISTENT_VERSION` and the plant parameters.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from decm_mj.controllers.hover import DEFAULT_Q, DEFAULT_R, hover_lqr_gain
from decm_mj.dynamics.defect import model_derivative, unmatched_projector
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.fileio import atomic_savez
from decm_mj.learning.export import ExportedMLP
from decm_mj.params import INPUT_DIM, STATE_DIM, QuadrotorParams, input_set
from decm_mj.planning import REFERENCE_KINDS
from decm_mj.planning.consistent_kernel import closed_loop_kernel
from decm_mj.planning.reference import SampledReference

#: Bumped when the construction changes: part of the cache key.
CONSISTENT_VERSION = 1
METHODS = ("closed-loop-lqr",)
INPUT_LIMITS = ("saturate", "error")
_FORMAT = "decm-mj.consistent-reference.v1"
_ARRAYS = ("plan_t", "plan_x", "plan_u", "plan_xdot", "plan_udot", "hold_t", "hold_x",
           "hold_u", "hold_xdot", "hold_udot", "x_goal", "u_eq")


@dataclass(frozen=True)
class ConsistencySettings:
    """How the consistent reference is made (every field is part of the cache key).

    method: ``closed-loop-lqr`` (the module docstring); q (6,), r (2,): the weights of the
    hover LQR gain K; sample_dt: the largest spacing of the samples, s (each plan segment is
    cut into equal intervals no longer than this); rk4_substeps: RK4 steps per sample
    interval; settle_tol: the integration past the arrival time runs, in whole seconds, until
    every component of x - x_goal is within this (state units), then the goal is held;
    max_extension_s: ValueError if it has not settled by then, s; input_limit: ``saturate``
    or ``error`` (U, see the module docstring); input_tol: how far outside U (N) an input may
    be before it counts (the planner's own bound relaxation is 1e-8).
    """

    method: str = METHODS[0]
    q: tuple[float, ...] = DEFAULT_Q
    r: tuple[float, ...] = DEFAULT_R
    sample_dt: float = 1e-3
    rk4_substeps: int = 4
    settle_tol: float = 1e-9
    max_extension_s: float = 60.0
    input_limit: str = INPUT_LIMITS[0]
    input_tol: float = 1e-8

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown consistency method {self.method!r}; valid: "
                             f"{', '.join(METHODS)}")
        if self.input_limit not in INPUT_LIMITS:
            raise ValueError(f"unknown input_limit {self.input_limit!r}; valid: "
                             f"{', '.join(INPUT_LIMITS)}")
        object.__setattr__(self, "q", tuple(float(v) for v in self.q))
        object.__setattr__(self, "r", tuple(float(v) for v in self.r))
        for name in ("sample_dt", "settle_tol", "max_extension_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (isinstance(self.input_tol, (int, float)) and math.isfinite(self.input_tol)
                and self.input_tol >= 0):
            raise ValueError(f"input_tol must be >= 0 N, got {self.input_tol!r}")
        if (isinstance(self.rk4_substeps, bool) or not isinstance(self.rk4_substeps, int)
                or self.rk4_substeps < 1):
            raise ValueError(f"rk4_substeps must be a positive integer, got "
                             f"{self.rk4_substeps!r}")

    @property
    def rk4_step_max(self) -> float:
        """The largest RK4 step, s."""
        return self.sample_dt / self.rk4_substeps

    def gain(self, params: QuadrotorParams | None = None) -> np.ndarray:
        """K (2, 6) of the hover LQR with these weights."""
        return hover_lqr_gain(params, self.q, self.r)


def sample_grid(knots: np.ndarray, sample_dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (S,) and the knot interval of each sample interval (S - 1,) int: every
    interval [t_k, t_k+1] of ``knots`` (K,) cut into the fewest equal parts no longer than
    sample_dt (s); the knots themselves are samples."""
    knots = np.asarray(knots, dtype=float)
    parts, segments = [knots[:1]], []
    for k, (a, b) in enumerate(itertools.pairwise(knots)):
        n = max(1, math.ceil((b - a) / sample_dt - 1e-9))
        inner = a + (b - a) * np.arange(1, n + 1) / n
        inner[-1] = b
        parts.append(inner)
        segments.append(np.full(n, k, dtype=np.int64))
    return np.concatenate(parts), np.concatenate(segments)


def _plan_input_slope(trajectory, segment: np.ndarray, t: np.ndarray) -> np.ndarray:
    """d/dt of the plan's quadratic input of knot interval ``segment`` (M,) at times t (M,),
    (M, 2) N/s (one-sided at the knots: the given interval's polynomial)."""
    a, b = trajectory.t[segment], trajectory.t[segment + 1]
    h = b - a
    tau = (t - a) / h
    l0, lm, l1 = (4 * tau - 3) / h, (-8 * tau + 4) / h, (4 * tau - 1) / h
    return (l0[:, None] * trajectory.u[segment] + lm[:, None] * trajectory.u_mid[segment]
            + l1[:, None] * trajectory.u[segment + 1])


def _input_slope(u_plan_dot, xp_dot, xdot, u_free, K, U) -> np.ndarray:
    """u_c' = u_p' + K (x_p' - x') (M, 2), zero in a component clipped to U (``u_free``, the
    unclipped input (M, 2), outside U)."""
    slope = u_plan_dot + (xp_dot - xdot) @ K.T
    return np.where((u_free < U.lo) | (u_free > U.hi), 0.0, slope)


def _stage_times(t_samples: np.ndarray, substeps: int) -> np.ndarray:
    """The RK4 stage times (2 (S - 1) substeps + 1,): step ends and midpoints in order."""
    a, b = t_samples[:-1], t_samples[1:]
    frac = np.arange(2 * substeps) / (2 * substeps)
    inner = a[:, None] + (b - a)[:, None] * frac[None, :]
    return np.append(inner.ravel(), t_samples[-1])


def _mlp(learned_model) -> ExportedMLP:
    if learned_model is None:
        return ExportedMLP.zero()
    if not hasattr(learned_model, "numba_params"):
        raise ValueError(
            f"a consistent reference needs the learned model as an exported MLP (with "
            f"numba_params, decm_mj.load_learned_model), got {type(learned_model).__name__}")
    return learned_model


def _write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file of its own (two processes that
    build the same reference at once each rename a complete file into place)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".json.tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# ------------------------------------------------------------------------ the reference
class ConsistentReference:
    """A reference that is a trajectory of the model F_l; satisfies
    :class:`decm_mj.types.Reference` with ``sample_xdot``.

    Two sampled parts: ``plan_part`` on [t0, T_a] (the re-integrated plan) and
    ``hold_part`` on [T_a, t_end] (settling on the goal); at T_a the state is continuous and
    the input may jump (the end of the plan's input to the equilibrium's); beyond ``t_end``
    the goal x_goal (6,) with u_eq (2,) N. ``t_final`` is the plan's arrival time T_a (a
    flight's default duration); ``info`` the build's measurements (see
    :func:`make_consistent_reference`); ``key`` its cache key ("" if not cached).
    """

    def __init__(self, plan_part: SampledReference, hold_part: SampledReference,
                 x_goal: np.ndarray, u_eq: np.ndarray, info: dict | None = None,
                 key: str = "") -> None:
        if abs(hold_part.t0 - plan_part.t_final) > 1e-12 * max(1.0, plan_part.t_final):
            raise ValueError(f"the hold part starts at {hold_part.t0!r} s, not at the plan "
                             f"part's end {plan_part.t_final!r} s")
        self.plan_part, self.hold_part = plan_part, hold_part
        self.x_goal = np.array(x_goal, dtype=float).reshape(STATE_DIM)
        self.u_eq = np.array(u_eq, dtype=float).reshape(INPUT_DIM)
        self.t0 = float(plan_part.t0)
        self.t_final = float(plan_part.t_final)
        self.t_end = float(hold_part.t_final)
        self.info = dict(info or {})
        self.key = key

    def __repr__(self) -> str:
        return (f"ConsistentReference([{self.t0:g}, {self.t_final:g}] s, settled on the goal "
                f"at {self.t_end:g} s)")

    def _parts(self, t: np.ndarray):
        return t <= self.t_final, (t > self.t_final) & (t <= self.t_end), t > self.t_end

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """States (N, 6) and inputs (N, 2) N at times t (N,) s (a scalar gives (6,), (2,))."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1:
            raise ValueError(f"sample times must have shape (N,), got {np.shape(t)}")
        x = np.empty((tt.size, STATE_DIM))
        u = np.empty((tt.size, INPUT_DIM))
        first, second, after = self._parts(tt)
        if first.any():
            x[first], u[first] = self.plan_part.sample(tt[first])
        if second.any():
            x[second], u[second] = self.hold_part.sample(tt[second])
        x[after], u[after] = self.x_goal, self.u_eq
        return (x[0], u[0]) if scalar else (x, u)

    def sample_xdot(self, t) -> np.ndarray:
        """The reference's own time derivative (N, 6) (zero before t0 and after t_end)."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        xd = np.zeros((tt.size, STATE_DIM))
        first, second, _ = self._parts(tt)
        if first.any():
            xd[first] = self.plan_part.sample_xdot(tt[first])
        if second.any():
            xd[second] = self.hold_part.sample_xdot(tt[second])
        return xd[0] if scalar else xd

    def sample_one(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(x*(t) (6,), u*(t) (2,)) at one time (the control loops' fast path)."""
        if t <= self.t_final:
            return self.plan_part.sample_one(t)
        if t <= self.t_end:
            return self.hold_part.sample_one(t)
        return self.x_goal.copy(), self.u_eq.copy()

    def arrays(self) -> dict[str, np.ndarray]:
        p, h = self.plan_part, self.hold_part
        return {"plan_t": p.t, "plan_x": p.x, "plan_u": p.u, "plan_xdot": p.xdot,
                "plan_udot": p.udot, "hold_t": h.t, "hold_x": h.x, "hold_u": h.u,
                "hold_xdot": h.xdot, "hold_udot": h.udot, "x_goal": self.x_goal,
                "u_eq": self.u_eq}

    def sample_times(self) -> np.ndarray:
        """Every sample time of both parts (S,), s (T_a once)."""
        return np.concatenate([self.plan_part.t, self.hold_part.t[1:]])

    # ------------------------------------------------------------------------------ io
    def save(self, path: str | os.PathLike, settings_json: str = "") -> Path:
        """Write the samples, the info and the key to ``path`` (.npz) and ``.json``."""
        path = Path(path)
        info = json.dumps(self.info, indent=1, sort_keys=True)
        atomic_savez(path, format=np.array(_FORMAT), key=np.array(self.key),
                     info=np.array(info), settings=np.array(settings_json), **self.arrays())
        _write_text_atomic(path.with_suffix(".json"), json.dumps(
            {"key": self.key, "info": self.info, "settings": json.loads(settings_json or "{}")},
            indent=1, sort_keys=True) + "\n")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> ConsistentReference:
        """Read a file written by :meth:`save` (ValueError naming a wrong format)."""
        with np.load(path, allow_pickle=False) as z:
            fmt = str(z["format"]) if "format" in z.files else None
            if fmt != _FORMAT:
                raise ValueError(f"{path}: not a consistent-reference file (format {fmt!r}, "
                                 f"expected {_FORMAT!r})")
            a = {name: z[name] for name in _ARRAYS}
            info, key = json.loads(str(z["info"])), str(z["key"])
        return cls(SampledReference(a["plan_t"], a["plan_x"], a["plan_u"], a["plan_xdot"],
                                    udot=a["plan_udot"]),
                   SampledReference(a["hold_t"], a["hold_x"], a["hold_u"], a["hold_xdot"],
                                    udot=a["hold_udot"]),
                   a["x_goal"], a["u_eq"], info, key)


# ----------------------------------------------------------------------------- building
def _integrate(x0, t_samples, target, settings, K, model, U, mlp_params):
    """Run the kernel over t_samples; target is (xp, up) at the stage times or constant."""
    xp, up = target
    x = np.empty((t_samples.size, STATE_DIM))
    u = np.empty((t_samples.size, INPUT_DIM))
    excess = np.empty(t_samples.size)
    act, table, params = mlp_params
    closed_loop_kernel(np.ascontiguousarray(x0, dtype=float), t_samples,
                       settings.rk4_substeps, np.ascontiguousarray(xp, dtype=float),
                       np.ascontiguousarray(up, dtype=float), K, model.B_const.copy(),
                       float(model.params.gravity), U.lo, U.hi,
                       settings.input_limit == "saturate", act, table, params, x, u, excess)
    return x, u, excess


def _check_inputs(excess: np.ndarray, t: np.ndarray, settings: ConsistencySettings) -> int:
    """The number of sample intervals whose input left U (beyond input_tol); ValueError for
    ``input_limit="error"``."""
    bad = excess > settings.input_tol
    if bad.any() and settings.input_limit == "error":
        i = int(np.argmax(bad))
        raise ValueError(
            f"the consistent reference's input leaves U by {excess[i]:.3g} N near t = "
            f"{t[i]:.4f} s (input_limit 'error'; 'saturate' clips it inside the integration)")
    return int(bad.sum())


def _midpoint_defect(ref: SampledReference, learned_model, params) -> dict:
    """The largest defect of a sampled part (all rows, and unmatched, with its time) at the
    midpoints and quarter points of its intervals (where the interpolation error is
    largest)."""
    t = ref.t
    q = np.concatenate([t[:-1] + f * np.diff(t) for f in (0.25, 0.5, 0.75)])
    x, u = ref.sample(q)
    e = ref.sample_xdot(q) - model_derivative(x, u, learned_model, params)
    unmatched = np.max(np.abs(e @ unmatched_projector(params).T), axis=1)
    i = int(np.argmax(unmatched))
    return {"all": float(np.max(np.abs(e))), "unmatched": float(unmatched[i]),
            "time": float(q[i])}


def make_consistent_reference(trajectory, learned_model: Callable | None = None,
                              settings: ConsistencySettings | None = None,
                              params: QuadrotorParams | None = None) -> ConsistentReference:
    """The consistent reference of ``trajectory`` (a :class:`decm_mj.planning.trajectory.
    Trajectory` or anything with t (K,) knots, x (K, 6) and ``sample``) under the model
    F_l with ``learned_model`` (an :class:`decm_mj.learning.export.ExportedMLP`, the
    controller's; None: no learning). See the module docstring.

    ``info`` records: the largest position (m) and input (N) difference from the plan on
    [t0, T_a], the input's range, the clipped sample intervals and the largest excess over U
    (N), the extension past T_a (s) and the settling residual, the largest unmatched defect
    of the interpolant at its intervals' midpoints and quarter points, the number of samples
    and the build's wall time (s).
    """
    s = settings or ConsistencySettings()
    tic = time.perf_counter()
    model = PlanarQuadrotor(params)
    K = np.ascontiguousarray(s.gain(model.params))
    U = input_set(model.params)
    mlp = _mlp(learned_model)
    mlp_params = mlp.numba_params
    lm = None if learned_model is None else learned_model

    t_plan, segment = sample_grid(trajectory.t, s.sample_dt)
    stages = _stage_times(t_plan, s.rk4_substeps)
    xp, up = trajectory.sample(stages)
    x_start = np.asarray(trajectory.sample(t_plan[:1])[0][0], dtype=float)
    x1, u1, ex1 = _integrate(x_start, t_plan, (xp, up), s, K, model, U, mlp_params)
    clipped = _check_inputs(ex1, t_plan, s)

    x_goal = np.asarray(trajectory.x[-1], dtype=float)
    d_goal = np.zeros(INPUT_DIM) if lm is None else np.asarray(lm(x_goal[None])[0], float)
    u_eq = model.hover_input() - d_goal
    if not np.all(U.contains(u_eq[None], s.input_tol)):
        raise ValueError(f"the equilibrium input at the goal {u_eq} N is outside U "
                         f"(tolerance {s.input_tol} N)")
    # past T_a: settle on the goal, whole seconds at a time
    t_a = float(t_plan[-1])
    n_per_s = max(1, math.ceil(1.0 / s.sample_dt - 1e-9))
    hold_x, hold_u, hold_t, hold_ex = [x1[-1:]], [], [np.array([t_a])], []
    x_now, seconds = x1[-1], 0
    target = (x_goal[None], u_eq[None])
    while True:
        if seconds >= s.max_extension_s:
            raise ValueError(
                f"the consistent reference did not settle on the goal within "
                f"{s.max_extension_s:g} s after the arrival time (residual "
                f"{np.max(np.abs(x_now - x_goal)):.3g}, settle_tol {s.settle_tol:g})")
        t_chunk = t_a + (seconds * n_per_s + np.arange(n_per_s + 1)) / n_per_s
        xc, uc, exc = _integrate(x_now, t_chunk, target, s, K, model, U, mlp_params)
        hold_u.append(uc[:-1])
        hold_ex.append(exc[:-1])
        hold_x.append(xc[1:])
        hold_t.append(t_chunk[1:])
        x_now, seconds = xc[-1], seconds + 1
        if np.max(np.abs(x_now - x_goal)) <= s.settle_tol:
            hold_u.append(uc[-1:])
            hold_ex.append(exc[-1:])
            break
    x2, u2, t2 = np.concatenate(hold_x), np.concatenate(hold_u), np.concatenate(hold_t)
    ex2 = np.concatenate(hold_ex)
    clipped += _check_inputs(ex2, t2, s)
    # the states' derivatives are the model's; the inputs' the feedback law's, one-sided at
    # the plan's knots (its input is a quadratic per knot interval)
    d1 = None if lm is None else lm(x1)
    d2 = None if lm is None else lm(x2)
    xdot1, xdot2 = model.xdot(x1, u1, d1), model.xdot(x2, u2, d2)
    xs_plan, us_plan = trajectory.sample(t_plan)
    free1 = us_plan + (xs_plan - x1) @ K.T
    xp_dot = trajectory.sample_xdot(t_plan)
    ends = [_input_slope(_plan_input_slope(trajectory, segment, t_plan[rows]), xp_dot[rows],
                         xdot1[rows], free1[rows], K, U)
            for rows in (np.arange(t_plan.size - 1), np.arange(1, t_plan.size))]
    udot1 = np.stack(ends, axis=1)
    free2 = u_eq + (x_goal - x2) @ K.T
    udot2 = _input_slope(np.zeros_like(u2), np.zeros_like(x2), xdot2, free2, K, U)
    plan_part = SampledReference(t_plan, x1, u1, xdot=xdot1, udot=udot1)
    hold_part = SampledReference(t2, x2, u2, xdot=xdot2, udot=udot2)

    xs_plan, us_plan = trajectory.sample(t_plan)
    d_plan = _midpoint_defect(plan_part, lm, params)
    d_hold = _midpoint_defect(hold_part, lm, params)
    worst = d_plan if d_plan["unmatched"] >= d_hold["unmatched"] else d_hold
    allu = np.concatenate([u1, u2])
    info = {
        "method": s.method,
        "position_shift_max_m": float(np.max(np.hypot(*(x1[:, :2] - xs_plan[:, :2]).T))),
        "input_shift_max_N": float(np.max(np.abs(u1 - us_plan))),
        "input_min_N": float(allu.min()), "input_max_N": float(allu.max()),
        "input_clipped_intervals": clipped,
        "input_excess_max_N": float(max(ex1.max(), ex2.max())),
        "extension_s": float(t2[-1] - t_a),
        "settle_residual": float(np.max(np.abs(x2[-1] - x_goal))),
        "unmatched_defect_max": worst["unmatched"],
        "unmatched_defect_max_time_s": worst["time"],
        "defect_max": max(d_plan["all"], d_hold["all"]),
        "samples": int(t_plan.size + t2.size - 1),
        "build_time_s": time.perf_counter() - tic,
    }
    return ConsistentReference(plan_part, hold_part, x_goal, u_eq, info)


# -------------------------------------------------------------------------------- cache
def reference_key(trajectory, learned_model=None, settings: ConsistencySettings | None = None,
                  params: QuadrotorParams | None = None) -> str:
    """SHA-256 hex digest of everything the consistent reference depends on: the
    trajectory's arrays, the learned model's fingerprint, the settings, the version and the
    plant parameters."""
    s = settings or ConsistencySettings()
    h = hashlib.sha256()
    payload = {"version": CONSISTENT_VERSION, "format": _FORMAT, "settings": asdict(s),
               "model": "zero" if learned_model is None else learned_model.fingerprint(),
               "params": asdict(params or QuadrotorParams())}
    h.update(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode())
    arrays = (trajectory.arrays() if hasattr(trajectory, "arrays")
              else {"t": trajectory.t, "x": trajectory.x})
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name], dtype=float)
        h.update(f"{name}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def reference_file_name(key: str) -> str:
    return f"consistent-{key[:16]}.npz"


def find_reference(key: str, read_dirs) -> Path | None:
    """The file of ``key`` (full key checked) in ``read_dirs``, or None."""
    for d in read_dirs:
        path = Path(d) / reference_file_name(key)
        if path.is_file():
            with np.load(path, allow_pickle=False) as z:
                if "key" in z.files and str(z["key"]) == key:
                    return path
    return None


def consistent_reference(trajectory, learned_model=None,
                         settings: ConsistencySettings | None = None,
                         params: QuadrotorParams | None = None, *, cache=None
                         ) -> tuple[ConsistentReference, bool]:
    """The consistent reference of ``trajectory`` from the plan cache (``cache``: a
    :class:`decm_mj.planning.cache.PlanCache`, default the default one), built and stored
    on a miss. Returns (reference, hit)."""
    from decm_mj.planning.cache import default_cache

    s = settings or ConsistencySettings()
    store = cache or default_cache()
    key = reference_key(trajectory, learned_model, s, params)
    path = find_reference(key, store.read_dirs)
    if path is not None:
        return ConsistentReference.load(path), True
    ref = make_consistent_reference(trajectory, learned_model, s, params)
    ref.key = key
    ref.save(Path(store.write_dir) / reference_file_name(key),
             json.dumps(asdict(s), sort_keys=True))
    return ref, False


def flight_reference(trajectory, kind: str = REFERENCE_KINDS[0], learned_model=None, *,
                     cache=None):
    """The reference a flight tracks for its plan: ``consistent`` (the default,
    :func:`consistent_reference`) or ``plan`` (the collocation interpolant held at the goal
    with the equilibrium input, :func:`decm_mj.planning.reference.held_at_goal`).
    ValueError naming an unknown kind."""
    if kind == "plan":
        from decm_mj.planning.reference import held_at_goal

        return held_at_goal(trajectory, learned_model)
    if kind != "consistent":
        raise ValueError(f"unknown reference {kind!r}; valid: {', '.join(REFERENCE_KINDS)}")
    return consistent_reference(trajectory, learned_model, cache=cache)[0]


__all__ = ["CONSISTENT_VERSION", "INPUT_LIMITS", "METHODS", "REFERENCE_KINDS",
           "ConsistencySettings", "ConsistentReference", "consistent_reference",
           "find_reference", "flight_reference", "make_consistent_reference",
           "reference_file_name", "reference_key", "sample_grid"]
