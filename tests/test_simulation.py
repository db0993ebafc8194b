"""The closed-loop simulation: tracking, backends, determinism, delay, failures, summary,
and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.controllers.hover import LqrController
from decm_mj.dynamics.disturbance import ConstantDisturbance, PaperDisturbance
from decm_mj.params import QuadrotorParams
from decm_mj.planning.reference import (
    climb_and_turn_path,
    climb_and_turn_reference,
    hover_reference,
)
from decm_mj.simulation.collision import CollisionAudit
from decm_mj.simulation.delay import InputDelayBuffer
from decm_mj.simulation.loop import simulate
from decm_mj.simulation.mjcf import PlantMismatch, compile_model
from decm_mj.simulation.rollout import Rollout
from decm_mj.types import ControlOutput

P = QuadrotorParams()
HOVER = 0.5 * P.mass * P.gravity
REST = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def reference():
    return climb_and_turn_reference()


class Scripted:
    """A controller returning u(t) and optional diagnostics; records what it saw."""

    name = "scripted"

    def __init__(self, u=lambda t, x: (HOVER, HOVER), rate=float("nan"), **diagnostics):
        self.u, self.rate, self.diagnostics = u, rate, diagnostics
        self.seen: list[tuple[float, np.ndarray]] = []
        self.reset_args = None

    def reset(self, t0, x0, control_dt):
        self.reset_args = (t0, np.array(x0), control_dt)

    def command(self, t, x):
        self.seen.append((t, np.array(x)))
        extra = {k: (v(t, x) if callable(v) else v) for k, v in self.diagnostics.items()}
        return ControlOutput(u=np.array(self.u(t, x), float), x_ref=np.zeros(6),
                             u_ref=np.zeros(2), **extra)


class FeedForward:
    """Open loop: applies the reference input u*(t)."""

    name = "feedforward"
    rate = float("nan")

    def __init__(self, reference):
        self.reference = reference

    def reset(self, t0, x0, control_dt):
        pass

    def command(self, t, x):
        x_ref, u_ref = self.reference.sample_one(t)
        return ControlOutput(u=u_ref, x_ref=x_ref, u_ref=u_ref)


# -- the reference --------------------------------------------------------------------------

def test_reference_is_feasible_inside_X_and_in_open_space(reference):
    from decm_mj.geometry import point_clearance
    from decm_mj.params import STATE_SET, input_set

    flat_x, flat_u = climb_and_turn_path().state_and_input(reference.t)
    np.testing.assert_allclose(reference.x, flat_x, atol=1e-9)  # RK4 solution = flat map
    np.testing.assert_allclose(reference.u, flat_u, atol=1e-12)
    assert STATE_SET.contains(reference.x).all()
    assert input_set().contains(reference.u).all()
    assert point_clearance(reference.x[:, :2]).min() > 1.0
    # Hermite interpolation between samples reproduces the exact flat trajectory
    t = np.linspace(0.0, 8.0, 1001) + 3.3e-4
    np.testing.assert_allclose(reference.sample(t)[0], climb_and_turn_path().state_and_input(
        np.clip(t, 0, 8))[0], atol=1e-9)
    x_one, u_one = reference.sample_one(4.0003)
    x_vec, u_vec = reference.sample(np.array([4.0003]))
    np.testing.assert_allclose(x_one, x_vec[0], atol=1e-14)
    np.testing.assert_allclose(u_one, u_vec[0], atol=1e-14)


def test_reference_holds_its_end_values_outside_its_interval(reference):
    x, u = reference.sample(np.array([-1.0, 100.0]))
    np.testing.assert_array_equal(x, reference.x[[0, -1]])
    np.testing.assert_array_equal(u, reference.u[[0, -1]])


# -- closed loop ----------------------------------------------------------------------------

def test_lqr_tracks_the_reference_from_a_half_metre_offset(reference):
    x0 = reference.x[0].copy()
    x0[0] += 0.5
    r = simulate(LqrController(reference), reference, x0=x0)
    s = r.summary
    assert s["status"] == "ok" and not s["collided"]
    err = np.hypot(*(r.x[:, :2] - r.x_ref[:, :2]).T)
    assert err[0] == pytest.approx(0.5, abs=1e-9)
    assert err[np.searchsorted(r.t, 2.0)] < 0.25
    assert err[np.searchsorted(r.t, 4.0)] < 0.05
    assert s["final_position_error_m"] < 0.02
    assert s["max_position_error_after_1s_m"] < 0.45
    np.testing.assert_allclose(r.x_ref, reference.sample(r.t)[0], atol=1e-12)
    assert s["saturated_samples"] == 0 and s["guard_clipped_samples"] == 0
    assert s["duration_s"] == pytest.approx(8.0) and r.t[-1] == pytest.approx(8.0)


def test_ode_and_mujoco_backends_agree_on_an_open_loop_flight_within_the_integrator_error(
        reference):
    """Open-loop 2 s flight under the paper disturbance. MuJoCo's Euler step is first order:
    halving sim_dt (same control_dt) must halve its distance to the RK4 solution, and the
    Richardson extrapolation 2 x(h/2) - x(h) must be much closer still. Measured here:
    max |x_mujoco - x_ode| = 3.9e-5 m (p_z) at sim_dt = 0.2 ms, 1.8e-6 rad in phi."""
    def run(backend, h):
        return simulate(FeedForward(reference), reference, duration=2.0, sim_dt=h,
                        control_dt=2e-4, backend=backend).x

    ode = run("ode", 2e-4)
    mj_h, mj_h2 = run("mujoco", 2e-4), run("mujoco", 1e-4)
    err_h, err_h2 = np.abs(mj_h - ode).max(axis=0), np.abs(mj_h2 - ode).max(axis=0)
    assert err_h.max() < 1e-4
    significant = err_h > 1e-8
    assert significant[:5].all()
    np.testing.assert_allclose(err_h[significant] / err_h2[significant], 2.0, rtol=0.1)
    richardson = np.abs(2 * mj_h2 - mj_h - ode).max(axis=0)
    assert np.all(richardson[significant] < 0.05 * err_h[significant])


def test_same_seed_gives_identical_arrays_and_another_seed_does_not(reference):
    kw = dict(duration=0.3, start_noise=0.2, measurement_noise=0.01)

    def run(seed):
        return simulate(LqrController(reference), reference, seed=seed, **kw).arrays()

    a, b, c = run(7), run(7), run(8)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["x"], c["x"])
    offset = a["x"][0, :2] - reference.x[0, :2]
    assert np.all(np.abs(offset) <= 0.2) and np.any(offset != 0)
    rng_run = simulate(LqrController(reference), reference,
                       rng=np.random.default_rng(7), **kw).arrays()
    np.testing.assert_array_equal(rng_run["x"], a["x"])


def test_measurement_noise_reaches_only_the_controller():
    sigma = 0.05
    c = Scripted()
    r = simulate(c, x0=REST, disturbance=None, duration=0.4, seed=1, measurement_noise=sigma,
                 log_dt=2e-4)
    seen = np.array([x for _, x in c.seen])
    noise = seen[: len(r)] - r.x
    assert noise.std() == pytest.approx(sigma, rel=0.05)
    assert abs(noise.mean()) < 4 * sigma / math.sqrt(noise.size)


def test_controller_is_reset_with_the_actual_start_and_sampled_at_control_dt():
    c = Scripted()
    simulate(c, x0=REST, disturbance=None, duration=0.01, control_dt=1e-3, sim_dt=2e-4,
             log_dt=1e-3, t0=2.0, seed=3, start_noise=0.1)
    t0, x0, dt = c.reset_args
    assert t0 == 2.0 and dt == 1e-3
    np.testing.assert_array_equal(x0, c.seen[0][1])
    np.testing.assert_allclose([t for t, _ in c.seen], 2.0 + 1e-3 * np.arange(11), atol=1e-12)


# -- delay ----------------------------------------------------------------------------------

def test_delay_buffer_applies_commands_after_the_delay_and_hover_before():
    buf = InputDelayBuffer(3, (9.0, 9.0))
    out = []
    for n in range(6):
        buf.push(n, float(n), -float(n))
        out.append(buf.advance(n))
    assert out == [(9.0, 9.0)] * 3 + [(0.0, 0.0), (1.0, -1.0), (2.0, -2.0)]
    assert buf.commanded == (5.0, -5.0)


def test_delayed_run_applies_the_command_issued_delay_seconds_earlier(reference):
    delay = 0.01
    r = simulate(LqrController(reference), reference, duration=0.5, delay=delay,
                 x0=reference.x[0] + [0.2, 0, 0, 0, 0, 0])
    shift = round(delay / 2e-3)
    np.testing.assert_array_equal(r.u[:shift], HOVER)
    np.testing.assert_array_equal(r.u[shift:-1], r.u_cmd[:-1 - shift])
    assert not np.allclose(r.u, r.u_cmd)


# -- failures -------------------------------------------------------------------------------

def test_five_consecutive_geodesic_failures_end_the_run():
    converged = lambda t, x: t < 0.1 - 1e-9  # noqa: E731
    c = Scripted(geodesic_converged=converged)
    r = simulate(c, x0=REST, disturbance=None, duration=0.5)
    s = r.summary
    assert s["status"] == "controller_failed" and "geodesic" in s["reason"]
    assert s["end_time_s"] == pytest.approx(0.1 + 4 * 2e-4)
    assert s["geodesic_failures"] == 5


def test_a_non_finite_command_ends_the_run_as_a_controller_failure():
    c = Scripted(u=lambda t, x: (math.inf, HOVER) if t > 0.05 else (HOVER, HOVER))
    r = simulate(c, x0=REST, disturbance=None, duration=0.2)
    assert r.summary["status"] == "controller_failed" and "non-finite" in r.summary["reason"]
    assert r.summary["end_time_s"] == pytest.approx(0.05, abs=3e-4)


def test_exception_in_the_controller_propagates_with_the_partial_rollout():
    def u(t, x):
        if t > 0.05:
            raise KeyError("controller lost its table")
        return HOVER, HOVER

    with pytest.raises(KeyError, match="lost its table") as info:
        simulate(Scripted(u=u), x0=REST, disturbance=None, duration=0.2)
    partial = info.value.partial_rollout
    assert isinstance(partial, Rollout) and partial.summary["status"] == "error"
    assert partial.t[-1] == pytest.approx(0.05, abs=2e-3)


def audited(rollout: Rollout) -> np.ndarray:
    """The clearance of each logged state, audited afresh."""
    audit = CollisionAudit(compile_model())
    return np.array([audit.clearance(x) if np.all(np.isfinite(x[:3])) else math.nan
                     for x in rollout.x])


def test_logged_clearance_is_the_audit_of_the_logged_states():
    """The loop leaves the clearance to one batch audit at the end: the values are those
    of the logged states (bitwise), and the summary's minimum is theirs."""
    c = Scripted(u=lambda t, x: (HOVER + 0.3, HOVER + 0.3))  # climbs: the clearance changes
    r = simulate(c, x0=[3.1, 4.0, 0.0, 0.0, 0.0, 0.0], disturbance=None, duration=0.5)
    assert np.all(np.isfinite(r.clearance))
    assert r.clearance.tobytes() == audited(r).tobytes()
    assert r.summary["min_clearance_m"] == float(r.clearance.min())
    assert np.ptp(r.clearance) > 0.01


