"""Runtime assurance (decm_mj.controllers.supervisor, recovery, metric_margin): the switching
rule on scripted primaries (each signal, the hysteresis, the shadow), the margin test against
eigenvalues, the energy level's promise checked with the geodesic solver, and the recovery
law on the plant (braking within its bound at the tilt limit, the observer rejecting
matched and unmatched forces)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.controllers.metric_margin import MarginTest, energy_levels, margins
from decm_mj.controllers.recovery import RecoveryController, RecoverySettings
from decm_mj.controllers.supervisor import (
    Supervisor,
    SupervisorSettings,
    metric_energy_level,
    supervise,
    switch_events,
)
from decm_mj.geodesic.solver import GeodesicSolver
from decm_mj.params import STATE_SET, QuadrotorParams, input_set
from decm_mj.types import ControllerFailure, ControlOutput

DT = 0.001
RATE = 0.8
HOVER = QuadrotorParams().hover_thrust
INSIDE = np.array([5.0, 5.0, 0.1, 0.5, 0.0, 0.0])  # margin about 1: inside X
OUTSIDE = np.array([5.0, 5.0, 1.0, 2.6, 0.0, 0.0])  # margin about 0.3


class Hover:
    """A reference at rest at (5, 5)."""

    t0, t_final = 0.0, 100.0
    x = np.array([5.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    u = np.array([HOVER, HOVER])

    def sample_one(self, t):
        return self.x, self.u

    def sample(self, t):
        t = np.atleast_1d(t)
        return np.tile(self.x, (len(t), 1)), np.tile(self.u, (len(t), 1))


class Scripted:
    """A primary whose output at sample k is script(k): (energy, converged, saturated) or an
    exception to raise; it records the inputs fed to it by ``applied_input``."""

    name = "scripted"
    rate = RATE

    def __init__(self, script):
        self.script = script

    def reset(self, t0, x0, control_dt):
        self.k = 0
        self.fed = []

    def command(self, t, x):
        k, self.k = self.k, self.k + 1
        v = self.script(k)
        if isinstance(v, Exception):
            raise v
        energy, converged, saturated = v
        return ControlOutput(np.array([HOVER, HOVER]), Hover.x, Hover.u, energy,
                             geodesic_converged=converged, saturated=saturated)

    def applied_input(self, u):
        self.fed.append((self.k - 1, np.array(u, dtype=float)))

    def certificate_samples(self, per_sample, t0, control_dt):
        return {"reference_defect": np.zeros(len(per_sample["t_rel"]))}


def fly(script, states, metric, settings=None):
    """Run the supervisor over the states (N, 6) at DT; returns it and the outputs."""
    sup = supervise(Scripted(script), Hover(), metric, settings)
    sup.reset(0.0, states[0], DT)
    outs = [sup.command(k * DT, x) for k, x in enumerate(states)]
    return sup, outs


def decaying(e0=30.0):
    return lambda k: (e0 * math.exp(-2 * RATE * k * DT), True, False)


def switches(sup):
    return sup.run_summary()["supervisor"]["switches"]


def test_the_states_used_are_where_the_comments_say(metric):
    m = margins(metric, np.array([INSIDE, OUTSIDE]))
    assert m[0] >= 1.0 and 0.2 < m[1] < 0.5


def test_an_energy_decaying_as_certified_stays_with_the_primary_however_large(metric):
    states = np.tile(INSIDE, (2000, 1))
    sup, outs = fly(decaying(30.0), states, metric)
    assert switches(sup) == [] and not any(sup.recovery_flags)
    # the primary's outputs are passed through untouched
    assert all(o.u[0] == HOVER and o.rre_satisfied for o in outs)
    assert sup.run_summary()["supervisor"]["recovered"] is None


def test_an_energy_rise_above_the_level_and_twice_the_decay_switches(metric):
    level = metric_energy_level(metric)[0]
    jump = 1500

    def rising(factor, e0):
        def script(k):
            e = e0 * math.exp(-2 * RATE * k * DT)
            return (e * (factor if k >= jump else 1.0), True, False)
        return script

    states = np.tile(INSIDE, (2000, 1))
    # E at the jump is e0 exp(-2.4) = 0.0907 e0; a 3x rise above the level switches there
    sup, _ = fly(rising(3.0, 30.0), states, metric)
    [w] = switches(sup)
    assert w["to"] == "recovery" and w["signal"] == "energy"
    assert w["time_s"] == pytest.approx(jump * DT)
    assert w["threshold"] == pytest.approx(2 * 30.0 * math.exp(-2 * RATE * jump * DT), rel=1e-9)
    # 1.9x: within twice the decay, no switch
    sup, _ = fly(rising(1.9, 30.0), states, metric)
    assert switches(sup) == []
    # a 10x rise that stays below the level, which proves W positive definite: no switch
    e0 = 0.9 * level / (10 * math.exp(-2 * RATE * jump * DT))
    sup, _ = fly(rising(10.0, e0), states, metric)
    assert switches(sup) == []


def test_a_low_margin_switches_before_the_primary_acts_and_the_shadow_is_fed(metric):
    states = np.tile(INSIDE, (400, 1))
    states[100:] = OUTSIDE
    sup, outs = fly(decaying(1.0), states, metric)
    w = switches(sup)[0]
    assert w["signal"] == "metric_margin" and w["time_s"] == pytest.approx(100 * DT)
    assert w["value"] == pytest.approx(margins(metric, OUTSIDE[None])[0], rel=1e-12)
    assert w["threshold"] == 0.5
    flags = np.asarray(sup.recovery_flags)
    assert not flags[:100].any() and flags[100:].all()
    # the shadow primary ran on every sample and was fed the recovery's command
    primary = sup.primary
    assert primary.k == 400
    fed = dict((k, u) for k, u in primary.fed)
    assert sorted(fed) == list(range(100, 400))
    for k in (100, 250, 399):
        np.testing.assert_array_equal(fed[k], outs[k].u)
    # the recovery's outputs: not the law's (H_RRE false), no geodesic to fail
    assert all(not o.rre_satisfied and o.geodesic_converged for o in outs[100:])


def test_hysteresis_between_switch_and_hand_back(metric):
    s = SupervisorSettings()
    between = INSIDE.copy()
    between[2], between[3] = 1.0, 2.45  # margin between the two thresholds
    m_between = margins(metric, between[None])[0]
    assert s.switch_margin < m_between < s.handback_margin
    low_energy = lambda k: (1e-3, True, False)  # noqa: E731
    n = 3000
    # flying the primary, a margin between the thresholds does not switch
    sup, _ = fly(low_energy, np.tile(between, (n, 1)), metric)
    assert switches(sup) == []
    # after a switch it does not hand back either
    states = np.tile(between, (n, 1))
    states[:10] = OUTSIDE
    sup, _ = fly(low_energy, states, metric)
    assert [w["to"] for w in switches(sup)] == ["recovery"]
    # back inside X with a low energy: hand-back after the hold and the dwell, at the sample
    # that completes both
    states[1000:] = INSIDE
    sup, outs = fly(low_energy, states, metric)
    back = switches(sup)[1]
    hold = round(s.handback_hold_s / DT)
    expected = max(1000 + hold - 1, round(s.min_recovery_s / DT))
    assert back["to"] == "primary" and back["signal"] == "recovered"
    assert back["time_s"] == pytest.approx(expected * DT)
    flags = np.asarray(sup.recovery_flags)
    assert flags[:expected].all() and not flags[expected:].any()
    assert outs[expected].rre_satisfied  # the primary's own output flies again
    ra = sup.run_summary()["supervisor"]
    assert ra["recovered"] is True and ra["takeovers"] == ra["handbacks"] == 1
    assert ra["time_under_recovery_s"] == pytest.approx(expected * DT)


def test_a_hand_back_waits_for_a_low_energy_and_a_healthy_shadow(metric):
    s = SupervisorSettings()
    level = metric_energy_level(metric)[0]
    states = np.tile(INSIDE, (3000, 1))
    states[:10] = OUTSIDE

    def script(k):
        if k < 1200:
            return (0.5 * level, True, False)  # above E_back = level / 4
        if k < 1500:
            return (0.1 * level, True, True)  # low, but the shadow command saturates
        if k < 1600:
            return ControllerFailure("W is not positive definite")
        return (0.1 * level, True, False)

    sup, _ = fly(script, states, metric)
    ra = sup.run_summary()["supervisor"]
    back = [w for w in ra["switches"] if w["to"] == "primary"]
    assert back[0]["time_s"] == pytest.approx((1600 + round(s.handback_hold_s / DT) - 1) * DT)
    assert ra["shadow_failures"] == 100
    assert back[0]["value"] == pytest.approx(0.1 * level)
    assert back[0]["threshold"] == pytest.approx(0.25 * level)


def test_a_failure_of_the_primary_switches_and_never_ends_the_flight(metric):
    states = np.tile(INSIDE, (500, 1))

    def script(k):
        return ControllerFailure("metric W is not positive definite") if 50 <= k < 70 \
            else (1e-3, True, False)

    sup, outs = fly(script, states, metric)
    w = switches(sup)[0]
    assert w["signal"] == "controller_failure" and w["time_s"] == pytest.approx(50 * DT)
    assert "positive definite" in w["value"]
    assert sup.run_summary()["supervisor"]["shadow_failures"] == 19
    assert all(np.all(np.isfinite(o.u)) for o in outs)


@pytest.mark.parametrize("kind", ["geodesic", "saturation"])
def test_geodesic_failures_and_held_saturation_switch(metric, kind):
    s = SupervisorSettings()
    start = 200

    def script(k):
        bad = k >= start
        return (1e-3, not (bad and kind == "geodesic"), bad and kind == "saturation")

    sup, _ = fly(script, np.tile(INSIDE, (800, 1)), metric)
    w = switches(sup)[0]
    run = s.geodesic_failures if kind == "geodesic" else round(s.saturation_s / DT)
    assert w["signal"] == kind and w["time_s"] == pytest.approx((start + run - 1) * DT)


def test_the_certificate_inputs_mark_the_recovery_samples(metric):
    states = np.tile(INSIDE, (300, 1))
    states[100:200] = OUTSIDE
    sup, _ = fly(lambda k: (1e-3, True, False), states, metric)
    per_sample = {"t_rel": DT * np.arange(300)}
    extra = sup.certificate_samples(per_sample, 0.0, DT)
    np.testing.assert_array_equal(extra["not_checked"], sup.recovery_flags)
    assert extra["not_checked"][100:200].all() and not extra["not_checked"][:100].any()
    assert "reference_defect" in extra  # the primary's own inputs pass through


def test_the_switches_are_events_for_the_recording(metric):
    states = np.tile(INSIDE, (2000, 1))
    states[100:110] = OUTSIDE
    sup, _ = fly(lambda k: (1e-3, True, False), states, metric)
    events = switch_events(sup.run_summary())
    assert [t for t, _ in events] == pytest.approx([w["time_s"] for w in switches(sup)])
    assert "recovery takes over (metric_margin" in events[0][1]
    assert "hands back" in events[1][1]
    assert switch_events({}) == []


def test_settings_are_validated():
    with pytest.raises(ValueError, match="switch_margin < handback_margin"):
        SupervisorSettings(switch_margin=0.9, handback_margin=0.5)
    with pytest.raises(ValueError, match="energy_growth"):
        SupervisorSettings(energy_growth=1.0)
    with pytest.raises(ValueError, match="geodesic_failures"):
        SupervisorSettings(geodesic_failures=0)
    with pytest.raises(ValueError, match="max_tilt"):
        RecoverySettings(max_tilt=2.0)


def test_predictor_feedback_is_refused(metric):
    class Predicting(Scripted):
        law_delay_samples = 5

    sup = Supervisor(Predicting(decaying()), RecoveryController(Hover()), metric)
    with pytest.raises(ValueError, match="predictor"):
        sup.reset(0.0, INSIDE, DT)


# --- the margin and the energy level -----------------------------------------------------

def test_the_margin_test_agrees_with_the_eigenvalues(metric):
    rng = np.random.default_rng(4)
    x = np.zeros((400, 6))
    x[:, 2] = rng.uniform(-1.5, 1.5, 400)
    x[:, 3] = rng.uniform(-4.0, 4.0, 400)
    value = margins(metric, x)
    test = MarginTest(metric)
    for alpha in (0.0, 0.5, 0.9):
        got = np.array([test.at_least(xi, alpha) for xi in x])
        clear = np.abs(value - alpha) > 1e-9
        np.testing.assert_array_equal(got[clear], (value >= alpha)[clear])
    assert not test.at_least(np.full(6, np.nan), 0.0)


def test_the_energy_level_keeps_every_state_below_it_where_the_margin_holds(metric):
    """Theorem-like promise of metric_margin: x* in X and E(x*, x) < level => margin at x >=
    alpha. States x along random directions from random x* are pushed out until the
    geodesic energy reaches 0.99 level; their margin must be at least alpha."""
    rng = np.random.default_rng(7)
    solver = GeodesicSolver(metric)
    lo, hi = STATE_SET.lo, STATE_SET.hi
    for alpha in (0.0, 0.5):
        levels = energy_levels(metric, alpha)
        assert levels.level == pytest.approx(levels.distance ** 2 / levels.block_bound)
        worst = math.inf
        for _ in range(12):
            x_star = rng.uniform(lo, hi)
            x_star[[0, 1]] = 7.0
            direction = rng.normal(size=6)
            direction[[0, 1, 4, 5]] *= 0.2
            direction /= np.linalg.norm(direction)
            a, b = 0.0, 5.0  # bisection on the offset scale for E = 0.99 level
            for _ in range(40):
                c = 0.5 * (a + b)
                x = x_star + c * direction
                ok = solver.solve(x_star, x) and solver.energy < 0.99 * levels.level
                a, b = (c, b) if ok else (a, c)
            x = x_star + a * direction
            worst = min(worst, margins(metric, x[None])[0])
        assert worst >= alpha


def test_the_energy_level_is_computed_once_per_metric(metric):
    a = metric_energy_level(metric)
    b = metric_energy_level(metric)
    assert a is b and a[0] == pytest.approx(a[1]["level"])
    assert 0.2 < a[0] < 0.5  # the shipped metric: delta_0 about 0.55, w_zz about 0.9


# --- the recovery law on the plant -------------------------------------------------------

class _Setpoint(Hover):
    x = np.array([12.0, 12.0, 0.0, 0.0, 0.0, 0.0])


def _fly_recovery(x0, disturbance, duration, backend="ode"):
    from decm_mj.simulation.loop import simulate

    return simulate(RecoveryController(_Setpoint()), x0=x0, duration=duration,
                    disturbance=disturbance, backend=backend, log_dt=0.001)


def test_the_recovery_brakes_at_the_tilt_limit_within_its_bound_and_returns():
    settings = RecoverySettings()
    p = QuadrotorParams()
    u_max = float(input_set(p).hi[0])
    v0 = 8.0
    ro = _fly_recovery([12.0, 12.0, 0.0, -v0, 0.0, 0.0], None, 6.0)
    assert ro.summary["status"] == "ok"
    # no faster than full thrust at the tilt limit (horizontally T sin(tilt) / m); no slower
    # than the straight-line braking bound after the time the roll loop needs to reach the
    # tilt (its settling time 4 / (zeta w))
    from decm_mj.dynamics.braking import braking_deceleration

    a_full = 2 * u_max * math.sin(settings.max_tilt) / p.mass
    t_tilt = 4.0 / (settings.attitude_damping * settings.attitude_frequency)
    bound = v0 * t_tilt + v0 ** 2 / (2 * braking_deceleration((1.0, 0.0), p))
    travelled = 12.0 - ro.x[:, 0].min()
    assert v0 ** 2 / (2 * a_full) < travelled <= bound
    assert np.abs(ro.x[:, 2]).max() <= settings.max_tilt * 1.1
    assert ro.u_cmd.min() >= 0.0 and ro.u_cmd.max() <= u_max
    assert math.hypot(*(ro.x[-1, :2] - _Setpoint.x[:2])) < 0.01


def test_the_observer_rejects_a_matched_and_an_unmatched_force():
    from decm_mj.dynamics.disturbance import ConstantDisturbance

    class Wind:
        """A constant world-frame force on the airframe (N)."""

        matched = False

        def __call__(self, t, x):
            return np.zeros(2)

        def body(self, t, x):
            return np.array([0.5, -0.3, 0.0])

    for field, force in ((ConstantDisturbance((0.4, 0.4)), (0.0, 0.8)),
                         (Wind(), (0.5, -0.3))):
        ctrl = RecoveryController(_Setpoint())
        from decm_mj.simulation.loop import simulate

        ro = simulate(ctrl, x0=_Setpoint.x, duration=3.0, disturbance=field, backend="ode")
        assert ro.summary["status"] == "ok"
        np.testing.assert_allclose(ctrl.force, force, atol=0.02)
        assert abs(ctrl.torque_thrust) < 0.01
        assert ro.summary["final_position_error_m"] < 0.005


def test_the_switches_are_among_the_flights_events():
    from decm_mj.simulation.certificate import certificate_events

    summary = {"status": "ok", "crash": None, "certificate": {"conclusion": {}},
               "supervisor": {"mode": "on", "switches": [
                   {"time_s": 3.0054, "to": "recovery", "signal": "energy", "value": 0.346,
                    "threshold": 0.334},
                   {"time_s": 6.0314, "to": "primary", "signal": "recovered", "value": 0.027,
                    "threshold": 0.083}]}}
    events = certificate_events(summary)
    assert [t for t, _ in events] == [3.0054, 6.0314]
    assert events[0][1] == "supervisor: recovery takes over (energy 0.346)"
    assert events[1][1] == "supervisor: hands back to the primary (energy 0.027)"


def test_the_recovery_goes_around_an_obstacle_between_it_and_the_reference():
    from decm_mj.params import DEFAULT_ARENA_BOX, OBSTACLES
    from decm_mj.simulation.loop import simulate

    class Goal(Hover):
        x = np.array([8.0, 10.0, 0.0, 0.0, 0.0, 0.0])

    # behind obstacle 3 (5, 3), the goal straight beyond it; then heading into it at 4 m/s
    for x0 in ([4.16, 2.57, 0.0, 0.0, 0.0, 0.0], [3.0, 3.0, 0.0, 4.0, 0.0, 0.0]):
        ctrl = RecoveryController(Goal(), obstacles=OBSTACLES, arena=DEFAULT_ARENA_BOX)
        ro = simulate(ctrl, x0=x0, duration=12.0, disturbance=None, backend="ode")
        s = ro.summary
        assert s["status"] == "ok" and not s["collided"] and s["min_clearance_m"] > 0.05
        assert s["final_position_error_m"] < 0.01
    # without the obstacles it would fly straight into it
    ro = simulate(RecoveryController(Goal()), x0=[3.0, 3.0, 0.0, 4.0, 0.0, 0.0],
                  duration=3.0, disturbance=None, backend="ode")
    assert ro.summary["status"] == "crashed"


def test_the_run_s_first_line_reads_the_supervisor_s_own_block(metric):
    """``recovered`` after a hand-back, ``under recovery`` while the recovery flies the last
    sample, nothing when it never took over: from the block run_summary writes."""
    from decm_mj.commands.summary_line import recovery_word

    level = metric_energy_level(metric)[0]
    states = np.tile(INSIDE, (3000, 1))
    states[:10] = OUTSIDE
    back, _ = fly(lambda k: (0.1 * level, True, False), states, metric)
    assert back.run_summary()["supervisor"]["handbacks"] == 1
    assert recovery_word(back.run_summary()) == "recovered"
    held, _ = fly(lambda k: (0.1 * level, True, False), states[:100], metric)
    assert held.run_summary()["supervisor"]["under_recovery_at_end"]
    assert recovery_word(held.run_summary()) == "under recovery"
    never, _ = fly(decaying(30.0), np.tile(INSIDE, (200, 1)), metric)
    assert recovery_word(never.run_summary()) is None


def test_a_recovery_beside_an_obstacle_keeps_its_rotors_clear_of_it():
    """Task 3, a 10 N push straight up at 2 s: the vehicle is lifted to obstacle 1's height,
    0.8 m to its left, and the recovery brakes at the tilt limit beside it on its way back
    to the reference. With 0.05 m of clearance beyond the circumradius a rotor touched the
    obstacle (crashed at 2.757 s); the recovery keeps 0.25 m and the flight ends ok, no
    contact, at the goal."""
    from decm_mj.experiments.flight import run_flight
    from decm_mj.experiments.settings import RunSettings

    s = run_flight(RunSettings(task="task3", law="cancel", duration=14.0, supervisor="on",
                               disturbance="push",
                               disturbance_options={"time": 2.0, "duration": 0.2,
                                                    "magnitude": 10.0, "angle_deg": 90.0})
                   ).rollout.summary
    assert s["status"] == "ok" and not s["collided"], s["reason"]
    assert s["min_clearance_m"] > 0.05 and s["final_position_error_m"] < 0.01
    assert s["supervisor"]["takeovers"] >= 1 and s["supervisor"]["recovered"]
