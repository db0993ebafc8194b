"""Campaigns: the SPEC's validation and expansion, content addresses, the results table,
resuming and Ctrl-C (engine with a stand-in executor), the CLI's exit codes, and (slow) the
acceptance run: the same 6-row table on the local pool and on Ray."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from decm_mj.experiments.campaign import CampaignInterrupted, SpecError, expand, run_campaign
from decm_mj.experiments.campaign.readme import group_stats, stats_table, worst_flights
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store.address import flight_address
from decm_mj.experiments.store.record_modes import wants_recording
from decm_mj.experiments.store.resume import load_finished
from decm_mj.experiments.store.table import build_table, comparable_columns, flatten
from decm_mj.simulation.mjcf import PlantMismatch

ROOT = Path(__file__).resolve().parent.parent
BASE = {"task": "task1", "controller": "de-ccm", "duration": 1.0}


def _spec(**tables) -> dict:
    """BASE plus the tables (base keys that are axes are left out of [base])."""
    axes = set(tables.get("grid", {})) | set(tables.get("random", {}))
    spec = {"base": {k: v for k, v in BASE.items() if k not in axes}}
    spec.update(tables)
    return spec


# ------------------------------------------------------------------ SPEC
def test_grid_is_the_cartesian_product_in_written_order():
    c = expand(_spec(grid={"seed": [0, 1, 2], "delay_ms": [0, 5]}))
    assert len(c) == 6
    assert [(f.seed, f.delay_ms) for f in c.flights] == [
        (0, 0.0), (0, 5.0), (1, 0.0), (1, 5.0), (2, 0.0), (2, 5.0)]
    assert all(f.task == "task1" and f.duration == 1.0 for f in c.flights)
    assert isinstance(c.flights[1].delay_ms, float)  # TOML integer -> float setting
    assert c.axes == ("seed", "delay_ms")


def test_range_none_and_dataclass_values():
    c = expand(_spec(grid={"seed": {"range": [3, 6]}, "filter_kf": ["none", 30],
                           "mismatch": [{"mass": 1.2}, "none"]}))
    assert sorted({f.seed for f in c.flights}) == [3, 4, 5]
    assert {f.filter_kf for f in c.flights} == {None, 30.0}
    assert {f.mismatch for f in c.flights} == {PlantMismatch(mass=1.2), None}


@pytest.mark.parametrize(("spec", "needle"), [
    (_spec(grid={"sede": [1]}), "unknown setting 'sede'"),
    (_spec(grid={"seed": [0, "one"]}), "seed[1]: seed must be a whole number, got 'one'"),
    (_spec(grid={"seed": [True]}), "seed must be a whole number"),
    (_spec(grid={"delay_ms": ["5"]}), "delay_ms must be a number"),
    (_spec(grid={}), "empty grid"),
    (_spec(grid={"seed": []}), "empty axis"),
    (_spec(grid={"seed": 3}), "must be a list"),
    ({"base": {"duration": 1.0}, "grid": {"duration": [1.0]}}, "both [base] and [grid]"),
    (_spec(grid={"seed": [0]}, extra={}), "unknown SPEC entry 'extra'"),
    (_spec(grid={"progress": [True]}), "set by the campaign engine"),
    (_spec(grid={"mismatch": [{"mas": 1.2}]}), "unknown field 'mas' of mismatch"),
    (_spec(grid={"delay_ms": [-1.0]}), "delay_ms[0]: delay_ms must be >= 0, got -1"),
    (_spec(grid={"controller": ["lqr"], "law": ["cancel"]}),
     "flight 0 (controller='lqr', law='cancel'): law 'cancel' applies to de-ccm"),
    (_spec(grid={"task": ["nope"]}), "flight 0 (task='nope'): unknown task 'nope'"),
    (_spec(grid={"learning": ["bad"]}), "unknown learned model 'bad'"),
    (_spec(grid={"seed": [0]}, random={"start_noise": [0, 0.5]}), "sampling_seed"),
    (_spec(grid={"seed": [0]}, random={"sampling_seed": 1, "eeb": [0.2, 0.1]}), "lo <= hi"),
    (_spec(grid={"task": ["task1"]}, random={"sampling_seed": 1, "samples": 5,
                                             "seed": [0, 3]}), "5 distinct seeds"),
])
def test_bad_specs_name_the_problem(spec, needle):
    with pytest.raises(SpecError) as info:
        expand(spec)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


def test_max_runs_is_checked_before_expanding():
    import tracemalloc

    spec = _spec(grid={"seed": {"range": [0, 1000]}, "eeb": [0.1] * 1000})
    tracemalloc.start()
    try:
        with pytest.raises(SpecError, match="1000000 flights, more than --max-runs 10000"):
            expand(spec)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # a million expanded flights would take hundreds of MB; counting them takes almost none
    assert peak < 10e6, peak
    assert len(expand(_spec(grid={"seed": [0, 1, 2]}), max_runs=3)) == 3
    with pytest.raises(SpecError, match="more than --max-runs 2"):
        expand(_spec(grid={"seed": [0, 1, 2]}), max_runs=2)


def test_unreadable_and_invalid_toml(tmp_path):
    with pytest.raises(SpecError, match="cannot read SPEC"):
        expand(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\nseed = [1]\n")
    with pytest.raises(SpecError, match="not valid TOML"):
        expand(bad)


def test_random_draws_are_seeded_distinct_and_prefix_stable():
    random = {"sampling_seed": 7, "samples": 20, "seed": [0, 10**6], "start_noise": [0.1, 0.5]}
    a = expand(_spec(grid={"task": ["task1", "task2"]}, random=random))
    b = expand(_spec(grid={"task": ["task1", "task2"]}, random=random))
    assert a.flights == b.flights and len(a) == 40
    seeds = [f.seed for f in a.flights]
    assert len(set(seeds)) == 40
    assert all(0.1 <= f.start_noise <= 0.5 for f in a.flights)
    assert len({f.start_noise for f in a.flights}) == 40
    other = expand(_spec(grid={"task": ["task1", "task2"]}, random={**random, "sampling_seed": 8}))
    assert [f.seed for f in other.flights] != seeds
    # fewer samples: the first samples of each task are the same flights
    fewer = expand(_spec(grid={"task": ["task1", "task2"]}, random={**random, "samples": 5}))
    assert [f for f in fewer.flights if f.task == "task2"] == [
        f for f in a.flights if f.task == "task2"][:5]
    # shared_across: the controllers fly the same starts
    shared = expand(_spec(grid={"task": ["task1", "task2"], "controller": ["rccm", "ccm"]},
                          random={**random, "samples": 5, "shared_across": ["controller"]}))
    for controller in ("rccm", "ccm"):
        mine = [(f.task, f.seed, f.start_noise) for f in shared.flights
                if f.controller == controller]
        assert mine == [(f.task, f.seed, f.start_noise) for f in fewer.flights]


def test_committed_campaign_specs_expand():
    sizes = {p.stem: len(expand(p)) for p in sorted((ROOT / "campaigns").glob("*.toml"))}
    assert sizes["reliability-deccm"] >= 300
    assert all(n >= 30 for n in sizes.values())
    deccm = expand(ROOT / "campaigns" / "reliability-deccm.toml")
    assert len({f.seed for f in deccm.flights}) == len(deccm)
    assert {f.task for f in deccm.flights} == {"task1", "task2", "task3"}



def test_run_all_flies_every_reliability_spec_in_batches_with_a_valid_command():
    """campaigns/run_all.sh: each spec it names is committed, and its sweep command line
    (batches of $BATCH, 16 unless set) is one the CLI accepts."""
    import re
    import shlex

    from decm_mj.cli import build_parser

    script = (ROOT / "campaigns" / "run_all.sh").read_text()
    names = re.search(r"for spec in (.*?); do", script, re.S).group(1).replace("\\\n", " ")
    specs = names.split()
    assert "reliability-deccm" in specs and "reliability-cancel" in specs
    for name in specs:
        assert (ROOT / "campaigns" / f"{name}.toml").is_file(), name
    assert re.search(r"^BATCH=\$\{BATCH:-16\}$", script, re.M)
    line = next(ln for ln in script.splitlines() if "decm_mj.cli sweep" in ln)
    argv = shlex.split(line.split("decm_mj.cli", 1)[1])
    values = {"$spec": specs[0], "$OUT": "out", "$JOBS": "2", "$BATCH": "16"}
    for key, value in values.items():
        argv = [a.replace(key, value) for a in argv]
    assert not any("$" in a for a in argv), argv
    args = build_parser().parse_args(argv)
    assert args.batch_size == 16 and args.jobs == 2


# ------------------------------------------------------------------ addresses and table
def _address(**settings) -> str:
    return flight_address(resolve(RunSettings(**settings)))


def test_the_address_covers_every_setting():
    a = _address(task="task1", seed=1)
    assert a == _address(task="task1", seed=1)
    assert a != _address(task="task1", seed=2)
    assert a != _address(task="task1", seed=1, log_dt=0.004)
    assert a == _address(task="task1", seed=1, progress=True)


def test_flatten_and_mixed_columns():
    flat = flatten({"a": 1, "certificate": {"held": True, "x": {"y": 2.0}}, "v": [1, 2],
                    "long": list(range(20)), "settings": {"seed": 3}})
    assert flat == {"a": 1, "certificate.held": True, "certificate.x.y": 2.0, "v.0": 1,
                    "v.1": 2, "settings.seed": 3}
    table = build_table([{"margin": "body", "n": 1, "x": None},
                         {"margin": 0.3, "n": 2.5, "x": None}])
    assert table["margin"].to_pylist() == ["body", "0.3"]
    assert table["n"].to_pylist() == [1.0, 2.5]
    assert comparable_columns(["cost_J", "wall_time_s", "realtime_factor", "provenance.x",
                               "geodesic_median_us", "status"]) == ["cost_J", "status"]


def test_recording_modes():
    assert not wants_recording("none", "crashed", "boom")
    assert wants_recording("failed", "crashed", None) and not wants_recording("failed", "ok", None)
    assert wants_recording("all", "ok", None)
    with pytest.raises(ValueError, match="record must be one of"):
        wants_recording("some", "ok", None)


def test_group_stats_and_worst_flights():
    rows = [{"status": "ok", "final_position_error_m": e, "energy_bound_ratio_max": r,
             "certificate.held": h, "index": i}
            for i, (e, r, h) in enumerate([(0.01, 0.5, True), (0.03, 0.9, True),
                                           (0.02, 2.0, False)])]
    rows.append({"status": "crashed", "final_position_error_m": 0.001, "index": 3})
    s = group_stats(rows)
    assert s["flights"] == 4 and s["verdicts"] == {"ok": 3, "crashed": 1}
    assert s["final_error_median_m"] == pytest.approx(0.015)
    assert s["energy_ratio_max"] == 2.0
    assert s["certificate_held_share"] == pytest.approx(2 / 3)
    # the crashed row has no certificate: not applicable, not violated
    assert s["certificate_counts"] == {"held": 2, "violated": 1, "not_applicable": 1}
    assert s["unexplained_episodes"] is None
    assert s["collided"] is None
    rows[2]["certificate.conclusion.unexplained_episodes"] = 1
    rows[1]["certificate.conclusion.unexplained_episodes"] = 0
    assert group_stats(rows)["unexplained_episodes"] == 1
    line = stats_table({"g": rows})[2]
    assert "| 2 / 1 / 1 | 1 |" in line
    rows[3]["collided"] = True
    rows[0]["collided"] = False
    assert group_stats(rows)["collided"] == 1
    assert [r["index"] for r in worst_flights(rows, 3)] == [3, 1, 2]


# ------------------------------------------------------------------ engine (stand-in executor)
def _fake_result(settings: RunSettings, record: str) -> dict:
    status = "ok" if settings.seed % 2 == 0 else "crashed"
    files = {"summary.json": b"{}"}
    if wants_recording(record, status, None):
        files["recording.rrd"] = b"rrd"
    summary = {"status": status, "cost_J": 10.0 + settings.seed,
               "final_position_error_m": 0.1 * settings.seed,
               "certificate": {"held": status == "ok"}, "wall_time_s": 0.5,
               "settings": settings.to_dict()}
    return {"summary": summary, "error": None, "files": files,
            "code_version": None, "worker": "test", "wall_time_s": 0.5}


@pytest.fixture
def fake_executor(monkeypatch):
    """The pool's flights (fly_isolated) replaced by an in-process stand-in; ``calls``
    records the flights flown,
    ``interrupt_after`` raises KeyboardInterrupt after that many flights."""
    state = {"calls": [], "interrupt_after": None}

    def run_local(jobs, workers, on_result, **_):
        for key, (flight, record) in jobs:
            settings = flight.settings
            if state["interrupt_after"] is not None and len(state["calls"]) >= \
                    state["interrupt_after"]:
                raise KeyboardInterrupt
            state["calls"].append(settings.seed)
            if settings.seed == 3:
                on_result(key, {"summary": None, "error": "ValueError: boom", "files": {},
                                "code_version": None, "worker": "test", "wall_time_s": 0.0})
            else:
                on_result(key, _fake_result(settings, record))

    from decm_mj.experiments.store import driver, executors, isolated

    monkeypatch.setattr(executors, "run_local", run_local)
    monkeypatch.setattr(isolated, "fly_isolated", lambda jobs, workers, on_result, *_, **__:
                        run_local(jobs, workers, on_result))
    monkeypatch.setattr(driver, "prepare_plans", lambda flights, executor, **_: [])
    return state


def test_engine_table_resume_and_interrupt(tmp_path, fake_executor):
    spec = _spec(grid={"seed": [0, 1, 2, 3], "eeb": [0.1]})
    fake_executor["interrupt_after"] = 2
    with pytest.raises(CampaignInterrupted) as info:
        run_campaign(spec, tmp_path, jobs=1, progress=False, log=lambda *_: None)
    assert info.value.table.num_rows == 2  # the finished flights are kept
    assert (tmp_path / "results.parquet").exists()
    fake_executor["interrupt_after"] = None
    table = run_campaign(spec, tmp_path, jobs=1, progress=False, log=lambda *_: None)
    # the rerun flew only the missing ones, then recorded the worst flights without a
    # recording for the report (2 and 0: "crashed" 1 has its recording, 3 never flew)
    assert fake_executor["calls"] == [0, 1, 2, 3, 2, 0]
    rows = table.to_pylist()
    assert [r["seed"] for r in rows] == [0, 1, 2, 3]
    assert [r["status"] for r in rows] == ["ok", "crashed", "ok", "error"]
    assert [r["flown"] for r in rows] == [True, True, True, False]
    assert rows[3]["error"] == "ValueError: boom" and rows[0]["error"] is None
    assert rows[0]["certificate.held"] is True and rows[1]["cost_J"] == 11.0
    assert "settings.seed" not in table.column_names
    for name in ("results.parquet", "results.csv", "README.md", "campaign.json"):
        assert (tmp_path / name).is_file()
    history = json.loads((tmp_path / "campaign.json").read_text())["history"]
    assert [(h["to_fly"], h["finished"]) for h in history] == [(4, 2), (2, 4)]
    assert history[0]["interrupted"] and not history[1]["interrupted"]
    readme = (tmp_path / "README.md").read_text()
    assert "4 flights (1 could not be run)" in readme
    assert "figures/verdicts_per_axis.png" in readme  # for eeb; seeds are not plotted
    assert (tmp_path / "figures" / "verdicts_per_axis.png").read_bytes()[:4] == b"\x89PNG"
    # a flight that could not be run is retried next time; flown ones are not
    flights = expand(spec).flights
    assert load_finished(tmp_path, flight_address(resolve(flights[3]))) is None
    assert load_finished(tmp_path, flight_address(resolve(flights[0])))["status"] == "ok"
    run_campaign(spec, tmp_path, jobs=1, progress=False, log=lambda *_: None)
    assert fake_executor["calls"] == [0, 1, 2, 3, 2, 0, 3]
    assert table["recording"].to_pylist() == [f"{r['directory']}/recording.rrd" for r in rows[:3]
                                              ] + [None]
    assert "[recording](runs/" in readme
    # --record all: every finished flight has its recording: only 3 flies again
    table = run_campaign(spec, tmp_path, jobs=1, progress=False, record="all",
                         log=lambda *_: None)
    assert fake_executor["calls"] == [0, 1, 2, 3, 2, 0, 3, 3]
    # --record none never re-flies for a recording
    run_campaign(spec, tmp_path, jobs=1, progress=False, record="none", log=lambda *_: None)
    assert fake_executor["calls"] == [0, 1, 2, 3, 2, 0, 3, 3, 3]
    csv = (tmp_path / "results.csv").read_text().splitlines()
    assert len(csv) == 5 and csv[0].startswith('"index","name","flight","status"')
    assert not (tmp_path / "names.json").exists()  # a campaign's flights have no names


# ------------------------------------------------------------------ command line
def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "decm_mj.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[base]\ntask = "task1"\n[grid]\nseed = [0, 1, 2]\n')
    out = tmp_path / "out"
    cases = [
        ([str(tmp_path / "nope.toml")], "cannot read SPEC"),
        ([str(spec), "--max-runs", "2"], "3 flights, more than --max-runs 2"),
        ([str(spec), "--jobs", "0"], "jobs must be a positive integer"),
    ]
    for extra, needle in cases:
        proc = _cli("sweep", *extra, "--out", str(out))
        assert proc.returncode == 2, proc.stderr
        assert needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (out / "runs").exists()  # nothing ran


def test_cli_unreachable_ray_address_fails_fast(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[base]\ntask = "task1"\nduration = 0.1\n[grid]\nseed = [0]\n')
    # fails instead of waiting for the cluster: _cli raises TimeoutExpired after 60 s
    proc = _cli("sweep", str(spec), "--out", str(tmp_path / "o"), "--ray", "127.0.0.1:9",
                timeout=60)
    assert proc.returncode == 2
    assert "cannot reach the Ray cluster at 127.0.0.1:9" in proc.stderr
    assert not list((tmp_path / "o").glob("runs/*/row.json"))


# ------------------------------------------------------------------ acceptance (real flights)
ACCEPTANCE = """name = "acceptance"
[base]
task = "task1"
controller = "de-ccm"
duration = 1.0
start_noise = 0.3
[grid]
seed = [0, 1, 2]
delay_ms = [0, 5]
"""


@pytest.mark.slow
def test_pool_and_ray_give_the_same_table_and_the_rerun_flies_nothing(tmp_path):
    spec = tmp_path / "acceptance.toml"
    spec.write_text(ACCEPTANCE)
    pool_dir, ray_dir = tmp_path / "pool", tmp_path / "ray"
    first = _cli("sweep", str(spec), "--out", str(pool_dir), "--jobs", "2", "--quiet",
                 timeout=600)
    assert first.returncode == 0, first.stderr
    ray = _cli("sweep", str(spec), "--out", str(ray_dir), "--ray", "local", "--jobs", "2",
               "--quiet", timeout=600)
    assert ray.returncode == 0, ray.stderr
    flown = {p: p.stat().st_mtime_ns for p in pool_dir.glob("runs/*/*")}
    again = _cli("sweep", str(spec), "--out", str(pool_dir), "--jobs", "2", "--quiet",
                 timeout=600)
    assert again.returncode == 0 and "6 finished earlier, 0 to fly" in again.stdout
    # the rerun flew nothing: every stored flight's files are untouched
    assert {p: p.stat().st_mtime_ns for p in pool_dir.glob("runs/*/*")} == flown

    import pyarrow.parquet as pq

    a, b = pq.read_table(pool_dir / "results.parquet"), pq.read_table(ray_dir / "results.parquet")
    assert a.num_rows == b.num_rows == 6
    assert a.column_names == b.column_names
    cols = comparable_columns(a.column_names)
    assert {"status", "cost_J", "final_position_error_m", "seed", "delay_ms"} <= set(cols)
    for c in cols:
        assert a[c].to_pylist() == b[c].to_pylist(), c
    assert len(set(a["final_position_error_m"].to_pylist())) == 6  # seeds differ
    assert a["worker"].to_pylist() != b["worker"].to_pylist()
    for d in (pool_dir, ray_dir):
        assert (d / "results.csv").is_file() and (d / "README.md").is_file()
        rows = json.loads((d / "campaign.json").read_text())
        assert rows["flights"] == 6


@pytest.mark.slow
def test_paper_suite_runs_on_ray_with_the_pools_numbers(tmp_path):
    """The suite's flights on Ray: same records as on the local pool (timing aside)."""
    from decm_mj.experiments.paper.config import Experiment
    from decm_mj.experiments.paper.flights import run_experiments
    from decm_mj.experiments.store.executors import PoolExecutor, RayExecutor

    experiments = [
        Experiment("tiny/de-ccm", RunSettings(task="task1", duration=0.3), ("tracking",)),
        Experiment("tiny/rccm", RunSettings(task="task1", controller="rccm", duration=0.3),
                   ("tracking",), recording=False),
    ]
    pool = run_experiments(experiments, tmp_path / "pool", PoolExecutor(2), progress=False)[0]
    ray = run_experiments(experiments, tmp_path / "ray", RayExecutor("local", 2, 2),
                          progress=False)[0]
    for a, b in zip(pool, ray, strict=True):
        assert a.status == b.status and a.status in ("ok", "failed")
        keys = comparable_columns(a.summary)
        assert {k: a.summary[k] for k in keys if k != "recording"} == \
            {k: b.summary[k] for k in keys if k != "recording"}
        assert a.derived == b.derived
        assert (tmp_path / "ray" / b.directory / "rollout.npz").exists()
    assert (tmp_path / "ray" / "by-name/tiny/de-ccm/recording.rrd").exists()
    assert not (tmp_path / "ray" / "by-name/tiny/rccm/recording.rrd").exists()
    assert a.directory == b.directory  # the same content address on both executors