def test_partial_results_carry_the_audited_clearance():
    """After an exception (partial rollout) and after a failure (the failing state's row is
    audited at once) every logged row has its clearance."""
    def u(t, x):
        if t > 0.05:
            raise KeyError("controller lost its table")
        return HOVER + 0.3, HOVER + 0.3

    with pytest.raises(KeyError) as info:
        simulate(Scripted(u=u), x0=[3.1, 4.0, 0, 0, 0, 0], disturbance=None, duration=0.2)
    partial = info.value.partial_rollout
    assert len(partial) > 10 and partial.clearance.tobytes() == audited(partial).tobytes()
    assert partial.summary["min_clearance_m"] == float(partial.clearance.min())

    failed = simulate(Scripted(u=lambda t, x: (HOVER + 0.2, HOVER - 0.2)), x0=REST,
                      disturbance=None, duration=2.0)
    assert failed.summary["status"] == "flipped"
    assert failed.clearance.tobytes() == audited(failed).tobytes()


# -- summary --------------------------------------------------------------------------------

def test_cost_is_the_sum_of_squared_applied_inputs_plus_five_times_the_duration():
    r = simulate(Scripted(), x0=REST, disturbance=None, duration=1.0)
    assert r.summary["cost_J"] == pytest.approx(2 * HOVER ** 2 * 1.0 + 5.0, rel=1e-12)
    np.testing.assert_allclose(r.x, np.broadcast_to(REST, r.x.shape), atol=1e-12)  # hover


