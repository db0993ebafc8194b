"""Campaigns fly batches: the flights that can share a batch fly together in one worker on
the batched closed loop, the others alone, into one store and one table whose rows are
those of the flights flown alone (every comparable column); on the process pool, on Ray
and in this process. A batch whose worker dies flies again one flight per job; a flight
whose set-up fails in a batch gets its own error; a batch that raises as a whole flies its
flights alone. Batching is an executor option: it changes no flight's address."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

from decm_mj.experiments.campaign import SpecError, expand, run_campaign
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store import batches
from decm_mj.experiments.store.address import flight_address
from decm_mj.experiments.store.batches import BATCHED, BatchOptions, plan_work, split_work
from decm_mj.experiments.store.executors import run_local
from decm_mj.experiments.store.table import comparable_columns

HERE = Path(__file__).resolve().parent
FIXTURES = HERE / "plugin_fixtures"
TRACKER = "fixture_controller:make_tracker"
#: DE-CCM flights (batched) and a Python plugin controller's (alone), 1 s each
MIXED = {"name": "mixed", "base": {"task": "task1", "duration": 1.0, "start_noise": 0.3},
         "grid": {"controller": ["de-ccm", TRACKER], "seed": [0, 1, 2, 3]}}
QUIET = {"record": "none", "report": False, "progress": False, "log": lambda *_: None}


@pytest.fixture(scope="module")
def on_path():
    """The plugin's module importable here and in spawned workers."""
    mp = pytest.MonkeyPatch()
    mp.syspath_prepend(str(FIXTURES))
    mp.setenv("PYTHONPATH", os.pathsep.join(
        [str(FIXTURES), str(HERE.parent), os.environ.get("PYTHONPATH", "")]))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def alone(on_path, tmp_path_factory):
    """The mixed campaign, every flight alone in this process (no batches)."""
    out = tmp_path_factory.mktemp("alone")
    return out, run_campaign(MIXED, out, inline=True, **QUIET)


@pytest.fixture(scope="module")
def pooled(on_path, tmp_path_factory):
    """The mixed campaign on 2 local workers with batches of up to 8 flights."""
    out = tmp_path_factory.mktemp("pool")
    return out, run_campaign(MIXED, out, jobs=2, batch_size=8, **QUIET)


def _differing(a, b) -> list[str]:
    cols = comparable_columns(a.column_names)
    assert a.column_names == b.column_names
    assert {"status", "cost_J", "final_position_error_m", "controller", "seed",
            "certificate.held", "flight", "directory"} <= set(cols)
    return [c for c in cols if a[c].to_pylist() != b[c].to_pylist()]


def test_the_mixed_campaign_plans_batches_of_de_ccm_and_flies_the_plugin_alone(on_path):
    flights = expand(MIXED).resolved
    jobs = [(i, f, "none") for i, f in enumerate(flights)]
    works = plan_work(jobs, BatchOptions(size=8), workers=2)
    de_ccm = [i for i, f in enumerate(flights) if f.settings.controller == "de-ccm"]
    batched = [key for key, _ in works if len(key) > 1]
    # four DE-CCM flights in two batches of two (one per worker), each plugin flight alone
    assert sorted(i for key in batched for i in key) == de_ccm
    assert [len(key) for key in batched] == [2, 2]
    assert sorted(key for key, _ in works if len(key) == 1) == [
        (i,) for i in range(len(flights)) if i not in de_ccm]
    assert plan_work(jobs, BatchOptions(), workers=2) == [((i,), ([j], 1)) for i, j in
                                                          enumerate(jobs)]


def test_a_batched_pool_campaign_equals_the_flights_flown_alone(alone, pooled):
    out, table = pooled
    assert table.num_rows == 8 and set(table["status"].to_pylist()) == {"ok"}
    assert _differing(table, alone[1]) == []
    rows = table.to_pylist()
    assert all(r["worker"].endswith(BATCHED) for r in rows if r["controller"] == "de-ccm")
    assert not any(r["worker"].endswith(BATCHED) for r in rows if r["controller"] == TRACKER)
    assert '"batch_size": 8' in (out / "campaign.json").read_text()


