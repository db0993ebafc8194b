"""The trajectory planner: the planning model in casadi, the collocation solution, the
independent checks of every committed plan, bad input, the cache and the plan command."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from decm_mj.commands.plan import plan_command
from decm_mj.dynamics.disturbance import true_disturbance
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.geometry import check_path, point_clearance, rectangle_circle_distance
from decm_mj.params import (
    EXPLORATION_TASKS,
    NAVIGATION_TASKS,
    OBSTACLES,
    PAPER_MARGIN,
    STATE_SET,
    VEHICLE,
    QuadrotorParams,
    get_task,
    input_set,
)
from decm_mj.planning import cache as plan_cache
from decm_mj.planning.cache import (
    COMMITTED_PLANS,
    PlanCache,
    cached_plan,
    committed_cache,
    load_plan,
    plan_key,
    save_plan,
)
from decm_mj.planning.checks import check_plan, open_loop_rollout, planning_rhs
from decm_mj.planning.model import (
    MLPDisturbanceModel,
    PaperDisturbanceModel,
    ZeroModel,
    as_model,
    as_network_model,
    resolve_learning,
    rhs_expression,
)
from decm_mj.planning.planner import (
    BODY_MARGIN,
    TRACKING_TUBE,
    InfeasibleSettingsError,
    InputTightening,
    PlannerSettings,
    PlanningError,
    plan_task,
    plan_trajectory,
    resolve_margin,
    state_box,
)
from decm_mj.planning.trajectory import Trajectory

RNG = np.random.default_rng(3)
#: the planner's acceptance tolerances
CLEARANCE_SHORTFALL = 5e-3  # m
#: state, input and horizon bounds at the dense resampling: the hull constraints make them
#: hold at every time up to Ipopt's tolerances (its bound relaxation is 1e-8 relative)
BOUND_TOL = 1e-6
OPEN_LOOP_POSITION_TOL = 0.05  # m


def _random_states(n: int) -> np.ndarray:
    lo, hi = STATE_SET.lo, STATE_SET.hi
    return lo + (hi - lo) * RNG.uniform(size=(n, 6))


def _small_mlp(seed: int = 0, activation: str = "softplus") -> MLPDisturbanceModel:
    rng = np.random.default_rng(seed)
    sizes = [4, 16, 16, 8, 2]
    ws = tuple(rng.normal(size=(sizes[i + 1], sizes[i])) / math.sqrt(sizes[i])
               for i in range(4))
    bs = tuple(0.1 * rng.normal(size=sizes[i + 1]) for i in range(4))
    return MLPDisturbanceModel(ws, bs, activation=activation, output_scale=0.2,
                               input_shift=(5.0, 5.0, 0.0, 0.0),
                               input_scale=(5.0, 5.0, 2.0, 1.0))


def _casadi_rhs(model, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    xs, us = ca.MX.sym("x", 6, x.shape[0]), ca.MX.sym("u", 2, x.shape[0])
    fn = ca.Function("rhs", [xs, us], [rhs_expression(model, xs, us)])
    return np.asarray(fn(x.T, u.T)).T


# --------------------------------------------------------------- planning model
@pytest.mark.parametrize("model", [None, PaperDisturbanceModel(-1.0),
                                   PaperDisturbanceModel(1.0), _small_mlp()],
                         ids=["zero", "true-d-", "true-d+", "mlp"])
def test_casadi_dynamics_equal_numpy_model(model):
    x = _random_states(40)
    u = RNG.uniform(0, 7, size=(40, 2))
    d = as_model(model)(x)
    expected = PlanarQuadrotor().xdot(x, u, d)
    np.testing.assert_allclose(_casadi_rhs(model, x, u), expected, rtol=1e-12, atol=1e-12)
    rhs = planning_rhs(model)
    np.testing.assert_allclose(np.array([rhs(a, b) for a, b in zip(x, u, strict=True)]),
                               expected, rtol=1e-12, atol=1e-12)


def test_paper_model_is_the_true_disturbance():
    x = _random_states(30)
    for sign in (-1.0, 1.0):
        np.testing.assert_allclose(PaperDisturbanceModel(sign)(x), true_disturbance(x, sign),
                                   rtol=1e-14)


@pytest.mark.parametrize("activation", ["softplus", "tanh"])
def test_mlp_casadi_jacobian_matches_finite_differences(activation):
    model = _small_mlp(1, activation)
    xs = ca.SX.sym("x", 6)
    jac = ca.Function("j", [xs], [ca.jacobian(model.casadi_expression(xs), xs)])
    for x in _random_states(5):
        analytic = np.asarray(jac(x))
        h = 1e-6
        fd = np.stack([(model(x + h * e) - model(x - h * e)) / (2 * h) for e in np.eye(6)],
                      axis=1)
        np.testing.assert_allclose(analytic, fd, atol=1e-8)
        # d_hat reads only p_x, p_z, v_x, v_z
        assert np.all(analytic[:, [2, 5]] == 0.0)


def test_softplus_has_no_overflow():
    w = (np.array([[1000.0, 0, 0, 0]]), np.array([[1.0]]) @ np.ones((1, 1)))
    model = MLPDisturbanceModel((w[0], np.ones((2, 1))), (np.zeros(1), np.zeros(2)))
    x = np.array([[15.0, 0, 0, 0, 0, 0]])
    np.testing.assert_allclose(model(x), [[15000.0, 15000.0]])
    xs = ca.SX.sym("x", 6)
    val = ca.Function("f", [xs], [model.casadi_expression(xs)])(x[0])
    np.testing.assert_allclose(np.asarray(val).ravel(), [15000.0, 15000.0])


def test_mlp_fingerprint_tracks_weights():
    a, b = _small_mlp(0), _small_mlp(0)
    assert a.fingerprint() == b.fingerprint()
    assert a.fingerprint() != _small_mlp(1).fingerprint()


def test_model_protocol_is_checked():
    with pytest.raises(TypeError, match="casadi_expression"):
        as_model(lambda x: np.zeros(2))
    assert isinstance(as_model(None), ZeroModel)


# --------------------------------------------------------------------- margins
def test_margins():
    assert resolve_margin("paper") == PAPER_MARGIN == 0.2
    assert resolve_margin("body") == pytest.approx(math.hypot(0.25, 0.03) + 0.15)
    assert BODY_MARGIN == VEHICLE.circumradius + TRACKING_TUBE
    assert resolve_margin("0.3") == 0.3 and resolve_margin(0.5) == 0.5
    for bad in ("wide", -0.1, float("nan")):
        with pytest.raises(ValueError, match="margin"):
            resolve_margin(bad)


# ------------------------------------------------------------ the task1 solution
@pytest.fixture(scope="module")
def task1_plan():
    return plan_task("task1")


def test_task1_cost_is_of_the_reference_order(task1_plan):
    r = task1_plan
    assert r.status == "Solve_Succeeded"
    # the reference setup reports ~150-200 with T_a ~ 10 s
    assert 150.0 <= r.cost_J <= 200.0
    assert 9.0 <= r.arrival_time_s <= 11.0
    # exact integral of the interpolant vs Ipopt's Simpson objective
    assert r.cost_J == pytest.approx(r.solver_cost_J, rel=1e-3)
    # hover for T_a costs 2 (m g / 2)^2 T_a + 5 T_a: the plan cannot be cheaper
    hover = QuadrotorParams().hover_thrust
    assert r.cost_J > (2 * hover**2 + 5.0) * r.arrival_time_s


def test_task1_satisfies_the_collocation_conditions(task1_plan):
    traj = task1_plan.trajectory
    rhs = planning_rhs(None)
    # knot slopes are the dynamics at the knots
    f_knots = np.array([rhs(x, u) for x, u in zip(traj.x, traj.u, strict=True)])
    np.testing.assert_allclose(traj.xdot, f_knots, atol=1e-10)
    # the cubic's slope at each midpoint equals the dynamics at (x_mid, u_mid)
    mids = 0.5 * (traj.t[:-1] + traj.t[1:])
    xm, um = traj.sample(mids)
    np.testing.assert_allclose(um, traj.u_mid, atol=1e-12)
    f_mid = np.array([rhs(x, u) for x, u in zip(xm, um, strict=True)])
    np.testing.assert_allclose(traj.sample_xdot(mids), f_mid, atol=1e-6)


def test_task1_boundary_conditions(task1_plan):
    traj = task1_plan.trajectory
    spec = get_task("task1")
    np.testing.assert_allclose(traj.x[0], spec.state(spec.planned_start), atol=1e-12)
    np.testing.assert_allclose(traj.x[-1], spec.state(spec.target), atol=1e-12)
    assert traj.t0 == 0.0 and traj.t_final == pytest.approx(task1_plan.arrival_time_s)


def test_open_loop_integration_converges(task1_plan):
    traj = task1_plan.trajectory
    t1, x1 = open_loop_rollout(traj, dt=1e-3)
    _, x2 = open_loop_rollout(traj, dt=5e-4)
    # RK4 at 1 ms (steps aligned with the knots) resolves the planning model: halving the
    # step changes the open-loop end state by far less than the plan's deviation
    assert np.max(np.abs(x1[-1] - x2[-1])) < 1e-8
    dev = np.linalg.norm(x1[:, :2] - traj.sample(t1)[0][:, :2], axis=1).max()
    assert dev == pytest.approx(task1_plan.feasibility.max_position_deviation_m, rel=1e-9)


def test_open_loop_is_exact_for_a_polynomial_motion():
    """Constant thrust above hover, level: v_z = a t, p_z = a t^2 / 2 are represented
    exactly by the cubic and integrated exactly by RK4, so the deviation is round-off."""
    p = QuadrotorParams()
    u = np.array([3.0, 3.0])
    a = 6.0 / p.mass - p.gravity
    t = np.linspace(0.0, 2.0, 9)
    x = np.zeros((9, 6))
    x[:, 0], x[:, 1], x[:, 4] = 1.0, 1.0 + 0.5 * a * t**2, a * t
    xdot = np.zeros((9, 6))
    xdot[:, 1], xdot[:, 4] = a * t, a
    traj = Trajectory(t=t, x=x, u=np.tile(u, (9, 1)), xdot=xdot, u_mid=np.tile(u, (8, 1)))
    report = check_plan(traj, margin=0.0)
    assert report.max_state_deviation < 1e-10
    # v_z = a t reaches 2.8 m/s > 1: the dense bound check sees the excursion
    assert report.state_bound_excess[4] == pytest.approx(a * 2.0 - 1.0, rel=1e-9)
    assert not report.bounds_ok


# ------------------------------------------ every committed plan passes the checks
@pytest.fixture(scope="module")
def committed_results():
    store = committed_cache()
    out = {}
    for task, margin in COMMITTED_PLANS:
        spec = get_task(task)
        key = plan_key(spec.planned_start, spec.target, None, PlannerSettings(margin=margin))
        out[(task, margin)] = store.get(key)
    return out


def test_committed_plans_are_current(committed_results):
    missing = [k for k, v in committed_results.items() if v is None]
    assert not missing, (f"committed plans missing or stale: {missing}; run "
                         "python -m decm_mj.planning.cache --rebuild-committed")


@pytest.mark.parametrize("entry", COMMITTED_PLANS, ids=[f"{t}-{m}" for t, m in COMMITTED_PLANS])
def test_committed_plan_passes_the_independent_checks(entry, committed_results):
    result = committed_results[entry]
    if result is None:
        pytest.fail(f"no committed plan for {entry}")
    task, margin_name = entry
    margin = resolve_margin(margin_name)
    traj = result.trajectory
    spec = get_task(task)
    np.testing.assert_allclose(traj.x[0, :2], spec.planned_start, atol=1e-12)
    np.testing.assert_allclose(traj.x[-1, :2], spec.target, atol=1e-12)
    assert 8.0 - BOUND_TOL <= traj.t_final <= 18.0 + BOUND_TOL
    _, x, u = traj.dense(1e-3)
    # clearance from each obstacle at the 1 ms resampling, by the geometry module
    clearance = check_path(x[:, :2])
    assert clearance.min_clearance >= margin - CLEARANCE_SHORTFALL, clearance
    # bounds at the dense resampling
    assert np.all(STATE_SET.contains(x, tol=BOUND_TOL))
    assert np.all(input_set().contains(u, tol=BOUND_TOL))
    # open loop under u* stays within 5 cm of x*
    t_ol, x_ol = open_loop_rollout(traj)
    dev = np.linalg.norm(x_ol[:, :2] - traj.sample(t_ol)[0][:, :2], axis=1)
    assert dev.max() < OPEN_LOOP_POSITION_TOL
    # the stored report agrees with this recomputation
    assert result.feasibility.max_position_deviation_m == pytest.approx(dev.max(), rel=1e-6)
    assert result.feasibility.clearance_ok and result.feasibility.bounds_ok


def test_body_margin_keeps_the_rotor_arms_clear(committed_results):
    """With the body margin the vehicle rectangle clears every obstacle by at least the
    tube (minus the dense tolerance); with the paper's point margin it need not."""
    for (task, margin), result in committed_results.items():
        _, x, _ = result.trajectory.dense(1e-3)
        worst = min(float(np.min(rectangle_circle_distance(
            x[:, :3], VEHICLE.half_length, VEHICLE.half_height, o.center, o.radius)))
            for o in OBSTACLES)
        assert worst == pytest.approx(result.feasibility.min_vehicle_clearance_m, abs=1e-12)
        if margin == "body":
            assert worst >= TRACKING_TUBE - CLEARANCE_SHORTFALL, (task, worst)
    paper_worst = committed_results[("task1", "paper")].feasibility.min_vehicle_clearance_m
    assert paper_worst < 0.02  # a rotor arm grazes (or enters) obstacle 2