def test_energy_statistics_and_monitor_counts():
    lam, e0 = 0.8, 2.0
    energy = lambda t, x: e0 * 2.0 * math.exp(-2 * lam * t) if t > 0 else e0  # noqa: E731
    c = Scripted(rate=lam, energy=energy, d_est=np.zeros(2), eeb=0.1,
                 rre_satisfied=lambda t, x: round(t / 2e-4) % 2 == 0,
                 saturated=lambda t, x: abs(t - 0.02) < 1e-9)
    r = simulate(c, x0=REST, disturbance=ConstantDisturbance((0.1, 0.1)), duration=0.1)
    s = r.summary
    n = 501
    t = np.arange(n) * 2e-4
    e = np.where(t > 0, 2 * e0 * np.exp(-2 * lam * t), e0)
    assert s["control_samples"] == n
    assert s["energy_initial"] == e0
    assert s["energy_peak"] == pytest.approx(e.max())
    assert s["energy_mean"] == pytest.approx(e.mean())
    keep = (t > 0) & (np.abs(t - 0.02) > 1e-9)
    expected = (e[keep] / (e0 * (np.exp(-2 * lam * t[keep]) + 1e-4))).max()
    assert s["energy_bound_ratio_max"] == pytest.approx(expected, rel=1e-12)
    assert s["rre_violations"] == n // 2
    assert s["saturated_samples"] == 1
    assert s["eeb_violations"] == n  # |0 - (0.1, 0.1)| = 0.141 > 0.1 at every sample


