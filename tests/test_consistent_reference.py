"""The consistent reference (decm_mj.planning.consistent) and the reference defect
(decm_mj.dynamics.defect): the flown reference is a trajectory of the controller's model."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from decm_mj.controllers.hover import hover_lqr_gain
from decm_mj.dynamics.defect import (
    metric_norm,
    reference_defect,
    unmatched_defect,
    unmatched_projector,
)
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.learning.export import ExportedMLP
from decm_mj.params import input_set
from decm_mj.planning.cache import PlanCache, cached_plan
from decm_mj.planning.consistent import (
    ConsistencySettings,
    ConsistentReference,
    consistent_reference,
    flight_reference,
    make_consistent_reference,
    reference_key,
    sample_grid,
)
from decm_mj.planning.reference import HeldReference, climb_and_turn_reference, held_at_goal


@pytest.fixture(scope="module")
def plans():
    return {t: cached_plan(t)[0].trajectory for t in ("task1", "task3")}


@pytest.fixture(scope="module")
def consistent(plans):
    return {t: make_consistent_reference(p) for t, p in plans.items()}


def _interval_points(t: np.ndarray) -> np.ndarray:
    """Midpoints and quarter points of the sample intervals (where interpolation errs most)."""
    return np.concatenate([t[:-1] + f * np.diff(t) for f in (0.25, 0.5, 0.75)])


def _max_norm(e: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(e, axis=1)))


# ----------------------------------------------------------------------------- the defect
def test_the_projection_removes_exactly_the_matched_rows():
    P = unmatched_projector()
    np.testing.assert_allclose(P, np.diag([1.0, 1, 1, 1, 0, 0]), atol=1e-15)
    B = PlanarQuadrotor().B_const
    np.testing.assert_allclose(P @ B, 0.0, atol=16 * np.finfo(float).eps * np.abs(B).max())


def test_a_reference_without_its_derivative_is_refused():
    class NoDerivative:
        t0, t_final = 0.0, 1.0

        def sample(self, t):
            return np.zeros((len(t), 6)), np.zeros((len(t), 2))

    with pytest.raises(ValueError, match="sample_xdot"):
        reference_defect(NoDerivative(), np.array([0.5]))


def test_metric_norm_is_the_weighted_norm():
    rng = np.random.default_rng(0)
    e = rng.normal(size=(5, 6))
    A = rng.normal(size=(5, 6, 6))
    M = A @ np.swapaxes(A, 1, 2)
    expected = [np.sqrt(ei @ Mi @ ei) for ei, Mi in zip(e, M, strict=True)]
    np.testing.assert_allclose(metric_norm(e, M), expected, rtol=1e-12)


def test_climb_and_turn_reference_has_only_interpolation_defect():
    """The RK4 reference of the nominal model: zero at the samples, and between them a
    defect that falls like h^3 (cubic Hermite derivative error): halving the step divides
    it by about 8."""
    coarse, fine = climb_and_turn_reference(dt=2e-3), climb_and_turn_reference(dt=1e-3)
    at_samples = reference_defect(fine, fine.t[1:-1])
    assert np.max(np.abs(at_samples)) < 1e-12
    e_coarse = _max_norm(unmatched_defect(coarse, _interval_points(coarse.t)))
    e_fine = _max_norm(unmatched_defect(fine, _interval_points(fine.t)))
    assert e_coarse / e_fine > 5.0, (e_coarse, e_fine)
    assert e_fine < 1e-6


def test_the_raw_plan_has_a_large_end_of_plan_defect(plans, consistent):
    """The collocation interpolant fails the dynamics in the plan's last second by far more
    than the consistent reference's interpolation error anywhere."""
    for task, plan in plans.items():
        raw = held_at_goal(plan)
        t_end = np.linspace(plan.t_final - 1.0, plan.t_final, 20001)
        raw_end = _max_norm(unmatched_defect(raw, t_end))
        t_all = np.linspace(0.0, consistent[task].t_end + 1.0, 100001)
        ours = _max_norm(unmatched_defect(consistent[task], t_all))
        assert raw_end > 1e-3 and ours < 1e-3 * raw_end, (task, raw_end, ours)


