"""The compiled disturbance fields of the batched loop (decm_mj/simulation/batch_fields.py)
against the Python fields: the wrench of a physics step bitwise PropellerCallback's, the
matched value at a control sample bitwise MujocoPlant.disturbance_at's, the gust's force
within the bound of two summation orders, and a gust flight bitwise run's given the same
force."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from batch_helpers import differences

from decm_mj.dynamics.body_forces import GustField
from decm_mj.dynamics.catalog import make_disturbance
from decm_mj.dynamics.disturbance import PaperDisturbance, time_state_field
from decm_mj.simulation.batch_fields import (
    KIND_GUST,
    NotBatchable,
    callback_wrench,
    field_program,
    field_value,
    gust_force,
    gust_force_bound,
)
from decm_mj.simulation.callback import PropellerCallback
from decm_mj.simulation.mjcf import compile_model, model_ids
from decm_mj.simulation.mujoco_plant import MujocoPlant

FIELDS = {
    "paper": ("paper", {}, {}),
    "paper-scaled-text-sign": ("paper", {}, {"sign": 1.0, "scale": 1.7}),
    "none": ("none", {}, {}),
    "none-scaled": ("none", {}, {"scale": 2.0}),
    "constant": ("constant", {"value": [0.4, -0.3]}, {}),
    "constant-scaled": ("constant", {"value": [0.4, -0.3]}, {"scale": 1.5}),
    "push-body": ("push", {"time": 0.2, "duration": 0.3, "magnitude": 3.0,
                           "angle_deg": 37.0}, {}),
    "push-matched-scaled": ("push", {"time": 0.2, "duration": 0.3, "magnitude": 2.0,
                                     "channel": "matched"}, {"scale": 1.3}),
}


def _field(name):
    kind, options, kw = FIELDS[name]
    return make_disturbance(kind, options, **kw)[0]


def _states(n=300, seed=0):
    rng = np.random.default_rng(seed)
    qpos = np.column_stack([rng.uniform(-1, 11, n), rng.uniform(-1, 11, n),
                            rng.uniform(-1.2, 1.2, n)])
    qvel = rng.uniform(-3, 3, (n, 3))
    times = np.concatenate([[0.2, 0.5], rng.uniform(0.0, 0.8, n - 2)])  # the push's edges
    return qpos, qvel, times


@pytest.mark.parametrize("name", list(FIELDS))
def test_the_compiled_wrench_is_the_callbacks(name):
    field = _field(name)
    prog = field_program(field)
    model = compile_model()
    data = mujoco.MjData(model)
    ids = model_ids(model)
    callback = PropellerCallback(model, data, field)
    arm = callback._arm
    for q, v, t in zip(*_states(), strict=True):
        data.qpos[:3], data.qvel[:3], data.time = q, v, t
        callback(model, data)
        d1, d2, w0, w2, w4 = callback_wrench(prog.kind, prog.mode, prog.body, prog.params,
                                             prog.gust, arm, *q, *v, t)
        wrench = data.xfrc_applied[ids.body]
        assert (d1, d2) == tuple(callback.last_disturbance)
        assert (w0, w2, w4) == (wrench[0], wrench[2], wrench[4])


@pytest.mark.parametrize("name", list(FIELDS))
def test_the_compiled_value_is_disturbance_at(name):
    field = _field(name)
    prog = field_program(field)
    plant = MujocoPlant(compile_model(), field)
    rng = np.random.default_rng(1)
    for t in np.concatenate([[0.2, 0.5], rng.uniform(0, 0.8, 200)]):
        x = np.concatenate([rng.uniform(-1, 11, 2), rng.uniform(-1, 1, 1),
                            rng.uniform(-3, 3, 3)])
        assert field_value(prog.kind, prog.params, t, x) == tuple(plant.disturbance_at(t, x))


def test_fields_without_a_program_are_named():
    user = time_state_field(lambda t, x: np.zeros(2))
    with pytest.raises(NotBatchable, match="not one the batched loop compiles"):
        field_program(user)


@pytest.mark.parametrize("sigma, seed", [(0.2, 0), (0.5, 3), (2.0, 11)])
def test_the_compiled_gust_is_within_two_summation_orders(sigma, seed):
    """The modes summed in index order against numpy's BLAS dot product: both round each
    term and sum, so they differ by at most the bound of two orders (and a mean added)."""
    field = GustField(sigma=sigma, seed=seed, mean=(0.3, -0.1))
    prog = field_program(field)
    assert prog.kind == KIND_GUST
    bound = gust_force_bound(field)
    worst = 0.0
    for t in np.random.default_rng(seed).uniform(0, 60, 2000):
        fx, fz = gust_force(prog.gust, t)
        ref = field.force(t)
        worst = max(worst, abs(fx + field.mean[0] - ref[0]), abs(fz + field.mean[1] - ref[1]))
    assert worst <= bound
    assert bound < 1e-12  # the bound is a few ulps of the force, not a loose tolerance


@dataclass(frozen=True)
class _CompiledGust(GustField):
    """A gust whose force is the batched loop's compiled sum (for run_flight)."""

    def force(self, t):
        omega, amplitude, phases = self._table
        fx, fz = gust_force(np.stack([omega, amplitude, phases[0], phases[1]]), t)
        return self.mean[0] + fx, self.mean[1] + fz


def test_a_gust_flight_is_runs_given_the_same_force(monkeypatch):
    """With the force summed in the same order, a batched gust flight is run's bitwise."""
    from decm_mj.dynamics import catalog
    from decm_mj.experiments.batch_flights import fly_batch
    from decm_mj.experiments.flight import run_flight
    from decm_mj.experiments.settings import RunSettings

    s = RunSettings(task="task1", duration=0.3, disturbance="gust",
                    disturbance_options={"sigma": 0.5, "torque_arm": 0.02}, seed=2)
    batched = fly_batch([s])[0]
    monkeypatch.setattr(catalog, "GustField", _CompiledGust)
    run = run_flight(s)
    assert "_CompiledGust" in run.summary["disturbance"]
    assert differences(run, batched, ignore=("disturbance",)) == []


def test_the_paper_field_goes_through_pow_as_python():
    """(p - 5) ** 2 is the C library's pow in Python, which differs from (p - 5)(p - 5) in
    the last bit for some p: the compiled field uses pow too."""
    field = PaperDisturbance()
    prog = field_program(field)
    px = np.random.default_rng(4).uniform(-10, 20, 20000)
    differs = [p for p in px.tolist() if (p - 5.0) ** 2 != (p - 5.0) * (p - 5.0)]
    assert differs, "no p found where pow and the product differ (the test lost its point)"
    for p in differs[:200]:
        x = np.array([p, 1.0, 0.1, 0.5, -0.3, 0.0])
        assert field_value(prog.kind, prog.params, 0.0, x)[0] == field(0.0, x)[0]
        # the callback's path: MuJoCo's world-frame velocities, the state read as StateView
        phi, wx, wz = 0.1, 0.4, -0.2
        c, s = math.cos(phi), math.sin(phi)
        x_cb = [p, 1.0, phi, c * wx + s * wz, -s * wx + c * wz, 0.0]
        d1 = callback_wrench(prog.kind, prog.mode, prog.body, prog.params, prog.gust, 0.25,
                             p, 1.0, phi, wx, wz, 0.0, 0.0)[0]
        assert d1 == field.scalar(x_cb)
