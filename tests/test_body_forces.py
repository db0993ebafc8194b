"""Disturbances outside the matched channel (decm_mj.dynamics.body_forces): MuJoCo's wrench
against the analytic body-frame accelerations, the ODE plant against MuJoCo, the gust's
statistics and determinism, the push's window, and bad input."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from decm_mj.dynamics.body_forces import (
    CombinedDisturbance,
    GustField,
    Push,
    body_acceleration,
)
from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import QuadrotorParams
from decm_mj.simulation import mjcf
from decm_mj.simulation import state as ms
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback
from decm_mj.simulation.mujoco_plant import MujocoPlant
from decm_mj.simulation.ode_plant import OdePlant

H = 2e-4
P = QuadrotorParams()


class ConstantWrench:
    """A fixed world wrench (F_x, F_z, tau) and matched part d."""

    def __init__(self, wrench, d=(0.0, 0.0)):
        self.wrench, self.d = np.array(wrench, float), np.array(d, float)

    def __call__(self, t, x):
        return self.d

    def body(self, t, x):
        return self.wrench


@pytest.fixture(scope="module")
def model():
    return mjcf.compile_model(sim_dt=H, contacts=False)


def test_mujoco_wrench_equals_the_analytic_body_frame_accelerations(model):
    """At random poses, MuJoCo's accelerations with a body wrench equal the paper model's
    plus (c F_x + s F_z, -s F_x + c F_z) / m and tau / J (1e-9: float round-off)."""
    rng = np.random.default_rng(4)
    quad = PlanarQuadrotor()
    data = mujoco.MjData(model)
    for _ in range(200):
        x = np.concatenate([rng.uniform(2, 8, 2), rng.uniform(-1, 1, 1), rng.uniform(-1, 1, 3)])
        u, d = rng.uniform(0, 7, 2), rng.uniform(-1, 1, 2)
        wrench = rng.uniform(-3, 3, 3) * np.array([1, 1, 0.1])
        callback = PropellerCallback(model, data, ConstantWrench(wrench, d))
        with installed_control_callback(callback):
            ms.write_state(data, x)
            callback.set_input(*u)
            mujoco.mj_forward(model, data)
        got = ms.paper_state_derivative(data.qpos, data.qvel, data.qacc)
        expected = quad.xdot(x, u, d)
        expected[3:] += body_acceleration(x[2], wrench, P.mass, P.inertia)
        assert np.abs(got - expected).max() <= 1e-9


def test_positive_torque_raises_phi_and_a_push_along_x_moves_the_vehicle_along_x(model):
    plant = MujocoPlant(model, ConstantWrench((0.4, 0.0, 0.002)))
    hover = P.mass * P.gravity / 2
    with plant.activate():
        plant.reset(0.0, np.array([5.0, 5, 0, 0, 0, 0]))
        plant.set_input(hover, hover)
        for _ in range(500):
            plant.step()
    x = np.array(plant.read_list())
    t = 500 * H
    assert x[2] == pytest.approx(0.002 / P.inertia * t * t / 2, rel=2e-2)
    assert x[0] - 5.0 > 0 and plant.last_body_wrench == pytest.approx([0.4, 0.0, 0.002])


@pytest.mark.parametrize("field", [
    GustField(sigma=0.5, seed=3, torque_arm=0.01),
    Push(time=0.05, duration=0.1, magnitude=3.0, angle_deg=60.0),
    CombinedDisturbance((PaperDisturbance(-1.0), GustField(sigma=0.4, seed=1))),
], ids=["gust", "push", "paper+gust"])
def test_the_ode_plant_follows_mujoco_with_a_body_force(model, field):
    """Both plants integrate the same wrench: after 0.3 s of open-loop hover thrust they agree
    to the semi-implicit Euler's first-order error (O(h) of the travelled distance)."""
    hover = P.mass * P.gravity / 2
    x0 = np.array([5.0, 5, 0.1, 0.5, -0.2, 0.3])
    states = []
    for plant in (MujocoPlant(model, field), OdePlant(P, H, field)):
        with plant.activate():
            plant.reset(0.0, x0)
            plant.set_input(hover, hover * 1.02)
            for _ in range(1500):
                plant.step()
        states.append(np.array(plant.read_list()))
    assert np.abs(states[0] - states[1]).max() < 2e-3


def test_gust_is_deterministic_per_seed_and_has_the_requested_std():
    a, b, c = GustField(sigma=0.3, seed=7), GustField(sigma=0.3, seed=7), GustField(seed=8)
    t = np.arange(0, 400, 0.05)
    fa = np.array([a.force(s) for s in t])
    assert np.array_equal(fa, np.array([b.force(s) for s in t]))
    assert not np.allclose(fa, np.array([c.force(s) for s in t]))
    # the sum of sinusoids has variance sum(a_k^2) / 2 = sigma^2 by construction; a long
    # window's sample std approaches it (24 modes down to 0.05 Hz: 400 s hold 20 periods)
    assert fa.std(axis=0) == pytest.approx([0.3, 0.3], rel=0.1)
    assert fa.mean(axis=0) == pytest.approx([0.0, 0.0], abs=0.05)


