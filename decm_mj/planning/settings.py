"""The planner's settings (:class:`PlannerSettings`): clearance margins, input tightening and
the state margin.

Clearance margins (``resolve_margin``): ``"paper"`` = 0.2 m (params.PAPER_MARGIN, the
authors' point-vehicle margin); ``"body"`` (default) = the vehicle's circumradius
(0.2518 m, covers the rotor-arm rectangle at any attitude) plus a tracking tube of
``TRACKING_TUBE`` = 0.15 m, i.e. 0.4018 m; or a number of metres.
The tube: the obstacle constraint is on the planned centre; the executed vehicle deviates
from it by the tracking error. 0.15 m is a chosen value (not derived from a bound): it is
30 times the 5 mm a DE-CCM prototype tracked to at 0.2 ms control, leaves room for the
baselines and the delay study (deviations of order 0.1 m in the paper's figures), and
still leaves gaps of 1.8 m (obstacles 1-2) and 1.55 m (1-3, 2-3) between the enlarged
circles, so every task keeps its route. With the ``paper`` margin a rotor arm of the
task1/task2 plans overlaps obstacle 2 (obstacle 1 for task2) by about 1 cm even under
perfect tracking (rectangle clearance -9.7 mm).

Input tightening (``InputTightening``): ``none`` (default, the authors' final setup),
``margin`` (U shrunk by a fixed amount per rotor, e.g. the authors' optional 1 N), and
``paper`` (U minus D minus the feedback budget, eq:u-traj-condition-for-feasibility and
eq:ustar-bardeltauL-condition): with b_d = 3.54 N that set is [3.536, 3.616] N per rotor
and excludes the hover thrust 2.384 N that holds the goal at rest, so the planner reports
it infeasible (the theorem's preconditions cannot hold in this example).

State margin (``PlannerSettings.state_margin``, :func:`state_box`): the plan is kept inside X
shrunk by a share F of each interval of phi, v_x, v_z and phidot (0 = X, the paper's plans).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from decm_mj.params import PAPER_MARGIN, STATE_SET, VEHICLE, Box, DisturbanceBounds

#: Tracking tube added to the vehicle's extent by the default ``body`` margin, m.
TRACKING_TUBE = 0.15
#: The default clearance margin beyond each obstacle radius, m (circumradius + tube).
BODY_MARGIN = VEHICLE.circumradius + TRACKING_TUBE

#: The coordinates of x (phi, v_x, v_z, phidot) whose interval the state margin shrinks.
STATE_MARGIN_COORDINATES = (2, 3, 4, 5)


class InfeasibleSettingsError(ValueError):
    """The requested problem cannot have a solution (empty input set, horizon too short)."""


def resolve_margin(spec: str | float) -> float:
    """Clearance margin in metres from ``"body"``, ``"paper"`` or a number (string or float).

    ValueError naming the value for anything else, negative or non-finite margins.
    """
    if isinstance(spec, str):
        key = spec.strip().lower()
        if key == "body":
            return BODY_MARGIN
        if key == "paper":
            return PAPER_MARGIN
        try:
            value = float(key)
        except ValueError:
            raise ValueError(
                f"margin must be body, paper or a distance in metres >= 0, got {spec!r}"
            ) from None
    else:
        value = float(spec)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"margin must be a finite number of metres >= 0, got {value!r}")
    return value


def _check_state_margin(value) -> float:
    """The state margin as a float; ValueError unless a number with 0 <= value < 0.5."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and 0.0 <= value < 0.5):
        raise ValueError(f"state margin must be a share of each interval of phi, v_x, v_z, "
                         f"phidot with 0 <= F < 0.5, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class InputTightening:
    """How the planner shrinks U (N per rotor).

    kind: ``"none"``; ``"margin"`` (U shrunk by ``margin`` on each side); ``"paper"``
    (U minus D minus the feedback budget: shrunk by ``disturbance_bound`` (b_d, N) plus
    ``feedback_budget`` (delta_u^L, N); the box erosion by a Euclidean ball of radius r
    shrinks each side by r).
    """

    kind: str = "none"
    margin: float = 0.0
    feedback_budget: float = 0.0
    disturbance_bound: float = DisturbanceBounds().bound

    def __post_init__(self) -> None:
        if self.kind not in ("none", "margin", "paper"):
            raise ValueError(
                f"input tightening must be 'none', 'margin' or 'paper', got {self.kind!r}")
        for name in ("margin", "feedback_budget", "disturbance_bound"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"input tightening {name} must be finite and >= 0, got {v!r}")

    @property
    def shrink(self) -> float:
        """Amount removed from each side of U, N."""
        if self.kind == "margin":
            return self.margin
        if self.kind == "paper":
            return self.disturbance_bound + self.feedback_budget
        return 0.0

    def apply(self, box: Box) -> Box:
        """The tightened box; InfeasibleSettingsError if it is empty."""
        lo, hi = box.lo + self.shrink, box.hi - self.shrink
        if np.any(lo > hi):
            raise InfeasibleSettingsError(
                f"input tightening {self.kind!r} shrinks U = [{box.lo[0]:.4g}, "
                f"{box.hi[0]:.4g}] N by {self.shrink:.4g} N per side: the set is empty")
        return Box(tuple(lo), tuple(hi))


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of the collocation problem (defaults: the reference setup, body margin).

    segments: number of collocation segments N; t_min, t_max: bounds on the arrival time
    T (s); time_weight: weight of T in the cost (N^2); margin: clearance beyond each
    obstacle radius (m); obstacle_fractions: fractions of each segment in (0, 1) where
    the obstacle constraints are imposed besides the knots and the midpoints, which always
    carry them (the quarter points keep the dense path within a millimetre of the margin);
    hull_bounds: also bound the Bezier control points of each segment's state cubic and
    input quadratic, which makes X and U hold at every time (without it, only at knots and
    midpoints as in OptimTraj, and a roll-rate cubic can bulge 0.14 rad/s past an active
    bound between them); tightening: input-set tightening; guess_waypoint: position (m)
    the initial guess passes at mid-time (None: straight line); guess_time: T of the
    initial guess (s); ipopt_tol, max_iter: Ipopt's; expand: expand the casadi graph to
    SX (True/False, or "auto": yes for analytic models, no for networks, whose dense
    layers are faster as matrix operations); end_inputs: ``"free"`` (the authors' setup:
    only the end states are fixed; the optimum then puts an impulse into the first and
    last segments, e.g. task1 starts at 5.2 N per rotor and arrives with u*(T) = 0, so
    the input held beyond T does not hold the goal) or ``"hold"`` (u(0) and u(T) equal
    the input that holds the rest state, hover - d_hat: a reference consistent before
    and after the plan, about 0.6 % costlier; the roll manoeuvres then crowd into the
    first segment and the open-loop deviation at 60 segments grows to about 10 cm);
    state_margin: share F in [0, 0.5) of each interval of phi, v_x, v_z, phidot by which
    X is shrunk on both sides for the plan (:func:`state_box`; 0 = X itself, the paper's
    plans; a plan near the edge of X leaves the executed state outside X for much of a
    flight, a margin keeps the tracked state inside at a higher cost J).
    """

    segments: int = 60
    t_min: float = 8.0
    t_max: float = 18.0
    time_weight: float = 5.0
    margin: float = BODY_MARGIN
    obstacle_fractions: tuple[float, ...] = (0.25, 0.75)
    hull_bounds: bool = True
    tightening: InputTightening = field(default_factory=InputTightening)
    guess_waypoint: tuple[float, float] | None = (5.0, 5.0)
    guess_time: float = 10.0
    ipopt_tol: float = 1e-8
    max_iter: int = 1000
    expand: bool | str = "auto"
    end_inputs: str = "free"
    state_margin: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "state_margin", _check_state_margin(self.state_margin))
        if not (isinstance(self.segments, int) and self.segments >= 2):
            raise ValueError(f"segments must be an integer >= 2, got {self.segments!r}")
        if not (math.isfinite(self.t_min) and math.isfinite(self.t_max)
                and 0 < self.t_min <= self.t_max):
            raise InfeasibleSettingsError(
                f"horizon bounds must satisfy 0 < t_min <= t_max (finite), got "
                f"t_min={self.t_min!r}, t_max={self.t_max!r}")
        if not (math.isfinite(self.time_weight) and self.time_weight >= 0):
            raise ValueError(f"time_weight must be finite and >= 0, got {self.time_weight!r}")
        object.__setattr__(self, "margin", resolve_margin(self.margin))
        fr = tuple(float(f) for f in self.obstacle_fractions)
        if any(not 0.0 < f < 1.0 for f in fr):
            raise ValueError(
                f"obstacle_fractions must lie in (0, 1), got {self.obstacle_fractions!r}")
        object.__setattr__(self, "obstacle_fractions", tuple(sorted(set(fr) - {0.5})))
        if self.end_inputs not in ("free", "hold"):
            raise ValueError(f"end_inputs must be 'free' or 'hold', got {self.end_inputs!r}")
        if self.expand not in (True, False, "auto"):
            raise ValueError(f"expand must be True, False or 'auto', got {self.expand!r}")
        if not (math.isfinite(self.guess_time) and self.guess_time > 0):
            raise ValueError(f"guess_time must be positive, got {self.guess_time!r}")
        if not (self.ipopt_tol > 0 and isinstance(self.max_iter, int) and self.max_iter > 0):
            raise ValueError(
                f"ipopt_tol must be > 0 and max_iter a positive integer, got "
                f"{self.ipopt_tol!r}, {self.max_iter!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def state_box(state_margin: float = 0.0) -> Box:
    """X shrunk by ``state_margin`` (share of each interval, in [0, 0.5)) on phi, v_x, v_z
    and phidot (the positions keep their bounds: the obstacles and the tasks' ends use the
    whole square); X itself for 0."""
    f = _check_state_margin(state_margin)
    if f == 0.0:
        return STATE_SET
    lo, hi = np.array(STATE_SET.lo, float), np.array(STATE_SET.hi, float)
    width = hi - lo
    idx = list(STATE_MARGIN_COORDINATES)
    lo[idx] += f * width[idx]
    hi[idx] -= f * width[idx]
    return Box(tuple(float(v) for v in lo), tuple(float(v) for v in hi))


__all__ = [
    "BODY_MARGIN", "STATE_MARGIN_COORDINATES", "TRACKING_TUBE", "InfeasibleSettingsError",
    "InputTightening", "PlannerSettings", "resolve_margin", "state_box",
]