# ----------------------------------------------------------------- the consistent reference
def test_the_consistent_reference_is_a_trajectory_to_interpolation_error(consistent):
    """Zero defect at the samples (the stored derivative is F_l's); between them it falls
    like h^3 with the sample step, on every row (matched ones too: the input is a cubic
    Hermite with the feedback law's own derivative)."""
    plan = cached_plan("task3")[0].trajectory
    ref = consistent["task3"]
    for part in (ref.plan_part, ref.hold_part):
        e = reference_defect(ref, part.t[1:-1])
        assert np.max(np.abs(e)) < 1e-9
    coarse = make_consistent_reference(plan, settings=ConsistencySettings(sample_dt=2e-3))
    pts_c = _interval_points(coarse.plan_part.t)
    pts_f = _interval_points(ref.plan_part.t)
    for defect in (unmatched_defect, reference_defect):
        e_c, e_f = _max_norm(defect(coarse, pts_c)), _max_norm(defect(ref, pts_f))
        assert e_c / e_f > 5.0, (defect.__name__, e_c, e_f)
    assert ref.info["unmatched_defect_max"] == pytest.approx(
        np.max(np.abs(unmatched_defect(ref, np.concatenate(
            [pts_f, _interval_points(ref.hold_part.t)])))), rel=1e-12)


def test_finite_differences_agree_with_sample_xdot(consistent):
    """Central differences of sample() match sample_xdot() away from the input's jump at
    the arrival time (central-difference error eps^2 |x'''| / 6 plus rounding / eps)."""
    climb = climb_and_turn_reference()
    rng = np.random.default_rng(1)
    eps = 1e-6
    for ref in (consistent["task1"], consistent["task3"], climb):
        end = getattr(ref, "t_end", ref.t_final)
        t = np.sort(rng.uniform(ref.t0 + 0.01, end - 0.01, 400))
        if isinstance(ref, ConsistentReference):
            t = t[np.abs(t - ref.t_final) > 10 * eps]
        fd = (ref.sample(t + eps)[0] - ref.sample(t - eps)[0]) / (2 * eps)
        np.testing.assert_allclose(fd, ref.sample_xdot(t), atol=1e-6)


def test_an_independent_integrator_gives_the_same_trajectory(plans, consistent):
    """scipy's DOP853 on the same closed loop, x' = f + B (u_p + K (x_p - x)), reproduces the
    samples of the first 2 s of task 1 (RK4 at 0.25 ms is accurate to about 1e-12)."""
    plan, ref = plans["task1"], consistent["task1"]
    model, K = PlanarQuadrotor(), hover_lqr_gain()

    def rate(t, x):
        xp, up = plan.sample(t)
        return model.xdot(x, up + K @ (xp - x))

    t = ref.plan_part.t[ref.plan_part.t <= 2.0]
    sol = solve_ivp(rate, (0.0, t[-1]), plan.x[0], method="DOP853", t_eval=t, rtol=1e-12,
                    atol=1e-12)
    np.testing.assert_allclose(sol.y.T, ref.plan_part.x[:t.size], atol=1e-8)


def test_it_stays_near_the_plan_and_keeps_the_plans_start_and_goal(plans, consistent):
    for task, plan in plans.items():
        ref = consistent[task]
        x = ref.sample(ref.plan_part.t)[0]
        xp = plan.sample(ref.plan_part.t)[0]
        np.testing.assert_array_equal(x[0], plan.x[0])
        shift = np.max(np.hypot(*(x[:, :2] - xp[:, :2]).T))
        assert shift == pytest.approx(ref.info["position_shift_max_m"], rel=1e-12)
        assert shift < 5e-3  # the hover LQR keeps it within millimetres
        assert ref.t_final == plan.t_final and ref.t_end > ref.t_final
        # past the settling the goal itself, at rest, with the equilibrium input
        late = np.array([ref.t_end + 0.5, ref.t_end + 100.0])
        xl, ul = ref.sample(late)
        np.testing.assert_array_equal(xl, np.tile(plan.x[-1], (2, 1)))
        np.testing.assert_array_equal(ul, np.tile(PlanarQuadrotor().hover_input(), (2, 1)))
        np.testing.assert_array_equal(ref.sample_xdot(late), 0.0)
        # the jump onto the held goal is the settling residual
        assert np.max(np.abs(ref.sample(ref.t_end)[0] - plan.x[-1])) <= 1e-9
        # the state is continuous at the arrival time (the input may jump there)
        below, above = ref.sample(np.array([ref.t_final - 1e-9, ref.t_final + 1e-9]))[0]
        assert np.max(np.abs(above - below)) < 1e-7


