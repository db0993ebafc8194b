"""Flights of the local pool are isolated: a plugin controller that calls ``sys.exit``,
raises KeyboardInterrupt, ends its process with ``os._exit`` or sleeps past the flight's
wall-clock limit ends its own flight only, with a status and a reason naming it, while its
neighbours end ok; each flight's output is captured into its folder; the stopped flights
fly again on resume. Slow: no worker and no temporary file survives ``kill -9`` of the
driver by more than 5 s. The controller is tests/plugin_fixtures/fixture_faults.py."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store.isolated import (
    TIME_LIMIT_BASE_S,
    TIME_LIMIT_PER_SIMULATED_S,
    check_time_limit,
    flight_time_limit,
)

FIXTURES = Path(__file__).parent / "plugin_fixtures"
ROOT = Path(__file__).resolve().parents[1]
FAULTY = "fixture_faults:make_faulty"
LIMIT_S = 30.0  # the test's flight limit: a healthy 0.1 s flight takes about 1 s, under load more


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(FIXTURES))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(FIXTURES), str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _spec(faults) -> dict:
    return {"base": {"task": "task1", "duration": 0.1, "controller": FAULTY},
            "grid": {"controller_options": [{"fault": f, "at": a} for f, a in faults]}}


def _check_captured(out: Path, rows: list[dict]) -> None:
    """Every flight's own output, in its own folder (also of those whose process died)."""
    for r in rows:
        fault = r["controller_options.fault"]
        folder = out / r["directory"]
        assert f"fixture output {fault}" in (folder / "stdout.txt").read_text()
        assert f"fixture error {fault}" in (folder / "stderr.txt").read_text()
        assert (folder / "summary.json").is_file() == (r["status"] == "ok")


def _only_healthy_finished(out: Path, rows: list[dict]) -> None:
    """On resume only the healthy flights are finished: the others fly again."""
    from decm_mj.experiments.store.resume import finished_rows

    done = finished_rows(out, [r["flight"] for r in rows], ["none"] * len(rows))
    assert sorted(rows[i]["controller_options.fault"] for i in done) == ["none", "none"]


def _by_fault(table) -> dict:
    return {f"{r['controller_options.fault']}{r['controller_options.at']}":
            (r["status"], r["error"]) for r in table.to_pylist()}


def test_each_fault_ends_its_own_flight_only(tmp_path, on_path):
    from decm_mj.experiments.campaign import run_campaign

    faults = [("none", 0.02), ("exit", 0.02), ("interrupt", 0.02), ("os_exit", 0.02),
              ("none", 0.05)]
    table = run_campaign(_spec(faults), tmp_path, jobs=2, progress=False, report=False,
                         log=lambda *_: None)
    by_fault = _by_fault(table)
    # the healthy flights, neighbours of every fault, end ok with their summaries
    assert by_fault["none0.02"] == ("ok", None) and by_fault["none0.05"] == ("ok", None)
    assert by_fault["exit0.02"][0] == "exited" and "sys.exit(3)" in by_fault["exit0.02"][1]
    assert by_fault["interrupt0.02"][0] == "error"
    assert "KeyboardInterrupt" in by_fault["interrupt0.02"][1]
    assert by_fault["os_exit0.02"][0] == "worker_died"
    assert "exit status 7" in by_fault["os_exit0.02"][1]
    _check_captured(tmp_path, table.to_pylist())
    _only_healthy_finished(tmp_path, table.to_pylist())


def test_a_flight_past_its_wall_clock_limit_ends_alone_and_flies_again(tmp_path, on_path):
    from decm_mj.experiments.campaign import run_campaign

    tic = time.monotonic()
    table = run_campaign(_spec([("sleep", 0.02), ("none", 0.02), ("none", 0.05)]), tmp_path,
                         jobs=2, progress=False, report=False, log=lambda *_: None,
                         flight_timeout_s=LIMIT_S)
    wall = time.monotonic() - tic
    by_fault = _by_fault(table)
    assert by_fault["none0.02"] == ("ok", None) and by_fault["none0.05"] == ("ok", None)
    assert by_fault["sleep0.02"][0] == "timeout"
    assert f"limit of {LIMIT_S:g} s" in by_fault["sleep0.02"][1]
    assert LIMIT_S <= wall < 3 * LIMIT_S  # stopped at its limit, not waited for (3600 s)
    _check_captured(tmp_path, table.to_pylist())
    _only_healthy_finished(tmp_path, table.to_pylist())