# ---------------------------------------------------------------- learned models
def test_plan_with_the_true_disturbance():
    model = PaperDisturbanceModel(-1.0)
    r = plan_task("task1", model)
    traj = r.trajectory
    rhs = planning_rhs(model)
    mids = 0.5 * (traj.t[:-1] + traj.t[1:])
    xm, um = traj.sample(mids)
    f_mid = np.array([rhs(x, u) for x, u in zip(xm, um, strict=True)])
    np.testing.assert_allclose(traj.sample_xdot(mids), f_mid, atol=1e-6)
    # the nominal dynamics do not satisfy these conditions: the model was really used
    f_nominal = np.array([planning_rhs(None)(x, u) for x, u in zip(xm, um, strict=True)])
    assert np.max(np.abs(traj.sample_xdot(mids) - f_nominal)) > 1e-2
    assert r.model == "paper-disturbance(sign=-1)"
    assert r.feasibility.clearance_ok and r.feasibility.bounds_ok


def test_plan_with_a_network_model(capfd):
    model = _small_mlp(2)
    r = plan_task("task3", model)
    traj = r.trajectory
    f_knots = np.array([planning_rhs(model)(x, u) for x, u in zip(traj.x, traj.u,
                                                                  strict=True)])
    np.testing.assert_allclose(traj.xdot, f_knots, atol=1e-10)
    # the goal is held by hover - d_hat(goal)
    x_goal = traj.x[-1]
    np.testing.assert_allclose(r.feasibility.hold_input_N,
                               QuadrotorParams().hover_thrust - model(x_goal), atol=1e-12)
    out, err = capfd.readouterr()
    assert out == "" and err == "", "Ipopt or casadi printed something"