def test_inputs_outside_U_are_clipped_and_counted_or_refused(plans, consistent):
    """Task 1's plan brakes to u* = 0 N at its end: the feedback pushes below 0 there."""
    ref = consistent["task1"]
    U = input_set()
    u = np.concatenate([ref.plan_part.u, ref.hold_part.u])
    assert np.all(U.contains(u))
    assert ref.info["input_clipped_intervals"] > 0 and ref.info["input_excess_max_N"] > 0
    assert ref.info["input_min_N"] == 0.0
    # still a trajectory of the model where clipped (the clipped input is the one integrated)
    assert np.max(np.abs(reference_defect(ref, ref.plan_part.t[-50:-1]))) < 1e-9
    with pytest.raises(ValueError, match=r"leaves U by .* N near t = "):
        make_consistent_reference(plans["task1"],
                                  settings=ConsistencySettings(input_limit="error"))
    assert consistent["task3"].info["input_clipped_intervals"] == 0


def test_the_learned_model_is_the_one_integrated(plans):
    """With a learned model the reference is a trajectory of F_l = f + B (u + d_hat), not of
    the nominal model (a small MLP with a large output, so that the difference shows)."""
    rng = np.random.default_rng(2)
    mlp = ExportedMLP(weights=(rng.normal(size=(8, 4)) * 0.3, rng.normal(size=(2, 8)) * 0.3),
                      biases=(rng.normal(size=8) * 0.1, np.array([0.2, -0.1])),
                      activation="tanh", meta={"name": "test"})
    plan = plans["task3"]
    ref = make_consistent_reference(plan, mlp)
    t = _interval_points(ref.plan_part.t)[::7]
    assert _max_norm(reference_defect(ref, t, mlp)) < 1e-5
    assert _max_norm(reference_defect(ref, t, None)) > 1e-2
    np.testing.assert_allclose(ref.u_eq, PlanarQuadrotor().hover_input()
                               - mlp(plan.x[-1][None])[0], rtol=0, atol=1e-15)


def test_the_grid_keeps_the_knots():
    knots = np.array([0.0, 0.3, 0.31, 1.0])
    t, seg = sample_grid(knots, 0.1)
    assert set(knots) <= set(t) and np.all(np.diff(t) <= 0.1 + 1e-15)
    assert seg.size == t.size - 1 and np.all(t[:-1][seg == 1] >= 0.3)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="input_limit"):
        ConsistencySettings(input_limit="clip")
    with pytest.raises(ValueError, match="sample_dt"):
        ConsistencySettings(sample_dt=0.0)
    with pytest.raises(ValueError, match="rk4_substeps"):
        ConsistencySettings(rk4_substeps=0)
    with pytest.raises(ValueError, match="unknown reference 'raw'"):
        flight_reference(cached_plan("task3")[0].trajectory, "raw")


# -------------------------------------------------------------------------------- cache
def test_cached_once_per_plan_and_keyed_by_how_it_is_made(tmp_path, plans, consistent):
    cache = PlanCache((tmp_path,), tmp_path)
    plan = plans["task3"]
    ref, hit = consistent_reference(plan, cache=cache)
    assert not hit and ref.key == reference_key(plan)
    again, hit = consistent_reference(plan, cache=cache)
    assert hit
    for name, a in ref.arrays().items():
        np.testing.assert_array_equal(again.arrays()[name], a, err_msg=name)
    assert again.info == json.loads(json.dumps(ref.info))
    t = np.linspace(0, ref.t_end, 777)
    np.testing.assert_array_equal(again.sample(t)[0], ref.sample(t)[0])
    keys = {reference_key(plan),
            reference_key(plan, settings=ConsistencySettings(q=(8, 8, 1, 1, 1, 0.5))),
            reference_key(plan, settings=ConsistencySettings(rk4_substeps=8)),
            reference_key(plan, settings=ConsistencySettings(sample_dt=5e-4)),
            reference_key(plans["task1"]),
            reference_key(plan, ExportedMLP.zero())}
    assert len(keys) == 6
    import decm_mj.planning.consistent as module

    old = module.CONSISTENT_VERSION
    try:
        module.CONSISTENT_VERSION = old + 1
        assert reference_key(plan) != ref.key
    finally:
        module.CONSISTENT_VERSION = old
    # a file whose key does not match is not returned
    path = tmp_path / f"consistent-{ref.key[:16]}.npz"
    assert path.is_file() and path.with_suffix(".json").is_file()
    other = reference_key(plan, settings=ConsistencySettings(settle_tol=1e-8))
    assert module.find_reference(other, (tmp_path,)) is None


def test_flight_reference_kinds(plans):
    plan = plans["task3"]
    assert isinstance(flight_reference(plan, "plan"), HeldReference)
    ref = flight_reference(plan)
    assert isinstance(ref, ConsistentReference) and ref.key


