"""Runtime assurance on flights (docs/control-laws.md, *Runtime assurance*): with no fault the
supervisor never switches and the flight is bitwise the one without it; the acceptance
flight (task 1, cancel, a 20 N push toward open space) recovers with it and fails without
it; the samples the recovery flew are never checked by the certificate."""

from __future__ import annotations

import numpy as np
import pytest

from decm_mj.commands.summary_line import recovery_word
from decm_mj.experiments.flight import run_flight
from decm_mj.experiments.flight_summary import flight_summary
from decm_mj.experiments.settings import RunSettings

PUSH = {"time": 3.0, "duration": 0.2, "magnitude": 20.0, "angle_deg": 180.0}


def _pair(**settings):
    """The flights without and with the supervisor (RunResults)."""
    off = run_flight(RunSettings(supervisor="off", **settings))
    on = run_flight(RunSettings(supervisor="on", **settings))
    return off, on


def _assert_bitwise(off_result, on_result):
    off, on = off_result.rollout, on_result.rollout
    a, b = off.arrays(), on.arrays()
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    ra = flight_summary(on_result)["supervisor"]
    assert ra["mode"] == "on" and ra["takeovers"] == 0 and ra["switches"] == []
    assert ra["recovered"] is None and ra["time_under_recovery_s"] == 0.0
    assert flight_summary(off_result)["supervisor"] == {"mode": "off"}
    c_off, c_on = off.summary["certificate"], on.summary["certificate"]
    assert c_on["held"] == c_off["held"] and c_on["reason"] == c_off["reason"]
    assert c_on["hypotheses"]["H_primary"]["share"] == 1.0


def test_without_a_fault_the_supervisor_never_switches_and_the_start_is_bitwise():
    # the first 1.5 s hold the start transient: the largest energy, saturation, v_x near 2
    _assert_bitwise(*_pair(task="task1", law="cancel", duration=1.5))


@pytest.mark.slow
@pytest.mark.parametrize("task", ["task1", "task2", "task3"])
@pytest.mark.parametrize("law", ["cancel", "min-norm"])
def test_without_a_fault_tasks_1_to_3_are_bitwise_the_flights_without_it(task, law):
    _assert_bitwise(*_pair(task=task, law=law))


def _recovery_samples(summary, t0, n, dt):
    """(n,) bool: the samples between each switch to the recovery and the next hand-back
    (the switching sample flies the recovery, the hand-back sample the primary)."""
    t = t0 + dt * np.arange(n)
    flown = np.zeros(n, bool)
    start = None
    for w in summary["supervisor"]["switches"]:
        if w["to"] == "recovery":
            start = w["time_s"]
        else:
            flown |= (t >= start - dt / 2) & (t < w["time_s"] - dt / 2)
            start = None
    if start is not None:
        flown |= t >= start - dt / 2
    return flown


@pytest.mark.slow
def test_the_acceptance_push_recovers_with_the_supervisor_and_fails_without():
    settings = dict(task="task1", law="cancel", duration=14.0, disturbance="push",
                    disturbance_options=PUSH)
    off_result, on_result = _pair(**settings)
    off, on = off_result.rollout, on_result.rollout
    assert off.summary["status"] == "controller_failed"
    assert 3.0 < off.summary["end_time_s"] < 3.2
    s = on.summary
    assert s["status"] == "ok" and not s["collided"] and s["contact_samples"] == 0
    assert s["final_position_error_m"] < 0.01
    ra = s["supervisor"]
    assert ra["recovered"] is True and ra["takeovers"] >= 1 and ra["handbacks"] >= 1
    assert recovery_word(flight_summary(on_result)) == "recovered"  # the run's first line
    first, last = ra["switches"][0], ra["switches"][-1]
    assert first["to"] == "recovery" and 3.0 <= first["time_s"] < 3.2
    assert last["to"] == "primary" and last["signal"] == "recovered"
    assert last["value"] <= ra["thresholds"]["handback_energy"]
    # the samples the recovery flew are never certified; the rest is checked
    trace = on.certificate_trace
    dt = s["control_dt"]
    flown = _recovery_samples(s, trace["t"][0], len(trace["t"]), dt)
    assert flown.sum() == pytest.approx(ra["time_under_recovery_s"] / dt, abs=1)
    assert not trace["applicable"][flown].any()
    assert np.isnan(trace["ratio"][flown]).all()
    c = s["certificate"]
    assert c["hypotheses"]["H_primary"]["share"] == pytest.approx(1 - flown.mean())
    assert c["static_hypotheses"]["hold"] is True  # the push is timed: checked outside it
    assert c["conclusion"]["checked_samples"] <= (~flown).sum()
    assert c["held"] is not None


def test_a_supervised_flight_is_never_batched_and_keeps_its_supervisor():
    """The batched loop has no supervisor: fly_batch flies a supervised flight alone,
    bitwise run_flight's, with the supervisor's block."""
    from decm_mj.experiments.batch_flights import batch_obstacle, fly_batch
    from decm_mj.experiments.resolve import resolve

    settings = RunSettings(task="task1", law="cancel", duration=0.3, supervisor="on")
    assert "supervisor" in batch_obstacle(resolve(settings))
    assert batch_obstacle(resolve(RunSettings(task="task1", law="cancel",
                                              duration=0.3))) is None
    batched = fly_batch([settings], batch_size=2, threads=1)[0]
    alone = run_flight(settings)
    np.testing.assert_array_equal(batched.rollout.x, alone.rollout.x)
    assert flight_summary(batched)["supervisor"]["mode"] == "on"
    assert "takeovers" in flight_summary(batched)["supervisor"]
