"""How a flight ends: the physical and computational verdicts of the simulation loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.params import QuadrotorParams
from decm_mj.simulation.loop import simulate
from decm_mj.simulation.verdicts import (
    STATUSES,
    Arena,
    PhysicalBounds,
    state_verdict,
)
from decm_mj.types import ControllerFailure, ControlOutput

P = QuadrotorParams()
HOVER = 0.5 * P.mass * P.gravity
REST = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]


class Scripted:
    """Open loop u(t, x); ``fail_at``: raise ControllerFailure from that time on."""

    name = "scripted"
    rate = float("nan")

    def __init__(self, u, fail_at: float = math.inf):
        self.u, self.fail_at = u, fail_at

    def reset(self, t0, x0, control_dt):
        pass

    def command(self, t, x):
        if t >= self.fail_at:
            raise ControllerFailure(f"metric W is not positive definite at x = {x}")
        return ControlOutput(u=np.array(self.u(t, x), float), x_ref=np.zeros(6),
                             u_ref=np.zeros(2))


def test_status_names():
    assert STATUSES == ("ok", "crashed", "flipped", "diverged", "controller_failed", "error",
                        "interrupted")


def test_a_roll_rate_far_beyond_the_old_bound_flies_on_until_the_vehicle_flips():
    """Constant roll acceleration alpha: phi = alpha t^2 / 2 reaches pi/2 at sqrt(pi/alpha);
    the roll rate passes the withdrawn 2 pi/3 rule at 0.08 s without ending the flight."""
    alpha = P.arm * 0.4 / P.inertia
    r = simulate(Scripted(lambda t, x: (HOVER + 0.2, HOVER - 0.2)), x0=REST, disturbance=None,
                 duration=2.0)
    s = r.summary
    assert s["status"] == "flipped" and "flipped" in s["reason"]
    assert s["end_time_s"] == pytest.approx(math.sqrt(math.pi / alpha), abs=3e-4)
    assert r.t[-1] == pytest.approx(s["end_time_s"])
    assert abs(r.x[-1, 2]) >= math.pi / 2 and np.all(np.abs(r.x[:-1, 2]) < math.pi / 2)
    assert np.max(np.abs(r.x[:, 5])) > 4 * 2 * math.pi / 3
    assert s["crash"] is None and not s["collided"]


def test_leaving_the_arena_is_a_crash_named_arena():
    """Climb at 1.5x hover from p_z = 14: a = g / 2, the top of the arena (17 m) is reached at
    sqrt(2 * 3 / a), at the speed a t."""
    a = 0.5 * P.gravity
    t_exit = math.sqrt(2 * 3.0 / a)
    r = simulate(Scripted(lambda t, x: (1.5 * HOVER, 1.5 * HOVER)), x0=[1.0, 14.0, 0, 0, 0, 0],
                 disturbance=None, duration=3.0)
    s = r.summary
    assert s["status"] == "crashed"
    assert s["crash"]["obstacle"] == "arena"
    assert s["crash"]["time_s"] == s["end_time_s"] == pytest.approx(t_exit, abs=3e-4)
    assert s["crash"]["impact_speed_m_s"] == pytest.approx(a * t_exit, rel=1e-3)
    assert r.x[-1, 1] > 17.0 and np.all(r.x[:-1, 1] <= 17.0)
    assert not s["collided"]  # no obstacle was touched


@pytest.mark.parametrize("start", [[0.0, -2.5, 0, 0, 0, 0], [17.5, 1.0, 0, 0, 0, 0]])
def test_a_start_outside_the_arena_is_bad_input(start):
    with pytest.raises(ValueError, match="outside the arena"):
        simulate(Scripted(lambda t, x: (HOVER, HOVER)), x0=start, disturbance=None,
                 duration=0.1)


def test_the_arena_and_the_bounds_reject_bad_values():
    with pytest.raises(ValueError, match="arena x range"):
        Arena(x_min=3.0, x_max=1.0)
    with pytest.raises(ValueError, match="max_speed"):
        PhysicalBounds(max_speed=-1.0)


@pytest.mark.parametrize("backend", ["mujoco", "ode"])
def test_hitting_an_obstacle_ends_the_flight_with_the_same_verdict_on_both_backends(backend):
    """Climb under obstacle 1 (centre (3.1, 6), radius 0.6) at a = 0.6 N / m: the frame's top
    (half-height 0.03 m) touches it when the centre reaches 5.37 m."""
    a = 0.6 / P.mass
    t_hit = math.sqrt(2 * (5.37 - 4.0) / a)
    r = simulate(Scripted(lambda t, x: (HOVER + 0.3, HOVER + 0.3)), x0=[3.1, 4.0, 0, 0, 0, 0],
                 disturbance=None, duration=3.0, backend=backend)
    s = r.summary
    assert s["status"] == "crashed" and s["collided"]
    assert s["crash"]["obstacle"] == "obstacle1" and "obstacle1" in s["reason"]
    assert s["crash"]["time_s"] == pytest.approx(t_hit, abs=1e-3)
    assert s["crash"]["impact_speed_m_s"] == pytest.approx(a * t_hit, rel=2e-3)
    assert r.t[-1] == pytest.approx(s["end_time_s"]) and r.t[-1] < 1.6


def test_a_speed_beyond_the_physical_bound_is_a_divergence():
    bounds = PhysicalBounds(max_speed=1.0)
    r = simulate(Scripted(lambda t, x: (1.5 * HOVER, 1.5 * HOVER)), x0=REST, disturbance=None,
                 duration=1.0, bounds=bounds)
    s = r.summary
    assert s["status"] == "diverged" and "speed" in s["reason"]
    assert s["end_time_s"] == pytest.approx(1.0 / (0.5 * P.gravity), abs=3e-4)
    assert s["physical_bounds"]["max_speed_m_s"] == 1.0


@pytest.mark.parametrize("x, status", [
    ([1, 1, 0, 0, 0, math.nan], "diverged"),
    ([1, 1, 0, 70.0, 0, 0], "diverged"),
    ([1, 1, 0, 0, 0, 150.0], "diverged"),
    ([1, 1, -math.pi / 2, 0, 0, 0], "flipped"),
    ([-2.1, 1, 0, 0, 0, 0], "crashed"),
    ([1, 1, 1.5, 30.0, 30.0, 90.0], None),
])
def test_state_verdict_order_and_bounds(x, status):
    v = state_verdict(x, 0.5)
    assert (v.status if v else None) == status
    if v is not None:
        assert v.time_s == 0.5


def test_a_controller_failure_ends_the_flight_without_an_exception():
    r = simulate(Scripted(lambda t, x: (HOVER, HOVER), fail_at=0.1), x0=REST,
                 disturbance=None, duration=0.5)
    s = r.summary
    assert s["status"] == "controller_failed" and "not positive definite" in s["reason"]
    assert s["end_time_s"] == pytest.approx(0.1, abs=1e-9) and r.t[-1] == pytest.approx(0.1)


def test_a_flight_that_flies_its_horizon_is_ok():
    s = simulate(Scripted(lambda t, x: (HOVER, HOVER)), x0=REST, disturbance=None,
                 duration=0.2).summary
    assert s["status"] == "ok" and s["crash"] is None
    assert s["end_time_s"] == pytest.approx(0.2) and s["reason"]


def test_a_start_noise_that_puts_the_start_outside_the_arena_exits_2(tmp_path, capsys):
    from decm_mj import cli

    code = cli.main(["run", "--task", "task1", "--start-noise", "30", "--seed", "0",
                     "--out", str(tmp_path), "--quiet", "--no-recording"])
    assert code == 2
    err = capsys.readouterr().err
    assert "outside the arena" in err and len(err.strip().splitlines()) == 1