class _SingleStateModel:
    """A model whose casadi expression accepts one state (6, 1) only."""

    def __init__(self, inner):
        self.inner = inner

    def casadi_expression(self, x_sym):
        if x_sym.shape != (6, 1):
            raise ValueError(f"one state only, got {x_sym.shape}")
        return self.inner.casadi_expression(x_sym)

    def __call__(self, x):
        return self.inner(x)

    def fingerprint(self):
        return "single-" + self.inner.fingerprint()


def test_single_state_models_are_mapped_over_the_points():
    inner = _small_mlp(4)
    batched = plan_task("task3", inner)
    mapped = plan_task("task3", _SingleStateModel(inner))
    assert mapped.cost_J == pytest.approx(batched.cost_J, rel=1e-9)
    np.testing.assert_allclose(mapped.trajectory.x, batched.trajectory.x, atol=1e-7)


def test_the_learners_exported_model_fits_the_planning_model():
    from decm_mj.learning.export import ExportedMLP

    ref = _small_mlp(5)
    # the same function without input normalization: fold shift and scale into layer 0
    scale = np.asarray(ref.input_scale)
    w0 = ref.weights[0] / scale
    b0 = ref.biases[0] - w0 @ np.asarray(ref.input_shift)
    weights = (w0, *ref.weights[1:-1], ref.output_scale * ref.weights[-1])
    biases = (b0, *ref.biases[1:-1], ref.output_scale * ref.biases[-1])
    exported = ExportedMLP(weights, biases, "softplus")
    x = _random_states(25)
    u = RNG.uniform(0, 7, size=(25, 2))
    np.testing.assert_allclose(exported(x), ref(x), atol=1e-12)
    expected = PlanarQuadrotor().xdot(x, u, ref(x))
    np.testing.assert_allclose(_casadi_rhs(exported, x, u), expected, atol=1e-10)
    # the plan command's adapter keeps the function and batches its expression
    adapted = as_network_model(exported, "poor")
    assert isinstance(adapted, MLPDisturbanceModel)
    np.testing.assert_allclose(adapted(x), ref(x), atol=1e-12)
    np.testing.assert_allclose(_casadi_rhs(adapted, x, u), expected, atol=1e-10)