def test_the_cli_flags_a_stopped_flight_and_exits_1(tmp_path, on_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(textwrap.dedent(f"""
        [base]
        task = "task1"
        duration = 0.1
        controller = "{FAULTY}"
        [grid]
        controller_options = [{{fault = "none"}}, {{fault = "exit"}}]
    """))
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "sweep", str(spec), "--out",
                           str(tmp_path / "out"), "--jobs", "2", "--quiet",
                           "--flight-timeout", str(LIMIT_S)], capture_output=True, text=True,
                          timeout=600, env={**os.environ}, cwd=ROOT)
    assert proc.returncode == 1, proc.stderr
    assert "exited 1" in proc.stdout and "ok 1" in proc.stdout
    assert "sys.exit(3)" in proc.stdout


def test_the_default_time_limit_follows_the_simulated_duration():
    short = resolve(RunSettings(duration=0.1))
    slow_rate = resolve(RunSettings(duration=4.0, control_dt=0.0025))
    planned = resolve(RunSettings(duration=None))
    assert flight_time_limit(short) == pytest.approx(TIME_LIMIT_BASE_S
                                                     + TIME_LIMIT_PER_SIMULATED_S * 0.1)
    default_dt = RunSettings().control_dt
    assert flight_time_limit(slow_rate) == pytest.approx(
        TIME_LIMIT_BASE_S + TIME_LIMIT_PER_SIMULATED_S * 4.0 * math.sqrt(default_dt / 0.0025))
    assert flight_time_limit(planned) == pytest.approx(TIME_LIMIT_BASE_S
                                                       + TIME_LIMIT_PER_SIMULATED_S * 12.0)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), "10", True])
def test_a_bad_time_limit_is_named(bad):
    with pytest.raises(ValueError, match="positive number of seconds") as info:
        check_time_limit(bad)
    assert repr(bad) in str(info.value)


def test_the_time_limit_is_an_executor_option_not_a_setting():
    from decm_mj.experiments.store.address import flight_address
    from decm_mj.experiments.store.executors import PoolExecutor, executor_for

    assert "flight_timeout_s" not in RunSettings().to_dict()
    assert executor_for(2, flight_timeout_s=5.0).flight_timeout_s == 5.0
    assert PoolExecutor(2).flight_timeout_s is None
    flight = resolve(RunSettings(duration=0.1))
    assert flight_address(flight) == flight_address(resolve(RunSettings(duration=0.1)))


def test_the_cli_names_a_bad_flight_timeout(capsys):
    from decm_mj.cli import main

    with pytest.raises(SystemExit) as info:
        main(["sweep", "x.toml", "--out", "y", "--flight-timeout", "-3"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--flight-timeout" in err and "-3" in err


# ----------------------------------------------------------------------- clean exits
def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal")
def test_no_worker_or_temporary_file_survives_kill_9_of_the_driver(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(textwrap.dedent(f"""
        [base]
        task = "task1"
        duration = 0.1
        controller = "{FAULTY}"
        [grid]
        controller_options = [{{fault = "sleep"}}, {{fault = "sleep", at = 0.03}}]
    """))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": os.pathsep.join(
        [str(FIXTURES), str(ROOT)])}
    driver = subprocess.Popen([sys.executable, "-m", "decm_mj.cli", "sweep", str(spec),
                               "--out", str(tmp_path / "out"), "--jobs", "2", "--quiet"],
                              cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:  # both flights are sleeping in their workers
            workers = [p for p in _children(driver.pid) if _alive(p)]
            if len(workers) == 2 and all(
                    "worker_process" in Path(f"/proc/{p}/cmdline").read_text() for p in workers):
                break
            time.sleep(0.2)
        assert len(workers) == 2
        time.sleep(3.0)  # inside the flights
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        killed = time.monotonic()
        while time.monotonic() - killed < 5.0 and any(_alive(p) for p in workers):
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers)
        assert sorted(os.listdir(tmp)) == []  # nothing temporary left behind
    finally:
        if driver.poll() is None:
            driver.kill()
        for pid in workers:  # a failed test leaves no sleeping worker behind
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_sys_exit_in_the_first_sample_is_one_plugin_error_not_the_drivers_end(tmp_path,
                                                                              on_path):
    from decm_mj.experiments.campaign import run_campaign
    from decm_mj.experiments.campaign.spec import SpecError

    with pytest.raises(SpecError, match=r"sys\.exit\(3\)") as info:
        run_campaign(_spec([("exit", 0.0)]), tmp_path, jobs=1, progress=False,
                     report=False, log=lambda *_: None)
    assert "\n" not in str(info.value) and "nothing was flown" in str(info.value)
