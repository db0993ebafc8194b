"""Minimum-cost, obstacle-avoiding, free-final-time trajectories by Hermite-Simpson direct
collocation (casadi Opti + the Ipopt bundled with casadi), set up as the paper's authors
did (docs/planner.md).

Problem (the reference setup, authors' OptimTraj):

    min  int_0^T ||u||^2 dt + time_weight * T        over x(.), u(.), T in [t_min, t_max]
    s.t. x' = f(x) + B (u + d_hat(x))                 (Hermite-Simpson, separated form)
         x(t) in X (params.STATE_SET), u(t) in U_tight for all t (bounds on the knots,
                                  midpoints and Bezier control points of every segment)
         ||p - c_i|| >= r_i + margin   at the knots, midpoints and the fractions
                                       ``obstacle_fractions`` (default 1/4, 3/4) of each
                                       segment
         x(0) = (start, 0, 0, 0, 0), x(T) = (goal, 0, 0, 0, 0)   (at rest and level)

Variables per segment k (length h = T / N): knots x_k, u_k; midpoints x_m,k, u_m,k. With
F = f + B (u + d_hat), the defects are
x_m,k = (x_k + x_{k+1}) / 2 + h / 8 (F_k - F_{k+1}) and
x_{k+1} - x_k = h / 6 (F_k + 4 F_m,k + F_{k+1}); the running cost is integrated with
Simpson's rule. The solution defines the cubic-state / quadratic-input polynomials of
:class:`decm_mj.planning.trajectory.Trajectory`.

Margins, input tightening, the state margin and the settings: :mod:`decm_mj.planning.settings`.

Limits: a problem has at most :data:`~decm_mj.params.MAX_OBSTACLES` obstacles (the NLP grows
with each: docs/planner.md, *Limits*), and a plan is computed in a child process
(:mod:`decm_mj.planning.isolation`) that Ctrl-C stops at once and that is stopped after
:data:`PLAN_TIME_LIMIT_S` seconds (Ipopt's own ``max_wall_time`` is set to the same limit).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from decm_mj.geometry import point_clearance
from decm_mj.params import (
    MAX_OBSTACLES,
    OBSTACLES,
    STATE_NAMES,
    STATE_SET,
    Box,
    Obstacle,
    QuadrotorParams,
    TaskSpec,
    get_task,
    input_set,
)
from decm_mj.planning.checks import FeasibilityReport, check_plan
from decm_mj.planning.model import (
    DisturbanceModel,
    PaperDisturbanceModel,
    ZeroModel,
    as_model,
    rhs_expression,
)
from decm_mj.planning.settings import (
    BODY_MARGIN,
    STATE_MARGIN_COORDINATES,
    TRACKING_TUBE,
    InfeasibleSettingsError,
    InputTightening,
    PlannerSettings,
    resolve_margin,
    state_box,
)
from decm_mj.planning.trajectory import Trajectory

#: Version of the transcription; part of every cache key (bump when results change).
PLANNER_VERSION = "hermite-simpson-2"


_SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Ipopt's statuses of a solve stopped by its time limit.
_TIME_STATUSES = ("Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded")
#: Wall seconds after which a plan is stopped (the build of the NLP and the Ipopt solve).
PLAN_TIME_LIMIT_S = 300.0


class PlanningError(RuntimeError):
    """Ipopt did not return a solution; ``status`` is Ipopt's return status."""

    def __init__(self, message: str, status: str, iterations: int | None = None) -> None:
        super().__init__(f"{message} (Ipopt status: {status})")
        self.message = message
        self.status = status
        self.iterations = iterations

    def __reduce__(self):  # pickled by the planner's process (its own __init__ arguments)
        return type(self), (self.message, self.status, self.iterations), self.__dict__


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A solved plan.

    trajectory: the collocation polynomials; cost_J: the paper's J = exact
    int ||u||^2 dt of the interpolant (N^2 s) + time_weight * T; solver_cost_J: the
    objective Ipopt minimized (Simpson quadrature); arrival_time_s: T; status: Ipopt's
    return status; iterations; solve_time_s: wall time of the Ipopt solve; build_time_s:
    wall time to build the problem; margin_m; settings; model: the model's fingerprint;
    start, goal: positions (m); feasibility: the independent checks of
    :func:`decm_mj.planning.checks.check_plan`.
    """

    trajectory: Trajectory
    cost_J: float
    solver_cost_J: float
    arrival_time_s: float
    status: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    margin_m: float
    settings: PlannerSettings
    model: str
    start: tuple[float, float]
    goal: tuple[float, float]
    feasibility: FeasibilityReport

    def summary(self) -> dict:
        """JSON-able summary (without the arrays)."""
        return {
            "cost_J": self.cost_J, "solver_cost_J": self.solver_cost_J,
            "arrival_time_s": self.arrival_time_s, "status": self.status,
            "iterations": self.iterations, "solve_time_s": self.solve_time_s,
            "build_time_s": self.build_time_s, "margin_m": self.margin_m,
            "model": self.model, "start": list(self.start), "goal": list(self.goal),
            "settings": self.settings.to_dict(), "feasibility": self.feasibility.to_dict(),
            "planner_version": PLANNER_VERSION,
        }


# ---------------------------------------------------------------------- validation
def _position(name: str, value) -> tuple[float, float]:
    p = np.asarray(value, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite position (p_x, p_z), got {value!r}")
    for i in range(2):
        lo, hi = STATE_SET.lo[i], STATE_SET.hi[i]
        if not lo <= p[i] <= hi:
            raise ValueError(
                f"{name} {tuple(p)} is outside X: {STATE_NAMES[i]} = {p[i]:.4g} not in "
                f"[{lo:.4g}, {hi:.4g}]")
    return float(p[0]), float(p[1])


def _check_clear(name: str, p: tuple[float, float], margin: float,
                 obstacles: Sequence[Obstacle]) -> None:
    d = point_clearance(np.array(p), obstacles)
    j = int(np.argmin(d))
    if d[j] < margin:
        where = "inside" if d[j] < 0 else "within the margin of"
        raise ValueError(
            f"{name} {p} is {where} {obstacles[j].name} (centre {tuple(obstacles[j].center)}, "
            f"radius {obstacles[j].radius}): clearance {d[j]:.4f} m < margin {margin:.4f} m")


def _check_horizon(start, goal, settings: PlannerSettings) -> None:
    vmax = math.hypot(max(abs(STATE_SET.lo[3]), STATE_SET.hi[3]),
                      max(abs(STATE_SET.lo[4]), STATE_SET.hi[4]))
    t_needed = math.dist(start, goal) / vmax
    if settings.t_max < t_needed:
        raise InfeasibleSettingsError(
            f"horizon bound t_max = {settings.t_max:.4g} s is infeasible: the straight-line "
            f"distance {math.dist(start, goal):.4g} m at the largest speed X allows "
            f"({vmax:.4g} m/s) needs at least {t_needed:.4g} s")


def _hold_input(model: DisturbanceModel, goal, params: QuadrotorParams) -> np.ndarray:
    """Input (2,) that keeps the goal state at rest: hover - d_hat(goal)."""
    x_goal = np.array([goal[0], goal[1], 0, 0, 0, 0], dtype=float)
    return params.hover_thrust - np.asarray(model(x_goal), float).reshape(2)


def _check_hold_input(u_hold: np.ndarray, box: Box, tightening: InputTightening) -> None:
    if not np.all(box.contains(u_hold)):
        raise InfeasibleSettingsError(
            f"the tightened input set ({tightening.kind}) [{box.lo[0]:.4g}, {box.hi[0]:.4g}] N "
            f"per rotor excludes the input {np.round(u_hold, 4).tolist()} N that holds the "
            f"goal at rest (hover m g / 2 = {QuadrotorParams().hover_thrust:.4g} N minus "
            "d_hat): no plan can end at rest and satisfy the input condition for all t >= 0")


# ------------------------------------------------------------------------- solving
def _hermite_state(X, F, h, tau: float, rows: slice = slice(0, 6)):
    """Rows of the state cubic at fraction tau of every segment, (rows, N)."""
    t2, t3 = tau * tau, tau ** 3
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + tau, -2 * t3 + 3 * t2, t3 - t2
    return (h00 * X[rows, :-1] + h10 * h * F[rows, :-1] + h01 * X[rows, 1:]
            + h11 * h * F[rows, 1:])


def _expand(model: DisturbanceModel, settings: PlannerSettings) -> bool:
    """Whether casadi expands the problem to a scalar (SX) graph: yes for the analytic
    models of :mod:`decm_mj.planning.model`; other models (networks: their dense layers
    are much faster as matrix operations) stay MX unless they set ``casadi_expand``."""
    if settings.expand != "auto":
        return bool(settings.expand)
    analytic = isinstance(model, ZeroModel | PaperDisturbanceModel)
    return bool(getattr(model, "casadi_expand", analytic))


def _initial_guess(start, goal, settings: PlannerSettings, n: int):
    """Positions linear in time through ``guess_waypoint`` at mid-time, other states 0."""
    waypoints = [start, goal] if settings.guess_waypoint is None else [
        start, settings.guess_waypoint, goal]
    s_way = np.linspace(0.0, 1.0, len(waypoints))
    way = np.asarray(waypoints, dtype=float)
    s_knot = np.linspace(0.0, 1.0, n + 1)
    s_mid = 0.5 * (s_knot[:-1] + s_knot[1:])
    x_knot = np.zeros((6, n + 1))
    x_mid = np.zeros((6, n))
    for i in range(2):
        x_knot[i] = np.interp(s_knot, s_way, way[:, i])
        x_mid[i] = np.interp(s_mid, s_way, way[:, i])
    t_guess = min(max(settings.guess_time, settings.t_min), settings.t_max)
    return x_knot, x_mid, t_guess


@dataclass(frozen=True)
class _Request:
    """A checked planning request: ends (m), input box U (tightened), hold input (2,) N,
    state box (X or X shrunk by the state margin)."""

    start: tuple[float, float]
    goal: tuple[float, float]
    u_box: Box
    u_hold: np.ndarray
    x_box: Box


@dataclass(frozen=True)
class _Problem:
    """The transcribed NLP: casadi Opti and its variables (knots X (6, N+1), U (2, N+1),
    midpoints Xm (6, N), Um (2, N), arrival time T), the dynamics at the knots F and the
    segment length h = T / N (one expression shared by every constraint)."""

    opti: ca.Opti
    X: ca.MX
    Xm: ca.MX
    U: ca.MX
    Um: ca.MX
    T: ca.MX
    F: ca.MX
    h: ca.MX


def check_obstacle_count(obstacles: Sequence[Obstacle], max_obstacles: int = MAX_OBSTACLES,
                         what: str = "the plan") -> None:
    """ValueError when there are more than ``max_obstacles`` obstacles."""
    if len(obstacles) > max_obstacles:
        raise ValueError(f"{what} has {len(obstacles)} obstacles, more than the planner's "
                         f"limit of {max_obstacles} (planning time and memory grow with each: "
                         f"docs/planner.md, Limits)")


def _check_request(start, goal, m: DisturbanceModel, s: PlannerSettings, p: QuadrotorParams,
                   obstacles: Sequence[Obstacle]) -> _Request:
    """The checks before solving (ValueError / InfeasibleSettingsError)."""
    start = _position("start", start)
    goal = _position("goal", goal)
    _check_clear("start", start, s.margin, obstacles)
    _check_clear("goal", goal, s.margin, obstacles)
    _check_horizon(start, goal, s)
    u_box = s.tightening.apply(input_set(p))
    u_hold = _hold_input(m, goal, p)
    _check_hold_input(u_hold, u_box, s.tightening)
    return _Request(start, goal, u_box, u_hold, state_box(s.state_margin))


def _add_dynamics(opti: ca.Opti, m: DisturbanceModel, s: PlannerSettings,
                  p: QuadrotorParams, req: _Request) -> _Problem:
    """Variables, Hermite-Simpson defects, end conditions and the bound on T."""
    n = s.segments
    X = opti.variable(6, n + 1)
    Xm = opti.variable(6, n)
    U = opti.variable(2, n + 1)
    Um = opti.variable(2, n)
    T = opti.variable()
    h = T / n
    # all collocation points in one batched expression: a network's layers become a few
    # matrix products over the 2 N + 1 points instead of 2 N + 1 copies of the network
    F_all = rhs_expression(m, ca.horzcat(X, Xm), ca.horzcat(U, Um), p)
    F, Fm = F_all[:, : n + 1], F_all[:, n + 1:]
    opti.subject_to(Xm == 0.5 * (X[:, :-1] + X[:, 1:]) + h / 8 * (F[:, :-1] - F[:, 1:]))
    opti.subject_to(X[:, 1:] - X[:, :-1] == h / 6 * (F[:, :-1] + 4 * Fm + F[:, 1:]))
    opti.subject_to(X[:, 0] == np.array([req.start[0], req.start[1], 0, 0, 0, 0]))
    opti.subject_to(X[:, n] == np.array([req.goal[0], req.goal[1], 0, 0, 0, 0]))
    if s.end_inputs == "hold":
        opti.subject_to(U[:, 0] == _hold_input(m, req.start, p))
        opti.subject_to(U[:, n] == req.u_hold)
    opti.subject_to(opti.bounded(s.t_min, T, s.t_max))
    return _Problem(opti, X, Xm, U, Um, T, F, h)


def _add_bounds(pr: _Problem, s: PlannerSettings, req: _Request) -> None:
    """State and input bounds at the knots, midpoints and (hull_bounds) the Bezier control
    points of each segment's polynomials: the cubic and the quadratic lie in the convex
    hull of their control points, so the bounds then hold at every time, not only at the
    collocation points. The state box is X, or X shrunk by the state margin."""
    opti, X, U, F, h = pr.opti, pr.X, pr.U, pr.F, pr.h
    states, inputs = [X, pr.Xm], [U, pr.Um]
    if s.hull_bounds:
        states += [X[:, :-1] + h / 3 * F[:, :-1], X[:, 1:] - h / 3 * F[:, 1:]]
        inputs.append(2 * pr.Um - 0.5 * (U[:, :-1] + U[:, 1:]))
    xs, us = ca.horzcat(*states), ca.horzcat(*inputs)
    for i in range(6):
        opti.subject_to(opti.bounded(req.x_box.lo[i], xs[i, :], req.x_box.hi[i]))
    for i in range(2):
        opti.subject_to(opti.bounded(req.u_box.lo[i], us[i, :], req.u_box.hi[i]))


def _add_obstacles_and_cost(pr: _Problem, s: PlannerSettings,
                            obstacles: Sequence[Obstacle]) -> None:
    """Obstacles at the knots, the midpoints and the other obstacle fractions; the cost
    (Simpson's rule for int ||u||^2 dt, plus time_weight T)."""
    opti, X, h = pr.opti, pr.X, pr.h
    points = [X[0:2, :], pr.Xm[0:2, :]]
    points += [_hermite_state(X, pr.F, h, tau, slice(0, 2)) for tau in s.obstacle_fractions]
    ps = ca.horzcat(*points)
    for o in obstacles:
        dist2 = (ps[0, :] - o.center_x) ** 2 + (ps[1, :] - o.center_z) ** 2
        opti.subject_to(dist2 >= (o.radius + s.margin) ** 2)
    effort = ca.sum1(pr.U ** 2)
    effort_mid = ca.sum1(pr.Um ** 2)
    running = h / 6 * (ca.sum2(effort[:, :-1] + effort[:, 1:]) + 4 * ca.sum2(effort_mid))
    opti.minimize(running + s.time_weight * pr.T)


def _transcribe(m: DisturbanceModel, s: PlannerSettings, p: QuadrotorParams,
                obstacles: Sequence[Obstacle], req: _Request,
                time_limit_s: float = PLAN_TIME_LIMIT_S) -> _Problem:
    """The whole NLP with its initial guess and Ipopt's options (``max_wall_time``: the
    plan's time limit, s)."""
    n = s.segments
    pr = _add_dynamics(ca.Opti(), m, s, p, req)
    _add_bounds(pr, s, req)
    _add_obstacles_and_cost(pr, s, obstacles)
    opti = pr.opti
    x_knot, x_mid, t_guess = _initial_guess(req.start, req.goal, s, n)
    opti.set_initial(pr.X, x_knot)
    opti.set_initial(pr.Xm, x_mid)
    opti.set_initial(pr.U, np.full((2, n + 1), p.hover_thrust))
    opti.set_initial(pr.Um, np.full((2, n), p.hover_thrust))
    opti.set_initial(pr.T, t_guess)
    opti.solver("ipopt", {"expand": _expand(m, s), "print_time": False},
                {"print_level": 0, "sb": "yes", "tol": s.ipopt_tol, "max_iter": s.max_iter,
                 "max_wall_time": float(time_limit_s)})
    return pr


def _failure(req: _Request, status: str, iterations, solve_time: float) -> PlanningError:
    """The error of a solve without a plan (one naming the time limit when Ipopt hit it)."""
    if status in _TIME_STATUSES:
        return PlanningError(f"the planner stopped at its time limit after {solve_time:.3g} s "
                             f"of Ipopt from {req.start} to {req.goal}", status, iterations)
    return PlanningError(f"Ipopt found no plan from {req.start} to {req.goal}", status,
                         iterations)


def _solve(pr: _Problem, req: _Request):
    """Run Ipopt: (solution, status, wall time s); PlanningError without a solution."""
    t_solve = time.perf_counter()
    try:
        sol = pr.opti.solve()
    except RuntimeError as exc:
        stats = pr.opti.stats()
        error = _failure(req, str(stats.get("return_status", "unknown")),
                         stats.get("iter_count"), time.perf_counter() - t_solve)
        error.add_note(str(exc))  # casadi's multi-line text is kept as the exception's note
        raise error from None
    solve_time = time.perf_counter() - t_solve
    status = str(sol.stats().get("return_status", "unknown"))
    if status not in _SUCCESS_STATUSES:
        raise _failure(req, status, sol.stats().get("iter_count"), solve_time)
    return sol, status, solve_time


def plan_trajectory(start, goal, model: DisturbanceModel | None = None,
                    settings: PlannerSettings | None = None,
                    params: QuadrotorParams | None = None,
                    obstacles: Sequence[Obstacle] = OBSTACLES, *,
                    max_obstacles: int = MAX_OBSTACLES,
                    time_limit_s: float = PLAN_TIME_LIMIT_S,
                    interrupted: Callable[[], bool] | None = None,
                    isolated: bool = True) -> PlanResult:
    """Plan from the rest, level state at ``start`` (p_x, p_z) m to the one at ``goal``.

    Raises ValueError (bad or blocked start/goal, more than ``max_obstacles`` obstacles),
    InfeasibleSettingsError (horizon or input set that admits no plan) before solving, and
    PlanningError (with Ipopt's status) when Ipopt returns no solution ("Solve_Succeeded"
    and "Solved_To_Acceptable_Level" count as solutions; the status is in the result) or
    the plan took longer than ``time_limit_s`` seconds (status
    "Maximum_WallTime_Exceeded"). With ``isolated`` (default) the NLP is built and solved
    in a child process (:func:`decm_mj.planning.isolation.run_isolated`): Ctrl-C, or
    ``interrupted()`` turning true, raises KeyboardInterrupt within 0.05 s and ends it.
    """
    s = settings or PlannerSettings()
    p = params or QuadrotorParams()
    m = as_model(model)
    check_obstacle_count(obstacles, max_obstacles)
    if not (isinstance(time_limit_s, int | float) and not isinstance(time_limit_s, bool)
            and math.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s must be a positive number of seconds, got "
                         f"{time_limit_s!r}")
    req = _check_request(start, goal, m, s, p, obstacles)
    if not isolated:
        return _plan(m, s, p, obstacles, req, time_limit_s)
    from decm_mj.planning.isolation import TimeLimitExceeded, run_isolated

    try:
        return run_isolated(lambda: _plan(m, s, p, obstacles, req, time_limit_s),
                            time_limit_s=time_limit_s, interrupted=interrupted)
    except TimeLimitExceeded:
        raise PlanningError(
            f"the planner stopped at its time limit of {time_limit_s:g} s from {req.start} "
            f"to {req.goal} ({len(obstacles)} obstacles, {s.segments} segments)",
            "Maximum_WallTime_Exceeded") from None


def _plan(m: DisturbanceModel, s: PlannerSettings, p: QuadrotorParams,
          obstacles: Sequence[Obstacle], req: _Request, time_limit_s: float) -> PlanResult:
    """Build and solve the checked request (:func:`plan_trajectory`)."""
    t_build = time.perf_counter()
    pr = _transcribe(m, s, p, obstacles, req, time_limit_s)
    build_time = time.perf_counter() - t_build
    sol, status, solve_time = _solve(pr, req)

    n = s.segments
    t_final = float(sol.value(pr.T))
    traj = Trajectory(t=np.linspace(0.0, t_final, n + 1), x=np.asarray(sol.value(pr.X)).T,
                      u=np.asarray(sol.value(pr.U)).T, xdot=np.asarray(sol.value(pr.F)).T,
                      u_mid=np.asarray(sol.value(pr.Um)).T)
    report = check_plan(traj, s.margin, m, p, obstacles, input_box=req.u_box,
                        hold_input=req.u_hold, state_box=req.x_box)
    return PlanResult(
        trajectory=traj,
        cost_J=traj.input_energy() + s.time_weight * t_final,
        solver_cost_J=float(sol.value(pr.opti.f)),
        arrival_time_s=t_final,
        status=status,
        iterations=int(sol.stats().get("iter_count", -1)),
        solve_time_s=solve_time,
        build_time_s=build_time,
        margin_m=s.margin,
        settings=s,
        model=m.fingerprint(),
        start=req.start,
        goal=req.goal,
        feasibility=report,
    )


def plan_task(task: TaskSpec | str, model: DisturbanceModel | None = None,
              settings: PlannerSettings | None = None,
              params: QuadrotorParams | None = None) -> PlanResult:
    """Plan a task (from its ``planned_start`` to its ``target``); ``task`` may be a name."""
    spec = get_task(task) if isinstance(task, str) else task
    return plan_trajectory(spec.planned_start, spec.target, model, settings, params)


__all__ = [
    "BODY_MARGIN", "MAX_OBSTACLES", "PLANNER_VERSION", "PLAN_TIME_LIMIT_S",
    "STATE_MARGIN_COORDINATES", "TRACKING_TUBE", "InfeasibleSettingsError", "InputTightening",
    "PlanResult", "PlannerSettings", "PlanningError", "check_obstacle_count", "plan_task",
    "plan_trajectory", "resolve_margin", "state_box",
]