def test_guard_clipping_is_counted_and_the_applied_input_is_clipped():
    c = Scripted(u=lambda t, x: (20.0, 20.0))
    r = simulate(c, x0=REST, disturbance=None, duration=0.05)
    assert r.summary["guard_clipped_samples"] == 250
    np.testing.assert_allclose(r.u, 1.5 * P.mass * P.gravity, rtol=1e-6)
    np.testing.assert_array_equal(r.u_cmd, 20.0)


@pytest.mark.parametrize("backend", ["mujoco", "ode"])
def test_mass_mismatch_changes_the_plant_not_the_controller(backend):
    r = simulate(Scripted(), x0=REST, disturbance=None, duration=0.5, backend=backend,
                 mismatch=PlantMismatch(mass=1.25))
    acc = 2 * HOVER / (1.25 * P.mass) - P.gravity
    assert r.x[-1, 1] - 1.0 == pytest.approx(0.5 * acc * 0.25, rel=2e-3)
    assert r.summary["mismatch"] == {"mass": 1.25, "inertia": 1.0, "arm": 1.0}


def test_summary_is_json_serializable_and_rollout_round_trips(tmp_path, reference):
    import json

    r = simulate(LqrController(reference), reference, duration=0.2)
    text = json.dumps(r.summary, allow_nan=False)
    assert json.loads(text)["controller"] == "lqr"
    back = Rollout.load(r.save(tmp_path / "rollout.npz"))
    for name, arr in r.arrays().items():
        np.testing.assert_array_equal(getattr(back, name), arr)