@pytest.mark.slow
def test_ctrl_c_keeps_finished_flights_and_the_rerun_resumes(tmp_path):
    import os
    import signal

    spec = tmp_path / "s.toml"
    spec.write_text('[base]\ntask = "task1"\nduration = 1.0\nstart_noise = 0.2\n'
                    '[grid]\nseed = [0, 1, 2, 3, 4, 5]\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "decm_mj.cli", "sweep", str(spec), "--out",
                             str(out), "--jobs", "1", "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.time() + 300
    while not list(out.glob("runs/*/row.json")) and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    finished = len(list(out.glob("runs/*/row.json")))
    assert 1 <= finished < 6 and "interrupted" in stdout
    import pyarrow.parquet as pq

    assert pq.read_table(out / "results.parquet").num_rows == finished
    again = _cli("sweep", str(spec), "--out", str(out), "--jobs", "1", "--quiet", timeout=600)
    assert again.returncode == 0
    assert f"{finished} finished earlier, {6 - finished} to fly" in again.stdout
    assert pq.read_table(out / "results.parquet").num_rows == 6


def test_wider_record_reflies_flights_without_recording(tmp_path, fake_executor, monkeypatch):
    from decm_mj.experiments.campaign import readme

    monkeypatch.setattr(readme, "WORST_FLIGHTS", 1)
    spec = _spec(grid={"seed": [0, 2, 4, 1]})  # statuses ok, ok, ok, crashed
    run_campaign(spec, tmp_path, jobs=1, progress=False, log=lambda *_: None)
    # the worst flight (crashed seed 1) is recorded under --record failed: nothing re-flown
    assert fake_executor["calls"] == [0, 2, 4, 1]
    table = run_campaign(spec, tmp_path, jobs=1, progress=False, record="all",
                         log=lambda *_: None)
    assert fake_executor["calls"] == [0, 2, 4, 1, 0, 2, 4]
    assert all(table["recording"].to_pylist())


# ------------------------------------------------------------------ executors
def _square_or_die(value: int) -> int:
    """A job: value**2, or the worker process dies for a negative value."""
    if value < 0:
        import os

        os._exit(3)
    return value * value


def test_local_executor_runs_any_job_and_survives_a_dying_worker():
    """Plan preparation uses the flights' executor with its own job function: a worker that
    dies breaks the pool, the others are retried, the dying job gets ``crashed``."""
    from decm_mj.experiments.store.executors import ATTEMPTS, run_local

    results, crashes = {}, []

    def crashed(exc):
        crashes.append(type(exc).__name__)
        return "crashed"

    run_local([(0, (2,)), (1, (-1,)), (2, (3,))], 2, results.__setitem__,
              fn=_square_or_die, crashed=crashed)
    assert results == {0: 4, 1: "crashed", 2: 9}
    assert crashes == ["BrokenProcessPool"] and ATTEMPTS >= 3



def test_a_job_in_flight_beside_a_dying_worker_is_never_blamed(monkeypatch):
    """A pool break fails every job in flight at once and does not say whose process died.
    Here (a pool that breaks exactly so, deterministically) job 0 is always in flight
    beside the dying job 1: only a break with one job in flight counts, so job 1 alone is
    crashed, after ATTEMPTS breaks of its own, and job 0 gets its result."""
    import concurrent.futures as cf
    from concurrent.futures.process import BrokenProcessPool

    from decm_mj.experiments.store.executors import ATTEMPTS, run_local

    in_flight, pools, breaks = [], [], []

    class Pool:
        def __init__(self, **_):
            pools.append(self)

        def submit(self, fn, *args):
            future = cf.Future()
            in_flight.append((future, fn, args))
            return future

        def shutdown(self, **_):
            pass

    def wait(futures, return_when):
        dies = any(args[0] < 0 for _, _, args in in_flight)
        if dies:
            breaks.append(len(in_flight))
        for future, fn, args in in_flight:
            if dies:
                future.set_exception(BrokenProcessPool("a worker died"))
            else:
                future.set_result(fn(*args))
        done = {future for future, _, _ in in_flight}
        in_flight.clear()
        return done, set()

    monkeypatch.setattr(cf, "ProcessPoolExecutor", Pool)
    monkeypatch.setattr(cf, "wait", wait)
    results = {}
    run_local([(0, (2,)), (1, (-1,)), (2, (3,))], 2, results.__setitem__,
              fn=_square_or_die, crashed=lambda exc: type(exc).__name__)
    assert results == {0: 4, 1: "BrokenProcessPool", 2: 9}
    # the shared break (all three in flight), then job 1's own ones, each alone in flight
    assert breaks == [3] + [1] * ATTEMPTS and len(pools) >= 1 + ATTEMPTS

def test_plans_are_looked_up_in_the_driver_and_only_missing_ones_are_made(monkeypatch):
    from decm_mj.experiments.store import executors, plans

    made = []
    monkeypatch.setattr(plans, "_cached", lambda request: request.task == "task1")
    monkeypatch.setattr(executors, "run_inline", lambda jobs, on_result, fn: [
        made.append(args) or on_result(i, {"status": "ok", "hit": False, "wall_time_s": 1.0,
                                           "reason": None}) for i, args in jobs])
    flights = [resolve(RunSettings(task="task1")), resolve(RunSettings(task="task2", seed=1)),
               resolve(RunSettings(task="task2", seed=2))]
    result = plans.prepare_plans(flights, executors.PoolExecutor(1))
    # one job per distinct plan (the identity stated by the plan request), misses only
    assert [a[0].identity for a in made] == [("task2", "none", "body", 0.0, "consistent")]
    assert [(p["task"], p["hit"]) for p in result] == [("task1", True), ("task2", False)]
