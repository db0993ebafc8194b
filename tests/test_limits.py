"""Limits before allocating: a flight's and a campaign's estimated memory and compute are
checked before anything is planned or allocated, a grid's size before its axes are built,
duplicate values and impossible task-file values are refused in one line naming them."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from decm_mj import cli
from decm_mj.experiments import budget, flight
from decm_mj.experiments.budget import (
    CONTROL_SAMPLE_BYTES,
    DEFAULT_MAX_MEMORY_GB,
    ResourceLimitError,
    ResourceLimits,
    check_campaign,
    check_flight,
    estimate_flight,
    logged_row_bytes,
)
from decm_mj.experiments.campaign import SpecError, expand, run_campaign
from decm_mj.experiments.campaign import spec as spec_module
from decm_mj.experiments.campaign.spec import Campaign
from decm_mj.experiments.campaign.sweep import check_distinct
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.params import MAX_OBSTACLES
from decm_mj.simulation.rollout import BOOL_FIELDS, ROLLOUT_FIELDS
from decm_mj.task_files import MAX_COORDINATE_M, TaskFileError, load_task_file

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = (ROOT / "examples" / "task_files" / "four_posts.toml").read_text()


@pytest.fixture
def nothing_is_planned(monkeypatch):
    """Fail the test if a flight gets as far as planning or flying."""
    def refuse(*args, **kwargs):
        raise AssertionError("planned or flew although the limits refuse the flight")

    from decm_mj.experiments.resolve import PlanRequest
    from decm_mj.planning import cache, planner

    monkeypatch.setattr(PlanRequest, "make", refuse)
    monkeypatch.setattr(cache, "plan_trajectory", refuse)
    monkeypatch.setattr(planner, "_plan", refuse)


# ------------------------------------------------------------------ the estimate
def test_the_estimate_is_samples_times_bytes():
    s = RunSettings(duration=10.0)
    e = estimate_flight(resolve(s))
    control, logged = 10.0 / s.control_dt, 10.0 / s.log_dt
    assert e.control_samples == pytest.approx(control)
    assert e.logged_samples == pytest.approx(logged)
    assert e.memory_bytes == pytest.approx(control * CONTROL_SAMPLE_BYTES
                                           + logged * logged_row_bytes())
    # the logged row: every rollout field (float64; the flags one byte) + a 9 x 6 geodesic
    floats = sum(math.prod(t) for n, t in ROLLOUT_FIELDS.items() if n not in BOOL_FIELDS)
    assert logged_row_bytes() == 8 * floats + len(BOOL_FIELDS) + 9 * 6 * 8
    # linear in the duration and in the rates
    twice = estimate_flight(resolve(RunSettings(duration=20.0)))
    assert twice.memory_bytes == pytest.approx(2 * e.memory_bytes)
    coarse = estimate_flight(resolve(RunSettings(duration=10.0, log_dt=0.02)))
    assert coarse.memory_bytes == pytest.approx(control * CONTROL_SAMPLE_BYTES
                                                + logged / 10 * logged_row_bytes())


def test_without_a_duration_the_tasks_horizon_bounds_the_flight(tmp_path):
    e = estimate_flight(resolve(RunSettings(task="task1")))
    assert e.duration_s == 18.0 and "horizon" in e.duration_source
    path = tmp_path / "t.toml"
    path.write_text(EXAMPLE.replace("horizon = [8.0, 18.0]", "horizon = [8.0, 40.0]"))
    assert estimate_flight(resolve(RunSettings(task=str(path)))).duration_s == 40.0


def test_a_default_flight_is_far_below_the_limits():
    e = check_flight(resolve(RunSettings()))
    assert e.memory_bytes < 0.02 * DEFAULT_MAX_MEMORY_GB * 1e9


@pytest.mark.parametrize("duration", [1e5, 1e300])
def test_a_long_flight_is_refused_naming_its_duration(duration, nothing_is_planned):
    with pytest.raises(ResourceLimitError) as info:
        flight.run_flight(RunSettings(duration=duration))
    text = str(info.value)
    assert "\n" not in text and f"{duration:.6g} s (set by duration" in text
    assert "--max-memory-gb 8" in text


def test_the_limits_can_be_raised():
    s = resolve(RunSettings(duration=1e4))  # about 33 GB
    with pytest.raises(ResourceLimitError, match="memory"):
        check_flight(s)
    assert check_flight(s, ResourceLimits(max_memory_gb=64)).memory_bytes > 8e9
    with pytest.raises(ResourceLimitError, match=r"would take about .* more than --max-hours"):
        check_flight(s, ResourceLimits(max_memory_gb=64, max_hours=0.1))


@pytest.mark.parametrize("bad", [0, -1, math.inf, math.nan, True, "8"])
def test_limits_are_positive_numbers(bad):
    with pytest.raises(ValueError, match="must be a positive number"):
        ResourceLimits(max_memory_gb=bad)


def test_run_duration_100000_is_one_line_and_nothing_is_planned(tmp_path, capsys,
                                                                 nothing_is_planned):
    out = tmp_path / "run"
    code = cli.main(["run", "--duration", "100000", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "decm-mj run: error: the flight of 100000 s" in err and "--max-memory-gb" in err
    assert not out.exists()


def test_run_duration_100000_is_refused_in_a_fresh_process_within_seconds(tmp_path):
    tic = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", "--duration", "100000",
                           "--out", str(tmp_path / "run"), "--quiet"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    elapsed = time.monotonic() - tic
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert elapsed < 60  # a generous bound: imports only (a flight would allocate 300 GB)


# ------------------------------------------------------------------ campaigns
def test_a_campaign_is_estimated_from_its_settings():
    flights = [resolve(RunSettings(duration=d)) for d in (1.0, 100.0, 10.0)]
    e = check_campaign(flights, concurrent=2)
    assert e.largest == 1 and e.concurrent == 2
    assert e.memory_bytes == pytest.approx(2 * estimate_flight(flights[1]).memory_bytes)
    assert e.compute_s == pytest.approx(sum(estimate_flight(f).compute_s for f in flights))
    with pytest.raises(ResourceLimitError, match="flight 1 lasts 100 s"):
        check_campaign(flights, ResourceLimits(max_memory_gb=0.5), concurrent=2)
    with pytest.raises(ResourceLimitError, match="3 flights would take about"):
        check_campaign(flights, ResourceLimits(max_hours=1e-3))


def test_a_spec_duration_of_1e300_is_refused_before_any_flight(tmp_path, monkeypatch,
                                                               nothing_is_planned):
    from decm_mj.experiments.campaign import sweep

    monkeypatch.setattr(sweep, "fly_store", lambda *a, **k: pytest.fail("flew"))
    spec = {"base": {"task": "task1", "duration": 1e300}, "grid": {"seed": [0, 1]}}
    with pytest.raises(ResourceLimitError) as info:
        run_campaign(spec, tmp_path / "c", jobs=1, progress=False, log=lambda *_: None)
    assert "1e+300 s (set by duration" in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "c").exists()


def test_many_long_flights_exceed_the_compute_limit(tmp_path):
    # 1000 flights x 600 s: 3e6 control samples each, 150 s of compute each, 41.7 h in all
    spec = {"base": {"task": "task1", "duration": 600.0}, "grid": {"seed": {"range": [0, 1000]}}}
    with pytest.raises(ResourceLimitError, match=r"1000 flights would take about 41\.7 h"):
        run_campaign(spec, tmp_path / "c", jobs=1, progress=False, log=lambda *_: None)


def test_a_huge_range_is_counted_not_built(monkeypatch):
    """seed = {range = [0, 10^7]}: refused from the axis' size; no axis is built."""
    monkeypatch.setattr(spec_module, "_axis_values",
                        lambda *a: pytest.fail("an axis was built"))
    with pytest.raises(SpecError, match=r"10000000 flights, more than --max-runs 10000 "
                                        r"\(seed 10000000\)"):
        expand({"base": {"task": "task1"}, "grid": {"seed": {"range": [0, 10**7]}}})