def _resumed(out: Path, **executor) -> tuple[list[str], object]:
    lines: list[str] = []
    flown = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/*")}
    table = run_campaign(MIXED, out, **{**QUIET, "log": lines.append}, **executor)
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/*")} == flown  # nothing flew
    return lines, table


def test_batching_changes_no_address_and_resumes_per_flight(alone, pooled):
    out, table = pooled
    flights = expand(MIXED).resolved
    assert table["flight"].to_pylist() == [flight_address(f) for f in flights]
    lines, again = _resumed(out, jobs=2, batch_size=8)
    assert "8 finished earlier, 0 to fly" in lines[0]
    assert _differing(again, table) == []
    # the store flown without batches resumes every flight under batches, and back
    lines, _ = _resumed(alone[0], jobs=2, batch_size=8)
    assert "8 finished earlier, 0 to fly" in lines[0]
    lines, _ = _resumed(out, inline=True)
    assert "8 finished earlier, 0 to fly" in lines[0]


def test_a_batched_campaign_in_this_process_equals_the_flights_flown_alone(alone, tmp_path):
    table = run_campaign(MIXED, tmp_path / "inline", inline=True, batch_size=4,
                         batch_threads=2, **QUIET)
    assert _differing(table, alone[1]) == []


@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="Ray is not installed in this environment")
def test_a_batched_campaign_on_ray_local_equals_the_pool(pooled, tmp_path):
    _, pool = pooled
    table = run_campaign(MIXED, tmp_path / "ray", ray="local", jobs=2, batch_size=8,
                         **QUIET)
    assert _differing(table, pool) == []
    rows = table.to_pylist()
    assert all(r["worker"].endswith(BATCHED) for r in rows if r["controller"] == "de-ccm")


def test_bad_batch_options_are_one_line_errors(tmp_path):
    with pytest.raises(SpecError, match="--batch-size must be a whole number >= 1, got 0"):
        run_campaign(MIXED, tmp_path / "x", batch_size=0, **QUIET)
    with pytest.raises(ValueError, match="--batch-threads must be a whole number >= 1"):
        BatchOptions(size=4, threads=1.5)


# ---- a batch that fails --------------------------------------------------------------
def dies_in_a_batch(batch, threads, plan_files=None):
    """A worker's job that kills its process when given more than one flight."""
    if len(batch) > 1:
        os._exit(3)
    return [(job[0], {"flight": job[0], "pid": os.getpid()}) for job in batch]


def test_a_batch_whose_worker_dies_flies_again_one_flight_per_job(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(HERE), str(HERE.parent), os.environ.get("PYTHONPATH", "")]))
    from test_batch_campaign import dies_in_a_batch as job  # importable by the workers

    works = [((0, 1, 2), ([(0, None, "none"), (1, None, "none"), (2, None, "none")], 1)),
             ((3,), ([(3, None, "none")], 1))]
    got: dict = {}

    def on_result(key, result):
        for i, r in result:
            assert i not in got
            got[i] = r

    run_local(works, 2, on_result, fn=job, split=split_work)
    assert sorted(got) == [0, 1, 2, 3]
    assert all(got[i]["flight"] == i for i in got)
    assert split_work((3,), works[1][1]) is None


def _short(n: int) -> list:
    return [resolve(RunSettings(task="task1", duration=0.2, seed=s, start_noise=0.2))
            for s in range(n)]


def test_a_flight_whose_set_up_fails_in_a_batch_gets_its_own_error(monkeypatch):
    from decm_mj.experiments import flight as flight_mod

    flights = _short(3)
    real = flight_mod.set_up

    def set_up(flight, *args, **kwargs):
        if flight is flights[1]:
            raise ValueError("no plan for this one")
        return real(flight, *args, **kwargs)

    monkeypatch.setattr(flight_mod, "set_up", set_up)
    out = dict(batches.fly_batch_job([(i, f, "none") for i, f in enumerate(flights)], 1))
    assert out[1]["summary"] is None and "no plan for this one" in out[1]["error"]
    assert [out[i]["summary"]["status"] for i in (0, 2)] == ["ok", "ok"]
    assert out[0]["worker"].endswith(BATCHED) and out[2]["worker"].endswith(BATCHED)


def test_a_batch_that_raises_flies_its_flights_alone(monkeypatch):
    from decm_mj.experiments import batch_flights
    from decm_mj.experiments.store.worker import fly_job

    def broken(*args, **kwargs):
        raise RuntimeError("the batch broke")

    flights = _short(2)
    monkeypatch.setattr(batch_flights, "fly_set_up", broken)
    out = dict(batches.fly_batch_job([(i, f, "none") for i, f in enumerate(flights)], 1))
    for i, f in enumerate(flights):
        assert out[i]["error"] is None and not out[i]["worker"].endswith(BATCHED)
        alone = fly_job(resolve(f.settings), "none")["summary"]
        assert out[i]["summary"]["final_position_error_m"] == alone["final_position_error_m"]
        assert out[i]["summary"]["cost_J"] == alone["cost_J"]


def test_flights_of_one_plan_in_a_batch_load_it_once(monkeypatch):
    """A batch job loads a cached plan once for the flights of its identity (task2's own
    plan besides), and its flights equal the same flights flown alone."""
    from decm_mj.experiments.resolve import PlanRequest
    from decm_mj.experiments.store.worker import fly_job

    flights = [*_short(3), resolve(RunSettings(task="task2", duration=0.2, seed=9))]
    for f in flights:
        f.plan_request.make()  # in the cache, as the driver leaves them
    made = []
    real = PlanRequest.make

    def make(self, **kwargs):
        made.append(self.identity)
        return real(self, **kwargs)

    monkeypatch.setattr(PlanRequest, "make", make)
    out = dict(batches.fly_batch_job([(i, f, "none") for i, f in enumerate(flights)], 1))
    assert sorted(made) == sorted({f.plan_request.identity for f in flights})
    assert len(made) == 2
    monkeypatch.setattr(PlanRequest, "make", real)
    for i, f in enumerate(flights):
        alone = fly_job(resolve(f.settings), "none")["summary"]
        for key in ("status", "cost_J", "final_position_error_m", "min_clearance_m"):
            assert out[i]["summary"][key] == alone[key], key


def test_the_worst_flights_are_recorded_in_a_batch_too(monkeypatch, tmp_path):
    """The report's worst flights, flown again to record them, fly with the campaign's
    batches: their rows keep the batched worker and every comparable column."""
    from decm_mj.experiments.campaign import readme

    monkeypatch.setattr(readme, "WORST_FLIGHTS", 2)
    spec = {"name": "worst", "base": {"task": "task1", "duration": 0.2, "start_noise": 0.2},
            "grid": {"seed": [0, 1, 2]}}
    first = run_campaign(spec, tmp_path / "plain", inline=True, batch_size=4, record="none",
                         report=False, progress=False, log=lambda *_: None)
    table = run_campaign(spec, tmp_path / "worst", inline=True, batch_size=4,
                         record="failed", progress=False, log=lambda *_: None)
    rows = table.to_pylist()
    recorded = [r for r in rows if r["recording"]]
    assert len(recorded) == 2
    assert all(r["worker"].endswith(BATCHED) for r in rows)
    assert set(_differing(first, table)) <= {"recording"}  # the files, nothing flown