def test_sampled_reference_with_input_slopes_is_cubic_in_the_input():
    """Given udot (per sample or per interval end), the input is the cubic Hermite with those
    slopes (exact for a cubic), and sample_one agrees with sample."""
    from decm_mj.planning.reference import SampledReference

    t = np.linspace(0.0, 1.0, 11)
    x = np.zeros((t.size, 6))
    cubic = np.stack([t**3 - t, 2 * t**2 + 1], axis=1)
    slope = np.stack([3 * t**2 - 1, 4 * t], axis=1)
    per_interval = np.stack([slope[:-1], slope[1:]], axis=1)
    tq = np.linspace(0.0, 1.0, 97)
    expected = np.stack([tq**3 - tq, 2 * tq**2 + 1], axis=1)
    for udot in (slope, per_interval):
        ref = SampledReference(t, x, cubic, xdot=np.zeros_like(x), udot=udot)
        np.testing.assert_allclose(ref.sample(tq)[1], expected, atol=1e-14)
        for tt in tq[1:-1]:
            np.testing.assert_allclose(ref.sample_one(float(tt))[1], ref.sample(tt)[1][0],
                                       atol=1e-14)
    linear = SampledReference(t, x, cubic, xdot=np.zeros_like(x))
    assert np.max(np.abs(linear.sample(tq)[1] - expected)) > 1e-3
    with pytest.raises(ValueError, match="udot"):
        SampledReference(t, x, cubic, xdot=np.zeros_like(x), udot=slope[:-1])


# ------------------------------------------------------------------- every flight uses it
def test_a_flight_flies_the_consistent_reference_unless_asked_for_the_plan():
    from decm_mj.experiments.flight import run_flight
    from decm_mj.experiments.flight_summary import flight_summary
    from decm_mj.experiments.settings import RunSettings

    short = {"task": "task3", "duration": 0.02, "controller": "lqr"}
    ours = run_flight(RunSettings(**short))
    raw = run_flight(RunSettings(**short, reference="plan"))
    assert isinstance(ours.reference, ConsistentReference)
    assert isinstance(raw.reference, HeldReference)
    s_ours, s_raw = flight_summary(ours), flight_summary(raw)
    assert s_ours["reference"] == "consistent" and s_raw["reference"] == "plan"
    assert s_raw["consistent_reference"] is None
    assert s_raw["provenance"]["reference_key"] is None
    assert s_ours["provenance"]["reference_key"] == ours.reference.key
    block = s_ours["consistent_reference"]
    assert block["method"] == "closed-loop-lqr"
    assert block["position_shift_max_m"] == ours.reference.info["position_shift_max_m"]
    np.testing.assert_array_equal(ours.rollout.x_ref[0], ours.reference.sample(0.0)[0])
    with pytest.raises(ValueError, match="unknown reference 'raw'"):
        RunSettings(reference="raw")  # a choice: checked by the value alone


def test_the_suite_tracks_the_consistent_reference_by_default():
    from decm_mj.params import get_task
    from decm_mj.suite.quad2d import make_environment

    spec = get_task("task3")
    assert isinstance(make_environment(spec).task.reference, ConsistentReference)
    assert isinstance(make_environment(spec, reference="plan").task.reference, HeldReference)
    with pytest.raises(ValueError, match="'consistent', 'plan', 'straight'"):
        make_environment(spec, reference="raw")


def test_campaigns_prepare_and_ship_the_consistent_reference(tmp_path, monkeypatch):
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings
    from decm_mj.experiments.store.executors import PoolExecutor
    from decm_mj.experiments.store.plans import driver_plan_files, prepare_plans
    from decm_mj.experiments.store.worker import plan_job

    monkeypatch.setenv("DECM_MJ_CACHE_DIR", str(tmp_path / "cache"))
    flights = [resolve(RunSettings(task="task3"))]
    assert not any(n.startswith("consistent-") for n in driver_plan_files(flights))
    first = plan_job(flights[0].plan_request)
    assert first["status"] == "ok" and first["hit"] and not first["reference_hit"]
    assert plan_job(flights[0].plan_request)["reference_hit"]
    names = sorted(driver_plan_files(flights))
    assert len(names) == 2 and names[0].startswith("consistent-")
    assert prepare_plans(flights, PoolExecutor(1))[0]["reference_hit"]
    # the plan's own reference needs no consistent reference
    plan_only = [resolve(RunSettings(task="task3", reference="plan"))]
    assert [n.startswith("consistent-") for n in driver_plan_files(plan_only)] == [False]
