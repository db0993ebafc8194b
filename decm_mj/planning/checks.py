"""Independent checks of a planned trajectory: dense clearance (via :mod:`decm_mj.geometry`,
not the planner's constraints), state and input bounds at a dense resampling, and the
dynamic-feasibility report (open-loop RK4 integration of the planning model under u*(t)).

The open-loop integration answers "is x*(t) what the planning model does under u*(t)?":
it starts at x*(0), applies the collocation quadratic u*(t) (evaluated at the RK4 stage
times) and integrates x' = f(x) + B (u + d_hat(x)) with a fixed step. The deviation from
x*(t) measures the collocation's discretization error; the planar quadrotor is open-loop
unstable (an attitude error tilts the thrust and grows into position error like t^2 or
faster), so the deviation profile over time is reported, not only its maximum.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from decm_mj.geometry import check_path, rectangle_circle_distance
from decm_mj.params import OBSTACLES, STATE_SET, VEHICLE, Box, Obstacle, QuadrotorParams, input_set
from decm_mj.planning.model import DisturbanceModel, ZeroModel, as_model
from decm_mj.planning.trajectory import Trajectory

#: Tolerance of the dense bound checks: states (m, rad, m/s, rad/s) and inputs (N). The
#: planner enforces the bounds at knots and midpoints; between them the cubic/quadratic may
#: bulge slightly past an active bound.
BOUND_TOLERANCE = 1e-3
#: Allowed shortfall of the dense clearance below the planner's margin, m.
CLEARANCE_TOLERANCE = 5e-3
#: The open-loop integration stops when a state component's magnitude reaches this.
DIVERGENCE_LIMIT = 1e6


@dataclass(frozen=True)
class FeasibilityReport:
    """What a user checks before trusting a plan (all from a dense resampling).

    Open loop (step ``integration_dt`` s, RK4 of the planning model under u*(t)):
    ``max_position_deviation_m`` (Euclidean, p_x/p_z), ``max_state_deviation`` (Euclidean
    over the 6 components, mixed units), ``max_component_deviation`` (6,) and the growth
    profile ``deviation_times_s`` / ``position_deviation_profile_m`` (max deviation up to
    each time), ``growth_ratio`` = deviation over the whole plan / over its first half;
    ``open_loop_diverged_at_s``: None, or the time the open-loop state blew up (the
    deviations then cover the time before it).
    Geometry (every ``dense_dt`` s): ``min_point_clearance_m`` from the centre to the
    nearest circle (``nearest_obstacle``), ``min_vehicle_clearance_m`` of the rotor-arm
    rectangle, ``clearance_margin_m`` demanded by the planner and ``clearance_ok``
    (point clearance >= margin - ``CLEARANCE_TOLERANCE``).
    Bounds: the largest excursion of the dense states beyond X (or the planner's shrunk
    X, see ``PlannerSettings.state_margin``) per component
    (``state_bound_excess`` (6,)) and of the inputs beyond U (``input_bound_excess_N``),
    ``bounds_ok`` within ``BOUND_TOLERANCE``; ``final_input_N`` and ``hold_input_N`` (the
    input that keeps the goal at rest under the planning model).
    """

    integration_dt: float
    max_position_deviation_m: float
    max_state_deviation: float
    max_component_deviation: tuple[float, ...]
    deviation_times_s: tuple[float, ...]
    position_deviation_profile_m: tuple[float, ...]
    growth_ratio: float
    open_loop_diverged_at_s: float | None
    dense_dt: float
    min_point_clearance_m: float
    nearest_obstacle: str
    min_vehicle_clearance_m: float
    clearance_margin_m: float
    clearance_ok: bool
    state_bound_excess: tuple[float, ...]
    input_bound_excess_N: float
    bounds_ok: bool
    final_input_N: tuple[float, ...]
    hold_input_N: tuple[float, ...]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> FeasibilityReport:
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**kw)


def _rk4_rollout(rhs, x0: np.ndarray, t: np.ndarray, u_stages: np.ndarray) -> np.ndarray:
    """States (n + 1, 6) of RK4 steps of x' = rhs(x, u) over the time grid t (n + 1,);
    u_stages (n, 3, 2) holds the input at the start, middle and end of each step."""
    n = u_stages.shape[0]
    out = np.full((n + 1, 6), np.nan)
    x = np.array(x0, dtype=float)
    out[0] = x
    steps = np.diff(t)
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n):
            dt = steps[i]
            u0, um, u1 = u_stages[i]
            k1 = rhs(x, u0)
            k2 = rhs(x + 0.5 * dt * k1, um)
            k3 = rhs(x + 0.5 * dt * k2, um)
            k4 = rhs(x + dt * k3, u1)
            x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if not np.all(np.abs(x) < DIVERGENCE_LIMIT):
                break  # diverged: the remaining states stay NaN
            out[i + 1] = x
    return out


def planning_rhs(model: DisturbanceModel | None = None,
                 params: QuadrotorParams | None = None):
    """Numpy ``rhs(x (6,), u (2,)) -> f(x) + B (u + d_hat(x))`` (6,) for one state: the
    planning model, written independently of the casadi transcription (for the checks)."""
    p = params or QuadrotorParams()
    m = as_model(model)
    zero = isinstance(m, ZeroModel)
    g, inv_m, arm_j = p.gravity, 1.0 / p.mass, p.arm / p.inertia

    def rhs(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        w = u if zero else u + np.asarray(m(x), dtype=float).reshape(2)
        phi, vx, vz, r = x[2], x[3], x[4], x[5]
        c, s = math.cos(phi), math.sin(phi)
        return np.array([vx * c - vz * s, vx * s + vz * c, r, vz * r - g * s,
                         -vx * r - g * c + (w[0] + w[1]) * inv_m, arm_j * (w[0] - w[1])])

    return rhs


def open_loop_rollout(traj: Trajectory, model: DisturbanceModel | None = None,
                      params: QuadrotorParams | None = None,
                      dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the planning model open loop under u*(t) from x*(0) with RK4.

    Each collocation segment is split into ceil(h / dt) equal steps, so no step straddles
    a knot (u*(t) is quadratic inside a segment but only continuous across knots; a step
    over a kink would make RK4 second-order there). Returns the times (n + 1,) s (steps
    <= dt) and the states (n + 1, 6).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"integration step must be positive, got {dt!r}")
    pieces = [traj.t[:1]]
    for a, b in zip(traj.t[:-1], traj.t[1:], strict=True):
        k = int(np.ceil((b - a) / dt - 1e-9))
        pieces.append(a + (b - a) * np.arange(1, k + 1) / k)
    t = np.concatenate(pieces)
    t[-1] = traj.t[-1]
    stage_t = np.stack([t[:-1], 0.5 * (t[:-1] + t[1:]), t[1:]], axis=1)
    # sample each stage inside its own segment (the end of a step lies on the knot)
    seg = np.clip(np.searchsorted(traj.t, stage_t[:, 0], side="right") - 1, 0,
                  traj.n_segments - 1)
    stage_t = np.minimum(stage_t, traj.t[seg + 1][:, None])
    _, u = traj.sample(stage_t.ravel())
    n = stage_t.shape[0]
    return t, _rk4_rollout(planning_rhs(model, params), traj.x[0], t, u.reshape(n, 3, 2))


def _excess(values: np.ndarray, box: Box) -> np.ndarray:
    """Largest excursion beyond the box per component (>= 0), (n_components,)."""
    over = np.maximum(values - box.hi, 0.0)
    under = np.maximum(box.lo - values, 0.0)
    return np.max(np.maximum(over, under), axis=0)


def check_plan(traj: Trajectory, margin: float, model: DisturbanceModel | None = None,
               params: QuadrotorParams | None = None,
               obstacles: Sequence[Obstacle] = OBSTACLES, *, dense_dt: float = 1e-3,
               integration_dt: float = 1e-3, input_box: Box | None = None,
               hold_input: np.ndarray | None = None,
               state_box: Box | None = None) -> FeasibilityReport:
    """The :class:`FeasibilityReport` of a plan made with ``margin`` (m) and ``model``.

    ``state_box`` defaults to X (the planner passes X shrunk by its state margin);
    ``input_box`` defaults to U; ``hold_input`` (2,) is recorded as given (the planner
    passes hover - d_hat(goal)).
    """
    p = params or QuadrotorParams()
    t_ol, x_ol = open_loop_rollout(traj, model, p, integration_dt)
    finite = np.all(np.isfinite(x_ol), axis=1)
    diverged_at = None if finite.all() else float(t_ol[np.argmin(finite)])
    t_ol, x_ol = t_ol[finite], x_ol[finite]  # the finite part is a prefix
    x_ref, _ = traj.sample(t_ol)
    err = x_ol - x_ref
    pos = np.linalg.norm(err[:, :2], axis=1)
    full = np.linalg.norm(err, axis=1)
    running = np.maximum.accumulate(pos)
    marks = np.unique(np.append(np.arange(1.0, np.floor(traj.duration) + 1.0), traj.duration))
    idx = np.minimum(np.searchsorted(t_ol - traj.t0, marks - 1e-9), len(t_ol) - 1)
    half = running[min(np.searchsorted(t_ol - traj.t0, 0.5 * traj.duration), len(t_ol) - 1)]

    _, xd, ud = traj.dense(dense_dt)
    clear = check_path(xd[:, :2], obstacles)
    vehicle = min(float(np.min(rectangle_circle_distance(
        xd[:, :3], VEHICLE.half_length, VEHICLE.half_height, o.center, o.radius)))
        for o in obstacles)
    state_excess = _excess(xd, state_box or STATE_SET)
    input_excess = float(np.max(_excess(ud, input_box or input_set(p))))
    hold = np.full(2, np.nan) if hold_input is None else np.asarray(hold_input, float)
    return FeasibilityReport(
        integration_dt=float(t_ol[1] - t_ol[0]),
        max_position_deviation_m=float(pos.max()),
        max_state_deviation=float(full.max()),
        max_component_deviation=tuple(float(v) for v in np.abs(err).max(axis=0)),
        deviation_times_s=tuple(float(v) for v in marks),
        position_deviation_profile_m=tuple(float(v) for v in running[idx]),
        growth_ratio=(float(running[-1] / half) if half > 0
                      else 1.0 if running[-1] == 0 else float("inf")),
        open_loop_diverged_at_s=diverged_at,
        dense_dt=float(dense_dt),
        min_point_clearance_m=clear.min_clearance,
        nearest_obstacle=clear.nearest_obstacle,
        min_vehicle_clearance_m=vehicle,
        clearance_margin_m=float(margin),
        clearance_ok=bool(clear.min_clearance >= margin - CLEARANCE_TOLERANCE),
        state_bound_excess=tuple(float(v) for v in state_excess),
        input_bound_excess_N=input_excess,
        bounds_ok=bool(state_excess.max() <= BOUND_TOLERANCE
                       and input_excess <= BOUND_TOLERANCE),
        final_input_N=tuple(float(v) for v in traj.u[-1]),
        hold_input_N=tuple(float(v) for v in hold),
    )


__all__ = ["BOUND_TOLERANCE", "CLEARANCE_TOLERANCE", "FeasibilityReport", "check_plan",
           "open_loop_rollout", "planning_rhs"]
