"""Parameters of the reference setup (docs/run-contract.md) as frozen dataclasses.

Units: SI throughout (m, kg, s, rad, N). State order everywhere:
``x = [p_x, p_z, phi, v_x, v_z, phidot]`` with body-frame velocities; input ``u = [u1, u2]``
(propeller thrusts, N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

STATE_DIM = 6
INPUT_DIM = 2
STATE_NAMES = ("p_x", "p_z", "phi", "v_x", "v_z", "phidot")
INPUT_NAMES = ("u1", "u2")


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class TimeSteps:
    """The clocks of a flight, in seconds.

    sim_dt: physics step; control_dt: the control law is evaluated every control_dt (a whole
    multiple of sim_dt; the default evaluates it at every physics step, as the paper's
    continuous-time law and the authors' code do); estimator_dt: the estimator's sample time
    T_s (a whole multiple of control_dt); log_dt: rollout and recording sampling period.
    """

    sim_dt: float = 2e-4
    control_dt: float = 2e-4
    estimator_dt: float = 2e-3
    log_dt: float = 2e-3


#: The default clocks (every layer reads its defaults from here).
DEFAULT_TIME_STEPS = TimeSteps()
#: The rotors' first-order thrust lag time constant by default, s: 0 = ideal thrust (the
#: paper's model; every layer reads this default from here).
DEFAULT_MOTOR_TAU = 0.0
#: Riemann energy per squared metre of a position offset at hover under the default metric:
#: the p-block of M(0) is diag(8.212, 8.201) (M depends on phi and v_x only, so the geodesic
#: of a pure position offset is straight and E = dp^T M_pp dp). The certificate's floor and
#: the robust term's boundary layer are stated through it (tested against the metric).
HOVER_ENERGY_PER_M2 = 8.2

_MULTIPLE_TOL = 1e-9


def whole_multiple(name: str, value: float, base_name: str, base: float) -> int:
    """The integer ratio value / base (>= 1); ValueError naming both values unless the ratio
    is a whole number to a relative 1e-9."""
    ratio = value / base
    k = round(ratio)
    if k < 1 or abs(ratio - k) > _MULTIPLE_TOL * max(1.0, ratio):
        raise ValueError(f"{name} = {value!r} s is not a whole multiple of "
                         f"{base_name} = {base!r} s")
    return int(k)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of the planar quadrotor.

    mass: kg; inertia: kg m^2 about the out-of-plane axis; arm: m (rotor distance from the
    centre); gravity: m/s^2 (acts along world -z).
    """

    mass: float = 0.486
    inertia: float = 0.00383
    arm: float = 0.25
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("mass", "inertia", "arm", "gravity"):
            _check_positive(name, getattr(self, name))

    @property
    def hover_thrust(self) -> float:
        """Thrust per rotor at hover, N (= m g / 2)."""
        return 0.5 * self.mass * self.gravity

    def scaled(self, mass: float = 1.0, inertia: float = 1.0, arm: float = 1.0) -> QuadrotorParams:
        """A copy with the parameters multiplied by the given factors (for mismatch studies)."""
        return QuadrotorParams(
            self.mass * mass, self.inertia * inertia, self.arm * arm, self.gravity)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lower <= y <= upper`` (componentwise); arrays of equal shape."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def __post_init__(self) -> None:
        lo, up = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != up.shape or lo.ndim != 1:
            raise ValueError(
                f"box bounds must be 1-D of equal length, got {lo.shape} and {up.shape}")
        if np.any(np.isnan(lo)) or np.any(np.isnan(up)) or np.any(lo > up):
            raise ValueError(f"box lower bound {self.lower} exceeds upper bound {self.upper}")

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.lower, dtype=float)

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.upper, dtype=float)

    def contains(self, y: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Boolean (...,) whether each row of ``y`` (..., n) lies in the box (with tolerance)."""
        y = np.asarray(y, dtype=float)
        return np.all((y >= self.lo - tol) & (y <= self.hi + tol), axis=-1)


_PI3 = math.pi / 3.0

#: The state set X of the paper (v_z in [-1, 1]; the paper's "[-1,-1]" is a typo).
STATE_SET = Box(
    lower=(0.0, 0.0, -_PI3, -2.0, -1.0, -_PI3),
    upper=(15.0, 15.0, _PI3, 2.0, 1.0, _PI3),
)

def input_set(params: QuadrotorParams | None = None) -> Box:
    """The input set U = [0, 1.5 m g]^2, N."""
    p = params or QuadrotorParams()
    umax = 1.5 * p.mass * p.gravity
    return Box(lower=(0.0, 0.0), upper=(umax, umax))


@dataclass(frozen=True)
class DisturbanceBounds:
    """Assumption 1 constants of the paper for the reference disturbance.

    lipschitz (L_d), bound (b_d, N) and the Lipschitz constant of B (L_B = 0, B is constant).
    """

    lipschitz: float = 4.0
    bound: float = 2.5 * math.sqrt(2.0)
    lipschitz_B: float = 0.0


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle in the (p_x, p_z) plane: centre (m) and radius (m)."""

    name: str
    center_x: float
    center_z: float
    radius: float

    def __post_init__(self) -> None:
        _check_positive(f"radius of {self.name}", self.radius)

    @property
    def center(self) -> np.ndarray:
        return np.array([self.center_x, self.center_z])


#: The three circular obstacles of the reference setup.
OBSTACLES: tuple[Obstacle, ...] = (
    Obstacle("obstacle1", 3.1, 6.0, 0.6),
    Obstacle("obstacle2", 6.9, 6.0, 0.6),
    Obstacle("obstacle3", 5.0, 3.0, 0.6),
)

#: The clearance margin of the authors' planner (m), which treats the vehicle as a point.
PAPER_MARGIN = 0.2
#: The most obstacles a task may have: the planner's NLP grows with each (measured on task 1:
#: 100 obstacles plan in 12-52 s and 0.3 GB, 300 in 32-461 s and 0.6 GB, 1,000 in 584 s and
#: 1.7 GB; docs/planner.md, Limits).
MAX_OBSTACLES = 100


#: The box (m) the vehicle's centre must stay in, (x_min, x_max, z_min, z_max): the
#: position box of X with a 2 m margin (the built-in tasks start on its edge).
DEFAULT_ARENA_BOX = (-2.0, 17.0, -2.0, 17.0)
#: The planner's default mid-time waypoint of the initial guess (m) and horizon bounds (s).
DEFAULT_GUESS_WAYPOINT = (5.0, 5.0)
DEFAULT_HORIZON = (8.0, 18.0)


@dataclass(frozen=True)
class TaskSpec:
    """A navigation task: planned start and target positions (m) and the actual start.

    All start and end states are at rest and level (phi = 0, velocities 0). The scene:
    obstacles (circles), the arena box (x_min, x_max, z_min, z_max) the centre must stay in,
    the position box of X ((p_x lo, hi), (p_z lo, hi)) the plan keeps to; the planner's
    horizon bounds (s) and the initial guess's mid-time waypoint (m, None = straight line).
    Built-in tasks keep the reference setup's values; a task file (decm_mj.task_files) sets
    its own, and ``source`` names that file.
    """

    name: str
    planned_start: tuple[float, float]
    target: tuple[float, float]
    actual_start: tuple[float, float]
    tags: tuple[str, ...] = field(default=())
    obstacles: tuple[Obstacle, ...] = OBSTACLES
    arena: tuple[float, float, float, float] = DEFAULT_ARENA_BOX
    position_box: tuple[tuple[float, float], tuple[float, float]] = (
        (STATE_SET.lower[0], STATE_SET.upper[0]), (STATE_SET.lower[1], STATE_SET.upper[1]))
    horizon: tuple[float, float] = DEFAULT_HORIZON
    guess_waypoint: tuple[float, float] | None = DEFAULT_GUESS_WAYPOINT
    source: str | None = None

    @property
    def is_reference_scene(self) -> bool:
        """Whether the task flies in the reference setup's scene (obstacles, arena, box)."""
        return (self.obstacles == OBSTACLES and self.arena == DEFAULT_ARENA_BOX
                and self.position_box == TaskSpec.__dataclass_fields__["position_box"].default)

    def state(self, position: tuple[float, float]) -> np.ndarray:
        """A rest, level state (6,) at the given position."""
        return np.array([position[0], position[1], 0.0, 0.0, 0.0, 0.0])


NAVIGATION_TASKS: tuple[TaskSpec, ...] = (
    TaskSpec("task1", (2.0, 0.0), (8.0, 10.0), (0.0, 0.0), ("navigation",)),
    TaskSpec("task2", (2.0, 10.0), (8.0, 0.0), (0.0, 10.0), ("navigation",)),
    TaskSpec("task3", (0.0, 6.0), (10.0, 6.0), (0.0, 4.0), ("navigation",)),
)

_EXPLORATION_PAIRS = (
    ((0, 0), (10, 10)), ((0, 2), (10, 6)), ((0, 6), (10, 2)),
    ((2, 0), (8, 10)), ((10, 0), (0, 10)), ((2, 10), (8, 0)),
    ((0, 7), (6, 0)), ((4, 0), (10, 7)), ((0, 8), (10, 8)),
)

#: The nine exploration flights (flown from their planned start: no deliberate offset).
EXPLORATION_TASKS: tuple[TaskSpec, ...] = tuple(
    TaskSpec(f"explore{i + 1}", (float(a[0]), float(a[1])), (float(b[0]), float(b[1])),
             (float(a[0]), float(a[1])), ("exploration",))
    for i, (a, b) in enumerate(_EXPLORATION_PAIRS)
)

ALL_TASKS: dict[str, TaskSpec] = {t.name: t for t in NAVIGATION_TASKS + EXPLORATION_TASKS}


def get_task(name: str) -> TaskSpec:
    """The task of that name; ValueError listing the valid names otherwise."""
    try:
        return ALL_TASKS[name]
    except KeyError:
        raise ValueError(
            f"unknown task {name!r}; valid tasks: {', '.join(ALL_TASKS)}"
        ) from None


@dataclass(frozen=True)
class VehicleShape:
    """The vehicle's collision box in the (p_x, p_z) plane: half-length along body x (m,
    spans the rotor arms, = l), half-height along body z (m), half-depth along y (m)."""

    half_length: float = 0.25
    half_height: float = 0.03
    half_depth: float = 0.05

    @property
    def circumradius(self) -> float:
        """Largest distance from the centre to a corner in the plane, m."""
        return math.hypot(self.half_length, self.half_height)


VEHICLE = VehicleShape()
