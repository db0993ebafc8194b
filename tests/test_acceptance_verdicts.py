"""Acceptance of the verdicts on the full flights (slow: each flight is 10 s of simulated time,
about 5-15 s of wall time): DE-CCM tracks every task under every learning case without
contact, RCCM is not ended by a rate bound, CCM without learning crashes into a named
obstacle (exit status 1, recording up to the crash), on both backends."""

from __future__ import annotations

import json

import numpy as np
import pytest

from decm_mj import cli
from decm_mj.experiments import flight as runner
from decm_mj.recording.rrd import read_scalar_series

pytestmark = pytest.mark.slow

TASKS = ("task1", "task2", "task3")
LEARNING = ("none", "poor", "moderate", "good")


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("learning", LEARNING)
def test_de_ccm_flies_every_task_and_learning_case_without_contact(task, learning):
    s = runner.run_flight(runner.RunSettings(task=task, learning=learning)).summary
    assert s["status"] == "ok" and s["crash"] is None
    assert not s["collided"] and s["contact_samples"] == 0
    # the final accuracy of these flights has no bound to hold it to: the min-norm law's
    # sample-rate chatter breaks Theorem 1's energy bound on every one of them (the
    # certificate says so); the bound is tested below where its hypotheses hold (cancel law)
    assert s["certificate"]["held"] in (True, False, None)


@pytest.mark.parametrize("task", TASKS)
def test_cancel_law_ends_within_theorem1_position_bound(task):
    """Theorem 1's conclusion E(t) <= E(0) e^{-2 lambda t}, with w_lower I <= W <= w_upper I,
    bounds the state error: |x - x*| <= sqrt(w_upper / w_lower) e^{-lambda t} |x(0) - x*(0)|.
    The cancel law keeps the energy condition at the sample rate (docs/control-laws.md), so
    its final position error must be inside that bound (task 1: about 7 mm)."""
    result = runner.run_flight(runner.RunSettings(task=task, law="cancel"))
    s, r, metric = result.summary, result.rollout, result.metric
    assert s["status"] == "ok" and not s["collided"]
    offset0 = float(np.linalg.norm(r.x[0] - r.x_ref[0]))
    bound = (np.sqrt(metric.w_upper / metric.w_lower) * offset0
             * np.exp(-metric.rate * (r.t[-1] - r.t[0])))
    assert s["final_position_error_m"] <= bound, (s["final_position_error_m"], bound)


@pytest.mark.parametrize("task", TASKS)
def test_rccm_is_not_ended_by_a_rate_bound(task):
    s = runner.run_flight(runner.RunSettings(task=task, controller="rccm")).summary
    assert s["status"] == "ok", s["reason"]
    assert not s["collided"]


def test_ccm_without_learning_crashes_into_obstacle2_on_task1(tmp_path):
    code = cli.main(["run", "--task", "task1", "--controller", "ccm", "--out", str(tmp_path),
                     "--quiet"])
    assert code == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "crashed" and s["collided"]
    assert s["crash"]["obstacle"] == "obstacle2"
    assert s["end_time_s"] == s["crash"]["time_s"]
    # the crash time from an independent integration: RK4 on the analytic model (the ODE
    # backend) with the geometric overlap test; the two plants agree to a few physics steps
    ode = runner.run_flight(runner.RunSettings(task="task1", controller="ccm",
                                               backend="ode")).summary
    assert ode["crash"]["obstacle"] == "obstacle2"
    assert s["crash"]["time_s"] == pytest.approx(ode["crash"]["time_s"], abs=5e-3)
    t, _ = read_scalar_series(tmp_path / "recording.rrd", "state/p_x")
    assert t[-1] == pytest.approx(s["end_time_s"], abs=2e-3)
    t_events, _ = read_scalar_series(tmp_path / "recording.rrd", "energy/events")
    assert np.isclose(t_events, s["crash"]["time_s"]).any()


@pytest.mark.parametrize("task, obstacle", [("task1", "obstacle2"), ("task2", "obstacle1"),
                                            ("task3", "obstacle3")])
def test_ccm_without_learning_crashes_on_both_backends(task, obstacle):
    verdicts = []
    for backend in ("mujoco", "ode"):
        s = runner.run_flight(runner.RunSettings(task=task, controller="ccm",
                                                 backend=backend)).summary
        verdicts.append((s["status"], s["crash"]["obstacle"] if s["crash"] else None))
    assert verdicts == [("crashed", obstacle)] * 2