def test_gust_spectrum_is_low_pass_beyond_the_dryden_corner():
    g = GustField(sigma=1.0, length_scale=2.0, airspeed=2.0, seed=0)
    omega, amplitude, _ = g._table
    density = amplitude ** 2 / np.diff(np.concatenate([[0], omega]))  # ~ S(omega) shape
    corner = g.airspeed / g.length_scale
    assert density[omega > 10 * corner].max() < density[omega < corner / 2].min()


def test_push_acts_only_in_its_window_and_on_its_channel():
    body = Push(time=1.0, duration=0.5, magnitude=2.0, angle_deg=90.0)
    x = np.zeros(6)
    assert np.allclose(body.body(0.99, x), 0) and np.allclose(body.body(1.5, x), 0)
    assert body.body(1.2, x) == pytest.approx([0.0, 2.0, 0.0], abs=1e-12)
    assert np.allclose(body(1.2, x), 0)
    matched = Push(time=1.0, duration=0.5, magnitude=2.0, channel="matched")
    assert matched(1.2, x) == pytest.approx([1.0, 1.0]) and np.allclose(matched.body(1.2, x), 0)


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(sigma=-1.0), "gust sigma"), (dict(length_scale=0.0), "length_scale"),
    (dict(n_modes=0), "n_modes"), (dict(f_min=1.0, f_max=0.5), "f_max"),
    (dict(mean=(1.0,)), "mean"),
])
def test_bad_gust_parameters_name_the_value(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        GustField(**kwargs)


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(duration=0.0), "duration"), (dict(channel="side"), "channel"),
    (dict(magnitude=math.inf), "magnitude"), (dict(time=-1.0), "time"),
])
def test_bad_push_parameters_name_the_value(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        Push(**kwargs)


def test_a_body_wrench_of_the_wrong_shape_reaches_the_caller_of_simulate():
    from decm_mj.controllers.hover import LqrController
    from decm_mj.simulation.loop import simulate

    class Bad(ConstantWrench):
        def body(self, t, x):
            return np.zeros(2)

    with pytest.raises(ValueError, match=r"body wrench of shape \(2,\)") as info:
        simulate(LqrController(setpoint=(5.0, 5.0)), x0=[5.0, 5, 0, 0, 0, 0], duration=0.1,
                 disturbance=Bad((0, 0, 0)))
    assert info.value.partial_rollout is not None


def test_a_push_says_when_its_body_force_acts_and_a_gust_cannot():
    from decm_mj.dynamics.body_forces import CombinedDisturbance, unmatched_acting
    from decm_mj.dynamics.catalog import make_disturbance

    body = Push(time=1.0, duration=0.5, magnitude=2.0)
    start = np.array([0.8, 0.9999, 1.0, 1.2, 1.4999, 1.5, 2.0])
    acts = unmatched_acting(body, start, start + 1e-3)
    assert acts.tolist() == [False, True, True, True, True, False, False]
    # the mask agrees with the force the field applies inside each interval
    for a, t in zip(acts, start, strict=True):
        inside = np.linspace(t, t + 1e-3, 11)[:-1]
        assert a == any(np.any(body.body(s, np.zeros(6)) != 0) for s in inside)
    assert not unmatched_acting(Push(channel="matched"), start, start + 1e-3).any()
    assert not unmatched_acting(PaperDisturbance(), start, start + 1e-3).any()
    assert not unmatched_acting(None, start, start + 1e-3).any()
    assert unmatched_acting(GustField(), start, start + 1e-3) is None
    # combined: any timed part; a part that cannot say makes the sum unable to say
    both = CombinedDisturbance((PaperDisturbance(), body))
    assert unmatched_acting(both, start, start + 1e-3).tolist() == acts.tolist()
    assert unmatched_acting(CombinedDisturbance((body, GustField())), start, start) is None
    # scaling changes the force, not when it acts
    scaled, _ = make_disturbance("push", {"time": 1.0, "duration": 0.5}, scale=3.0)
    assert unmatched_acting(scaled, start, start + 1e-3).tolist() == acts.tolist()


def test_a_field_that_answers_badly_is_named():
    from decm_mj.dynamics.body_forces import unmatched_acting

    class Bad(Push):
        def unmatched_acts(self, t_start, t_end):
            return np.zeros(3)

    with pytest.raises(ValueError, match="unmatched_acts returned"):
        unmatched_acting(Bad(), np.zeros(2), np.ones(2))