@pytest.mark.parametrize("grid, random, needle", [
    ({"seed": [0, 0, 1]}, {}, "[grid] seed: the value 0 is given twice ([grid] seed[0] and [1])"),
    ({"delay_ms": [5, 5.0]}, {}, "[grid] delay_ms: the value 5.0 is given twice"),
    ({"controller_options": [{"a": 1, "b": 2}, {"b": 2, "a": 1}]}, {},
     "[grid] controller_options: the value"),
    ({"seed": [0, 1]}, {"sampling_seed": 1, "controller": {"choice": ["ccm", "ccm"]}},
     "[random] controller.choice: the value 'ccm' is given twice"),
    ({"seed": [0, 1]}, {"sampling_seed": 1, "shared_across": ["seed", "seed"],
                        "eeb": [0.1, 0.2]}, "[random] shared_across: the value 'seed'"),
])
def test_duplicate_values_are_refused_in_one_line(grid, random, needle):
    spec = {"base": {"task": "task1", "duration": 1.0}, "grid": grid}
    if random:
        spec["random"] = random
    with pytest.raises(SpecError) as info:
        expand(spec)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_two_flights_with_one_address_are_refused():
    from decm_mj.experiments.store.address import flight_address

    one = RunSettings(duration=1.0, seed=3)
    campaign = Campaign("c", "", (one, RunSettings(duration=1.0, seed=4), one), ("seed",), {})
    with pytest.raises(SpecError, match=r"flights 0 and 2 are the same flight \(seed=3;"):
        check_distinct(campaign, [flight_address(resolve(f)) for f in campaign.flights])