# ------------------------------------------------------------------- tightening
def test_paper_tightening_is_reported_infeasible():
    tight = InputTightening("paper")
    box = tight.apply(input_set())
    np.testing.assert_allclose(box.lo, 2.5 * math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(box.hi, 1.5 * 0.486 * 9.81 - 2.5 * math.sqrt(2), rtol=1e-12)
    assert box.lo[0] == pytest.approx(3.536, abs=1e-3)
    assert box.hi[0] == pytest.approx(3.616, abs=1e-3)
    with pytest.raises(InfeasibleSettingsError, match="excludes the input"):
        plan_task("task1", settings=PlannerSettings(tightening=tight))
    with pytest.raises(InfeasibleSettingsError, match="empty"):
        InputTightening("paper", feedback_budget=1.0).apply(input_set())


def test_fixed_margin_tightening_holds_at_the_dense_resampling():
    s = PlannerSettings(tightening=InputTightening("margin", margin=1.0))
    r = plan_task("task3", settings=s)
    _, _, u = r.trajectory.dense(1e-3)
    assert u.min() >= 1.0 - BOUND_TOL
    assert u.max() <= 1.5 * 0.486 * 9.81 - 1.0 + BOUND_TOL


def test_hold_end_inputs_make_the_ends_equilibria():
    r = plan_task("task3", settings=PlannerSettings(end_inputs="hold"))
    traj = r.trajectory
    hover = QuadrotorParams().hover_thrust
    np.testing.assert_allclose(traj.u[[0, -1]], hover, atol=1e-8)
    # at rest, level and at hover thrust the state does not move: zero slope at both ends
    np.testing.assert_allclose(traj.xdot[[0, -1]], 0.0, atol=1e-8)
    # so the reference held outside [0, T] is consistent with the dynamics
    x_after, u_after = traj.sample(np.array([traj.t_final + 1.0]))
    np.testing.assert_allclose(planning_rhs(None)(x_after[0], u_after[0]), 0.0, atol=1e-8)


# --------------------------------------------------------------------- bad input
def test_start_or_goal_inside_an_obstacle_or_its_margin():
    with pytest.raises(ValueError, match=r"start .* inside obstacle3"):
        plan_trajectory((5.0, 3.0), (8.0, 10.0))
    edge = (3.1, 6.0 + 0.6 + 0.1)  # outside the circle, inside the body margin
    assert point_clearance(np.array(edge))[0] > 0
    with pytest.raises(ValueError, match=r"goal .* within the margin of obstacle1"):
        plan_trajectory((2.0, 0.0), edge)
    # the paper's 0.2 m margin admits that goal but not one 0.15 m from the circle
    with pytest.raises(ValueError, match=r"clearance 0\.1500 m < margin 0\.2000 m"):
        plan_trajectory((2.0, 0.0), (3.1, 6.75), settings=PlannerSettings(margin="paper"))


def test_out_of_X_and_malformed_positions():
    with pytest.raises(ValueError, match=r"p_x = 16 not in \[0, 15\]"):
        plan_trajectory((16.0, 1.0), (8.0, 10.0))
    with pytest.raises(ValueError, match="finite position"):
        plan_trajectory((1.0, 2.0, 3.0), (8.0, 10.0))


def test_infeasible_horizon_bounds():
    with pytest.raises(InfeasibleSettingsError, match="t_max = 3 s is infeasible"):
        plan_task("task1", settings=PlannerSettings(t_min=2.0, t_max=3.0))
    with pytest.raises(InfeasibleSettingsError, match="t_min <= t_max"):
        PlannerSettings(t_min=10.0, t_max=8.0)


def test_a_fresh_process_plans_silently():
    """Ipopt prints its banner once per process: check the first solve of a new process."""
    code = ("from decm_mj.planning.planner import plan_task; "
            "r = plan_task('task3'); assert r.status == 'Solve_Succeeded'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""


def test_ipopt_failure_raises_with_its_status():
    with pytest.raises(PlanningError) as info:
        plan_task("task1", settings=PlannerSettings(max_iter=3))
    assert info.value.status == "Maximum_Iterations_Exceeded"
    assert "Maximum_Iterations_Exceeded" in str(info.value)


def test_settings_validation():
    with pytest.raises(ValueError, match="segments"):
        PlannerSettings(segments=1)
    with pytest.raises(ValueError, match="obstacle_fractions"):
        PlannerSettings(obstacle_fractions=(0.0,))
    with pytest.raises(ValueError, match="tightening"):
        InputTightening("loose")
    with pytest.raises(ValueError, match="end_inputs"):
        PlannerSettings(end_inputs="hover")


# ------------------------------------------------------------------------ cache
def test_plan_key_depends_on_every_input():
    s = PlannerSettings()
    base = plan_key((2, 0), (8, 10), None, s)
    assert base == plan_key((2.0, 0.0), (8.0, 10.0), ZeroModel(), PlannerSettings())
    others = {
        plan_key((2, 0), (8, 9), None, s),
        plan_key((2, 0), (8, 10), PaperDisturbanceModel(), s),
        plan_key((2, 0), (8, 10), None, PlannerSettings(margin="paper")),
        plan_key((2, 0), (8, 10), None, PlannerSettings(segments=61)),
        plan_key((2, 0), (8, 10), None, s, QuadrotorParams(mass=0.5)),
    }
    assert base not in others and len(others) == 5


def test_cache_round_trip_and_hit(tmp_path, task1_plan, monkeypatch):
    store = PlanCache((tmp_path,), tmp_path)
    spec = get_task("task1")
    key = plan_key(spec.planned_start, spec.target, None, task1_plan.settings)
    path = store.put(key, task1_plan, "task1-none-body")
    assert path.with_suffix(".json").exists()
    back, back_key = load_plan(path)
    assert back_key == key
    for name, arr in task1_plan.trajectory.arrays().items():
        np.testing.assert_array_equal(getattr(back.trajectory, name), arr)
    assert back.summary() == task1_plan.summary()

    def no_planning(*args, **kwargs):
        raise AssertionError("planned although the cache holds the plan")

    monkeypatch.setattr(plan_cache, "plan_trajectory", no_planning)
    result, hit_key, hit = cached_plan("task1", cache=store)
    assert hit and hit_key == key and result.cost_J == task1_plan.cost_J
    # a key whose 16-character prefix matches but whose full key differs is not a hit
    assert store.find(key[:16] + "0" * 48) is None


def test_save_plan_rejects_plain_trajectories(tmp_path, task1_plan):
    task1_plan.trajectory.save(tmp_path / "t.npz")
    with pytest.raises(ValueError, match="not a plan file"):
        load_plan(tmp_path / "t.npz")
    save_plan(tmp_path / "p.npz", task1_plan, "k")
    assert load_plan(tmp_path / "p.npz")[1] == "k"


# ---------------------------------------------------------------- plan command
def test_plan_command_writes_the_contract_files(tmp_path, monkeypatch):
    monkeypatch.setenv("DECM_MJ_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "plan"
    result = plan_command("task1", "none", out)  # served by the committed cache
    with np.load(out / "plan.npz") as z:
        assert set(z.files) == {"t", "x", "u"}
        t, x, u = z["t"], z["x"], z["u"]
    assert x.shape == (t.size, 6) and u.shape == (t.size, 2)
    np.testing.assert_allclose(np.diff(t)[:-1], 1e-3, atol=1e-12)
    assert t[-1] == pytest.approx(result.arrival_time_s)
    xs, us = result.trajectory.sample(t)
    np.testing.assert_array_equal(x, xs)
    np.testing.assert_array_equal(u, us)
    info = json.loads((out / "plan.json").read_text())
    for field in ("cost_J", "arrival_time_s", "status", "solve_time_s", "clearance_margin_m",
                  "learning", "feasibility"):
        assert field in info
    assert info["learning"] == "none" and info["cache_hit"] is True
    assert info["clearance_margin_m"] == pytest.approx(BODY_MARGIN)
    assert info["feasibility"]["max_position_deviation_m"] < OPEN_LOOP_POSITION_TOL
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    back = Trajectory.load(out / "trajectory.npz")
    np.testing.assert_array_equal(back.x, result.trajectory.x)
    assert not (tmp_path / "cache").exists()  # a committed hit writes no user cache


def test_learning_cases_resolve():
    assert resolve_learning("none") == ("none", None)
    name, model = resolve_learning("true", 1.0)
    assert name == "true" and model.fingerprint() == "paper-disturbance(sign=+1)"
    with pytest.raises(ValueError, match="unknown learning case"):
        resolve_learning("excellent")


# ------------------------------------------------------------------ state margin
def test_a_fresh_default_plan_is_bitwise_the_committed_one(task1_plan, committed_results):
    """The planner's transcription is deterministic: replanning task1 with the defaults
    reproduces the committed plan's arrays exactly (not only its cost)."""
    committed = committed_results[("task1", "body")]
    for name, arr in committed.trajectory.arrays().items():
        np.testing.assert_array_equal(getattr(task1_plan.trajectory, name), arr, err_msg=name)
    assert task1_plan.cost_J == committed.cost_J


def test_state_margin_validation():
    assert PlannerSettings().state_margin == 0.0
    assert PlannerSettings(state_margin=0.25).state_margin == 0.25
    for bad in (-0.01, 0.5, 0.7, float("nan"), float("inf"), True, "0.1", None):
        with pytest.raises(ValueError, match="state margin"):
            PlannerSettings(state_margin=bad)


def test_state_box_shrinks_the_attitude_and_velocity_intervals():
    assert state_box(0.0) is STATE_SET
    box = state_box(0.1)
    lo, hi = np.array(STATE_SET.lo), np.array(STATE_SET.hi)
    width = hi - lo
    np.testing.assert_array_equal(box.lo[:2], lo[:2])   # positions keep their bounds
    np.testing.assert_array_equal(box.hi[:2], hi[:2])
    np.testing.assert_allclose(box.lo[2:], lo[2:] + 0.1 * width[2:], rtol=0, atol=1e-15)
    np.testing.assert_allclose(box.hi[2:], hi[2:] - 0.1 * width[2:], rtol=0, atol=1e-15)
    assert box.hi[4] == pytest.approx(0.8) and box.hi[3] == pytest.approx(1.6)


def test_state_margin_has_its_own_plan_key():
    spec = get_task("task1")
    base = plan_key(spec.planned_start, spec.target, None, PlannerSettings())
    zero = plan_key(spec.planned_start, spec.target, None, PlannerSettings(state_margin=0.0))
    keys = {plan_key(spec.planned_start, spec.target, None, PlannerSettings(state_margin=f))
            for f in (0.05, 0.1)}
    assert zero == base and base not in keys and len(keys) == 2


@pytest.fixture(scope="module")
def task1_margin_plan():
    return plan_task("task1", settings=PlannerSettings(state_margin=0.1))


def test_plan_with_a_state_margin_stays_in_the_shrunk_box(task1_margin_plan, task1_plan):
    r = task1_margin_plan
    assert r.status == "Solve_Succeeded"
    box = state_box(0.1)
    # Tolerance: Ipopt relaxes every bound by its bound_relax_factor (default 1e-8) times
    # max(1, |bound|); the largest bound here is pi/3. Between the knots the state is the
    # segment's Hermite cubic, which lies in the convex hull of the Bezier control points
    # that the planner bounds (hull_bounds), so the 1 ms samples obey the same tolerance.
    tol = 1e-8 * max(1.0, float(np.max(np.abs(np.r_[box.lo[2:], box.hi[2:]])))) + 1e-12
    _, xd, _ = r.trajectory.dense(1e-3)
    for name, x in (("knots", r.trajectory.x), ("1 ms samples", xd)):
        assert np.all(x >= np.asarray(box.lo) - tol), name
        assert np.all(x <= np.asarray(box.hi) + tol), name
    # the margin is active: the margin-0 plan rides the edge of X where the margin plan
    # may not go (v_z reaches +-1 m/s in the paper's plan), and the detour costs
    assert np.max(np.abs(task1_plan.trajectory.x[:, 4])) > box.hi[4] + 0.05
    assert np.max(np.abs(r.trajectory.x[:, 4])) == pytest.approx(box.hi[4], abs=1e-6)
    assert r.cost_J > task1_plan.cost_J
    # the feasibility report checks against the shrunk box, not X
    assert r.feasibility.bounds_ok and max(r.feasibility.state_bound_excess) <= tol


def test_a_state_margin_plan_round_trips_through_the_cache(tmp_path, task1_margin_plan,
                                                           monkeypatch):
    store = PlanCache((tmp_path,), tmp_path)
    s = PlannerSettings(state_margin=0.1)
    spec = get_task("task1")
    key = plan_key(spec.planned_start, spec.target, None, s)
    store.put(key, task1_margin_plan, "task1-none-body-sm")
    monkeypatch.setattr(plan_cache, "plan_trajectory", None)  # a miss would fail
    back, hit_key, hit = cached_plan("task1", settings=s, cache=store)
    assert hit and hit_key == key and back.settings == s
    assert back.cost_J == task1_margin_plan.cost_J


# --------------------------------------------------------------------- slow sweep
@pytest.mark.slow
@pytest.mark.parametrize("task", [t.name for t in NAVIGATION_TASKS + EXPLORATION_TASKS])
def test_every_task_replans_like_the_committed_plan(task, committed_results):
    r = plan_task(task)
    ref = committed_results[(task, "body")]
    assert r.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert r.cost_J == pytest.approx(ref.cost_J, rel=1e-6)
    assert r.feasibility.clearance_ok and r.feasibility.bounds_ok
    assert r.feasibility.max_position_deviation_m < OPEN_LOOP_POSITION_TOL