def test_default_disturbance_is_the_paper_field_with_sign_minus_one():
    x0 = [3.0, 4.0, 0.0, 1.0, 0.5, 0.0]
    r = simulate(Scripted(), x0=x0, duration=0.01)
    np.testing.assert_allclose(r.d_true[0], PaperDisturbance(-1.0)(0.0, np.array(x0)))
    assert r.d_true[0, 0] < 0


def test_progress_bar_runs(capsys):
    r = simulate(Scripted(), x0=REST, disturbance=None, duration=1.2, control_dt=1e-3,
                 sim_dt=1e-3, log_dt=1e-2, progress=True)
    assert r.summary["status"] == "ok"
    assert "simulate" in capsys.readouterr().err


# -- bad input ------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,needle", [
    (dict(sim_dt=0.0), "sim_dt"),
    (dict(sim_dt=-1e-4), "sim_dt"),
    (dict(control_dt=3e-4), "control_dt = 0.0003"),
    (dict(control_dt=1e-4), "control_dt"),
    (dict(estimator_dt=3e-4, control_dt=2e-4), "estimator_dt = 0.0003"),
    (dict(log_dt=1e-3, control_dt=4e-4), "log_dt = 0.001"),
    (dict(delay=-0.01), "delay"),
    (dict(delay=1e-5), "delay = 1e-05"),
    (dict(duration=0.0), "duration"),
    (dict(duration=-1.0), "duration"),
    (dict(duration=float("nan")), "duration"),
    (dict(backend="bullet"), "bullet"),
    (dict(start_noise=-0.1), "start_noise"),
    (dict(x0=[0, 0, 0]), "x0"),
])
def test_bad_input_is_a_value_error_naming_the_value(kwargs, needle):
    kw = dict(x0=REST, duration=0.01)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=needle):
        simulate(Scripted(), **kw)


def test_controller_estimator_dt_is_validated():
    c = Scripted()
    c.estimator_dt = 5e-4
    with pytest.raises(ValueError, match="estimator_dt"):
        simulate(c, x0=REST, duration=0.01, control_dt=2e-4)


@pytest.mark.parametrize("use_reference", [True, False], ids=["hover-reference", "setpoint"])
def test_lqr_near_hover_follows_the_linearized_closed_loop(use_reference):
    """From a 1 cm offset the closed loop is linear to first order: the error after 2 s equals
    expm((A - B K) t) e0 up to O(|e0|^2) and the O(sim_dt) integration error."""
    import scipy.linalg

    from decm_mj.controllers.hover import hover_lqr_gain
    from decm_mj.dynamics.model import PlanarQuadrotor

    ref = hover_reference((2.0, 2.0), 2.0)
    controller = LqrController(ref) if use_reference else LqrController(setpoint=(2.0, 2.0))
    e0 = np.array([0.01, -0.01, 0, 0, 0, 0])
    r = simulate(controller, ref, disturbance=None, x0=np.array([2.0, 2.0, 0, 0, 0, 0]) + e0)
    model = PlanarQuadrotor()
    A_cl = model.dfdx(np.zeros(6)) - model.B_const @ hover_lqr_gain()
    predicted = scipy.linalg.expm(A_cl * 2.0) @ e0
    got = r.x[-1] - [2.0, 2.0, 0, 0, 0, 0]
    assert np.linalg.norm(got - predicted) < 2e-3 * np.linalg.norm(e0)  # measured 3.7e-4
    assert np.linalg.norm(got[:2]) < 0.3 * np.linalg.norm(e0[:2])
