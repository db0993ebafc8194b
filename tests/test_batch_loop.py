"""The batched closed loop flies the flight ``run`` flies: for every kind of flight it accepts,
a batched flight's rollout is bitwise ``run_flight``'s and its summary equal but for the
timing fields; flights of one batch end on their own (a crash, a controller failure, the
arena) while the others go on; what the batch does not accept takes today's path.

Quick flights (0.3 to 1.5 s) in the default suite; the reference flights of
benchmarks/reference_flights.py that the batch accepts (full length, against the recorded
hashes of ``decm-mj run``), a MuJoCo-contact crash and the predictor / motor-lag / noise
flights at full length are ``slow``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from batch_helpers import differences, rollout_hashes

from decm_mj.experiments.batch_flights import batch_obstacle, fly_batch
from decm_mj.experiments.flight import run_flight
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.simulation.mjcf import PlantMismatch

ROOT = Path(__file__).resolve().parent.parent
D = 0.3  # s: the quick flights

#: name -> RunSettings keywords of the quick flights (task 1 unless given)
QUICK = {
    "de-ccm": {},
    "cancel-noise": {"task": "task2", "law": "cancel", "start_noise": 0.3, "seed": 4,
                     "measurement_noise": 0.001},
    "ccm": {"controller": "ccm"},
    "rccm": {"controller": "rccm", "task": "task3", "start_noise": 0.2, "seed": 9},
    "predictor-30ms": {"predictor": "model", "delay_ms": 30, "law": "cancel"},
    "delay10-kf30": {"delay_ms": 10, "filter_kf": 30},
    "motor-lag": {"motor_tau": 0.02, "filter_kf": 30},
    "lag-predictor": {"motor_tau": 0.02, "predictor": "model", "assumed_motor_tau": 0.02,
                      "delay_ms": 10},
    "mass": {"mismatch": PlantMismatch(mass=1.2)},
    "inertia-arm": {"mismatch": PlantMismatch(inertia=0.8, arm=1.1), "start_noise": 0.2,
                    "seed": 7},
    "push-body": {"disturbance": "push",
                  "disturbance_options": {"time": 0.1, "duration": 0.1, "magnitude": 4.0}},
    "push-matched-scaled": {"disturbance": "push", "disturbance_scale": 1.5,
                            "disturbance_options": {"time": 0.1, "duration": 0.1,
                                                    "magnitude": 2.0, "channel": "matched"}},
    "constant": {"disturbance": "constant", "disturbance_options": {"value": [0.3, -0.2]}},
    "none": {"disturbance": "none"},
    "paper-scale-sign": {"disturbance_scale": 2.0, "disturbance_sign": 1.0},
    "learned-good": {"learning": "good"},
    # ends early: the metric is not positive definite at the state (a controller failure)
    "controller-fails": {"duration": 1.2, "disturbance": "push",
                         "disturbance_options": {"time": 0.0, "duration": 0.8,
                                                 "magnitude": 15.0, "angle_deg": 31.0}},
    # ends early: the thrust cannot hold it, it leaves the arena at the bottom (a crash)
    "falls-out": {"duration": 1.5, "disturbance": "constant",
                  "disturbance_options": {"value": [-7.0, -7.0]}},
    "flies-on": {"duration": 1.5, "task": "task2", "start_noise": 0.4, "seed": 11},
}


def _settings(name: str) -> RunSettings:
    return RunSettings(**{"task": "task1", "duration": D, **QUICK[name]})


@pytest.fixture(scope="module")
def quick_flights():
    """Every quick flight flown by run_flight and, all together, by fly_batch (two
    threads, small batches: several batches, and layouts, fly at once)."""
    settings = [_settings(name) for name in QUICK]
    runs = [run_flight(s) for s in settings]
    batched = fly_batch(settings, batch_size=6, threads=2)
    return dict(zip(QUICK, zip(runs, batched, strict=True), strict=True))


@pytest.mark.parametrize("name", list(QUICK))
def test_a_batched_flight_is_the_flight_run_flies(quick_flights, name):
    run, batched = quick_flights[name]
    assert differences(run, batched) == []


def test_flights_of_a_batch_end_on_their_own(quick_flights):
    fails, _ = quick_flights["controller-fails"]
    falls, _ = quick_flights["falls-out"]
    on, _ = quick_flights["flies-on"]
    assert fails.summary["status"] == "controller_failed"
    assert falls.summary["status"] == "crashed"
    assert falls.summary["crash"]["obstacle"] == "arena"
    assert on.summary["status"] == "ok"
    assert falls.summary["end_time_s"] < on.summary["end_time_s"]
    assert on.summary["duration_s"] == pytest.approx(1.5)


def test_fly_batch_routes_what_the_batch_does_not_accept_to_run_flight():
    names = {"lqr": {"controller": "lqr"}, "ad-ccm": {"controller": "ad-ccm"},
             "ode": {"backend": "ode"}, "de-ccm": {}}
    settings = [RunSettings(task="task1", duration=0.1, **kw) for kw in names.values()]
    flights = [resolve(s) for s in settings]
    reasons = [batch_obstacle(f) for f in flights]
    assert "'lqr': its step is not one compiled call" in reasons[0]
    assert "'ad-ccm': its step is not one compiled call" in reasons[1]
    assert "backend 'ode'" in reasons[2]
    assert reasons[3] is None
    results = fly_batch(flights)
    for s, r in zip(settings, results, strict=True):
        assert r.settings is s
        assert differences(run_flight(s), r) == []


def test_fly_batch_refuses_bad_executor_options():
    with pytest.raises(ValueError, match="batch_size"):
        fly_batch([], batch_size=0)
    with pytest.raises(ValueError, match="threads"):
        fly_batch([], threads=0)


# ---------------------------------------------------------------------------- slow

def _reference_script():
    spec = importlib.util.spec_from_file_location(
        "reference_flights", ROOT / "benchmarks" / "reference_flights.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _settings_of_flags(flags: list[str]) -> RunSettings:
    """RunSettings from the flags of a reference flight (decm-mj run's parser)."""
    import argparse

    from decm_mj.experiments.settings import add_setting_arguments, settings_from_namespace

    parser = argparse.ArgumentParser()
    add_setting_arguments(parser)
    return settings_from_namespace(parser.parse_args(flags))


@pytest.mark.slow
def test_batched_reference_flights_match_the_recorded_run_hashes():
    """Every reference flight the batch accepts, flown in batches, has the array hashes
    recorded from ``decm-mj run`` (tests/data/reference_flights.json)."""
    script = _reference_script()
    reference = json.loads(script.REFERENCE_FILE.read_text())
    flights = {name: resolve(_settings_of_flags(entry["flags"]))
               for name, entry in reference.items()}
    accepted = [name for name, f in flights.items() if batch_obstacle(f) is None]
    assert {"de-ccm-task1", "cancel-task2", "ccm-task1", "rccm-task1", "delay10-kf30-task1",
            "good-task1", "noise-task1", "motor-lag-task1"} <= set(accepted)
    results = fly_batch([flights[name] for name in accepted], batch_size=8, threads=2)
    for name, result in zip(accepted, results, strict=True):
        hashes = rollout_hashes(result.rollout)
        changed = [a for a, h in reference[name]["arrays"].items() if hashes.get(a) != h]
        assert changed == [], name
        assert result.summary["status"] == reference[name]["summary"]["status"]


@pytest.mark.slow
def test_a_contact_crash_in_a_batch_is_the_crash_run_sees():
    """A push drives one flight into obstacle1 (a MuJoCo contact) while two others fly on:
    the crash's time, obstacle and impact speed and every flight's numbers are run's."""
    push = {"disturbance": "push", "disturbance_options": {
        "time": 2.5, "duration": 0.6, "magnitude": 8.0, "angle_deg": 85.0}}
    settings = [RunSettings(task="task3", duration=3.4, **push),
                RunSettings(task="task3", duration=3.4, start_noise=0.2, seed=1),
                RunSettings(task="task1", duration=3.4, law="cancel")]
    runs = [run_flight(s) for s in settings]
    batched = fly_batch(settings, threads=1)
    crash = batched[0].summary
    assert crash["status"] == "crashed" and crash["crash"]["obstacle"] == "obstacle1"
    assert "MuJoCo contact" in crash["reason"] and crash["contact_samples"] >= 1
    assert [r.summary["status"] for r in batched[1:]] == ["ok", "ok"]
    for run, b in zip(runs, batched, strict=True):
        assert differences(run, b) == []


@pytest.mark.slow
@pytest.mark.parametrize("kw", [
    {"predictor": "model", "delay_ms": 30, "law": "cancel", "task": "task2"},
    {"motor_tau": 0.05, "filter_kf": 30, "task": "task3", "start_noise": 0.5, "seed": 3},
    {"measurement_noise": 0.01, "seed": 5, "start_noise": 0.5},
    {"mismatch": PlantMismatch(mass=0.8), "start_noise": 0.5, "seed": 8},
], ids=["predictor", "motor-lag", "noise", "mismatch"])
def test_long_batched_flights_are_run_flights(kw):
    s = RunSettings(**{"task": "task1", "duration": 6.0, **kw})
    assert differences(run_flight(s), fly_batch([s])[0]) == []


def test_shared_defects_equal_the_flights_own_bit_for_bit_and_compute_once():
    """The batch's shared reference defect: a short and a longer grid of one reference (a
    flight that ended early beside one that flew on, the longer first and then the other
    way round) get exactly the values each computes alone, from one or two computations."""
    import numpy as np

    from decm_mj.controllers.certificate_inputs import SharedDefects, weighted_unmatched_defect
    from decm_mj.experiments.flight import set_up
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings

    c = set_up(resolve(RunSettings(task="task2", law="cancel")), None, warm=False).controller
    dt, t0 = 2e-4, 0.0

    def alone(n, delay=0):
        t = t0 + np.arange(n) * dt
        return weighted_unmatched_defect(c.metric, c.plant, c.reference, t + delay * dt, None)

    long_n, short_n = 9000, 4100  # across the chunk boundary, a partial last chunk
    shared = SharedDefects()
    a = shared.defect(c.metric, c.plant, c.reference, t0, dt, long_n)
    b = shared.defect(c.metric, c.plant, c.reference, t0, dt, short_n)
    assert shared.computed == 1
    assert a.tobytes() == alone(long_n).tobytes() and b.tobytes() == alone(short_n).tobytes()
    other = SharedDefects()
    b2 = other.defect(c.metric, c.plant, c.reference, t0, dt, short_n)
    a2 = other.defect(c.metric, c.plant, c.reference, t0, dt, long_n)
    assert other.computed == 2 and a2.tobytes() == a.tobytes() and b2.tobytes() == b.tobytes()
    d = other.defect(c.metric, c.plant, c.reference, t0, dt, short_n, delay=150)
    assert other.computed == 3 and d.tobytes() == alone(short_n, 150).tobytes()