@pytest.mark.parametrize("text, needle", [
    ('[grid]\nseed = [0]\nseed = [1]\n', "Cannot overwrite a value (at line 3, column 11): "
                                          "'seed = [1]'"),
    ('[grid]\nseed = [0]\n[grid]\ndelay_ms = [1]\n', "Cannot declare ('grid',) twice"),
])
def test_a_name_given_twice_in_a_spec_is_one_line_showing_it(tmp_path, text, needle):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        expand(path)
    assert needle in str(info.value) and "\n" not in str(info.value)


def _sweep(*args, capsys):
    code = cli.main(["sweep", *args])
    captured = capsys.readouterr()
    return code, captured.err


def test_sweep_out_a_file_is_one_line(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[base]\ntask = "task1"\nduration = 1.0\n[grid]\nseed = [0, 1]\n')
    target = tmp_path / "a-file"
    target.write_text("keep")
    code, err = _sweep(str(spec), "--out", str(target), "--jobs", "1", "--quiet",
                       capsys=capsys)
    assert code == 2 and err.count("\n") == 1 and "is a file, not a campaign directory" in err
    assert target.read_text() == "keep"


def test_sweep_duplicate_grid_values_are_one_line(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[base]\ntask = "task1"\nduration = 1.0\n[grid]\nseed = [0, 0, 1]\n')
    code, err = _sweep(str(spec), "--out", str(tmp_path / "c"), "--quiet", capsys=capsys)
    assert code == 2 and err.count("\n") == 1 and "the value 0 is given twice" in err, err
    assert not (tmp_path / "c").exists()


def test_sweep_flags_raise_the_limits(tmp_path, capsys, monkeypatch):
    seen = {}

    def fake(spec, out, **kw):
        seen.update(kw)
        raise SpecError("stop here")

    from decm_mj.commands import sweep

    monkeypatch.setattr(sweep, "run_campaign", fake)
    spec = tmp_path / "s.toml"
    spec.write_text('[base]\ntask = "task1"\n[grid]\nseed = [0]\n')
    _sweep(str(spec), "--out", str(tmp_path / "c"), "--max-memory-gb", "20", "--max-hours",
           "100", capsys=capsys)
    assert seen["limits"] == ResourceLimits(max_memory_gb=20.0, max_hours=100.0)


# ------------------------------------------------------------------ task files
def _task(tmp_path, old: str, new: str) -> Path:
    assert old in EXAMPLE, old
    path = tmp_path / "task.toml"
    path.write_text(EXAMPLE.replace(old, new))
    return path


@pytest.mark.parametrize("old, new, needle", [
    ("radius = 0.4", "radius = true", "obstacle 'post4' radius must be a number, got True"),
    ("center = [3.0, 5.5]", "center = [true, 5.5]",
     "obstacle 'post1' center[0] must be a number, got True"),
    ("center = [3.0, 5.5]", "center = [1e300, 5.5]",
     "obstacle 'post1' center[0] = 1e+300 is not a finite number within +-1000 m"),
    ("center = [3.0, 5.5]", "center = [nan, 5.5]", "center[0] = nan is not a finite number"),
    ("radius = 0.4", "radius = 1e300", "radius = 1e+300 is not a finite number within"),
    ("goal = [9.0, 9.0]", "goal = [9.0, inf]", "goal[1] = inf is not a finite number"),
    ("horizon = [8.0, 18.0]", "horizon = [8.0, 1e300]",
     "horizon[1] = 1e+300 is not a finite number within +-600 s"),
    ("arena = { x = [-2.0, 12.0], z = [-2.0, 12.0] }",
     "arena = { x = [-2.0, 1e9], z = [-2.0, 12.0] }", "arena.x[1] = 1000000000.0 is not a"),
    ("goal = [9.0, 9.0]", 'goal = [9.0, "9"]', "goal[1] must be a number, got '9'"),
])
def test_task_file_values_are_numbers_of_sensible_size(tmp_path, old, new, needle):
    path = _task(tmp_path, old, new)
    with pytest.raises(TaskFileError) as info:
        load_task_file(path)
    assert needle in str(info.value) and "\n" not in str(info.value)
    assert str(path) in str(info.value)
    assert MAX_COORDINATE_M == 1000.0


def _many_obstacles(n: int) -> str:
    head = EXAMPLE.split("[[obstacles]]")[0]
    posts = "".join(f'[[obstacles]]\nname = "o{i}"\ncenter = [{20 + i * 1e-3:.4f}, 20.0]\n'
                    f"radius = 0.001\n\n" for i in range(n))
    return head.replace("arena = { x = [-2.0, 12.0], z = [-2.0, 12.0] }",
                        "arena = { x = [-2.0, 40.0], z = [-2.0, 40.0] }") + posts


def test_a_task_file_with_10000_obstacles_is_refused_before_planning(tmp_path, capsys,
                                                                      nothing_is_planned):
    path = tmp_path / "many.toml"
    path.write_text(_many_obstacles(10_000))
    with pytest.raises(TaskFileError, match=f"10000 obstacles, more than the planner's limit "
                                            f"of {MAX_OBSTACLES}"):
        load_task_file(path)
    # the task is resolved before anything is planned: one line, exit 2
    code = cli.main(["run", "--task", str(path), "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "10000 obstacles" in err, err
    path.write_text(_many_obstacles(MAX_OBSTACLES))
    assert len(load_task_file(path).obstacles) == MAX_OBSTACLES  # the limit itself is fine


def test_the_documented_limits_are_the_codes():
    text = (ROOT / "docs" / "run-contract.md").read_text()
    assert f"--max-memory-gb` (default {budget.DEFAULT_MAX_MEMORY_GB:g})" in text
    assert f"--max-hours` (default {budget.DEFAULT_MAX_HOURS:g})" in text
    plugins = (ROOT / "docs" / "plugins.md").read_text()
    assert f"{MAX_OBSTACLES} obstacles" in plugins
    assert re.search(r"1000 m", plugins) and re.search(r"600 s", plugins)


# ------------------------------------------------------------------ measured against the estimate
_PEAK = """
import resource, sys
from decm_mj.experiments.flight import run_flight
from decm_mj.experiments.settings import RunSettings
run_flight(RunSettings(task="task1", duration=float(sys.argv[1])))
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


@pytest.mark.slow
def test_the_memory_estimate_matches_the_measured_growth():
    """The peak resident memory of a 120 s flight minus that of a 40 s one is the estimate's
    growth over 80 s within 30 % (the per-sample constant was measured this way; below about
    30 s the peak is that of the process's start, not of the flight)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    peak = {}
    for duration in (0.1, 40.0, 120.0):  # the first one fills numba's cache (compiling peaks)
        proc = subprocess.run([sys.executable, "-c", _PEAK, str(duration)], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=900, check=True)
        peak[duration] = int(proc.stdout.split()[-1])
    measured = peak[120.0] - peak[40.0]
    estimated = (estimate_flight(resolve(RunSettings(duration=120.0))).memory_bytes
                 - estimate_flight(resolve(RunSettings(duration=40.0))).memory_bytes)
    assert 0.7 * estimated < measured < 1.3 * estimated, (measured, estimated)
