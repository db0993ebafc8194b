"""A store that verifies itself: one writer at a time (the lock, two SPECs refused unless
merged), checksums of every flight's files checked on resume (a truncated rollout flies
again; rows older than the checksums are checked by loading and then given them), readers
that name what they cannot read, paths from rows, names and manifests kept inside the
store, two processes on one store losing no row, and a damaged plan-cache entry moved aside
and made again."""

from __future__ import annotations

import json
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
from decm_mj.experiments.store.address import flight_address
from decm_mj.experiments.store.checksums import CHECKSUMS_KEY
from decm_mj.experiments.store.driver import fly_store
from decm_mj.experiments.store.executors import InlineExecutor
from decm_mj.experiments.store.lock import LOCK_FILE, StoreLock, StoreLocked
from decm_mj.experiments.store.paths import OutsideStore
from decm_mj.experiments.store.record_modes import ROLLOUT_ONLY

ROOT = Path(__file__).resolve().parent.parent
SHORT = 0.05  # s of flight


def _flights(*seeds: int) -> list:
    return [resolve(RunSettings(task="task1", duration=SHORT, seed=s)) for s in seeds]


def _fly(out: Path, flights, lines: list | None = None, **kw):
    log = (lambda line: lines.append(line)) if lines is not None else (lambda *_: None)
    return fly_store(flights, out, InlineExecutor(), progress=False, log=log, **kw)


def _tree(path: Path) -> dict[str, tuple[int, bytes]]:
    """{relative path: (mtime_ns, bytes)} of every file under ``path`` (no links followed)."""
    return {str(p.relative_to(path)): (p.lstat().st_mtime_ns, p.read_bytes())
            for p in sorted(path.rglob("*")) if p.is_file() and not p.is_symlink()}


# ---------------------------------------------------------------------------- the lock
def test_a_second_writer_is_refused_naming_the_store_and_the_holder(tmp_path):
    with StoreLock(tmp_path) as first:
        assert first.held and (tmp_path / LOCK_FILE).read_text().strip() == str(os.getpid())
        with pytest.raises(StoreLocked) as info:
            StoreLock(tmp_path).acquire()
        text = str(info.value)
        assert "\n" not in text and str(tmp_path) in text and str(os.getpid()) in text
        tic = time.monotonic()
        with pytest.raises(StoreLocked, match=r"after waiting 0\.5 s"):
            StoreLock(tmp_path, wait_s=0.5).acquire()
        assert time.monotonic() - tic >= 0.5
        with pytest.raises(StoreLocked):  # the driver takes the lock too
            _fly(tmp_path, _flights(0))
        with first:  # re-entrant in the holder
            pass
        assert first.held
    with StoreLock(tmp_path):  # released: the next writer gets it
        pass


@pytest.mark.parametrize("wait", [-1, float("nan"), float("inf"), "1", True])
def test_a_bad_lock_wait_is_named(tmp_path, wait):
    with pytest.raises(ValueError, match="wait must be a finite number") as info:
        StoreLock(tmp_path, wait_s=wait)
    assert repr(wait) in str(info.value)


def test_the_lock_of_a_killed_holder_is_free(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from decm_mj.experiments.store.lock import StoreLock
            StoreLock({str(tmp_path)!r}).acquire()
            print("held", flush=True)
            time.sleep(600)
        """)], stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(StoreLocked, match=f"process {holder.pid} "):
            StoreLock(tmp_path).acquire()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    with StoreLock(tmp_path):  # kill -9 released it: no stale lock
        pass


def test_the_cli_refuses_a_locked_store_in_one_line(tmp_path, capsys):
    from decm_mj.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text('[base]\ntask = "task1"\nduration = 0.05\n[grid]\nseed = [0]\n')
    out = tmp_path / "camp"
    with StoreLock(out):
        assert main(["sweep", str(spec), "--out", str(out), "--quiet", "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and str(os.getpid()) in err[0]


def test_two_specs_share_a_store_only_when_merged(tmp_path):
    from decm_mj.experiments.campaign import run_campaign
    from decm_mj.experiments.campaign.spec import SpecError

    first = {"base": {"task": "task1", "duration": SHORT}, "grid": {"seed": [0]}}
    second = {"base": {"task": "task1", "duration": SHORT}, "grid": {"seed": [1]}}
    kw = {"inline": True, "progress": False, "report": False, "log": lambda *_: None}
    run_campaign(first, tmp_path, **kw)
    with pytest.raises(SpecError, match="--merge") as info:
        run_campaign(second, tmp_path, **kw)
    assert str(tmp_path) in str(info.value)
    assert len(list(tmp_path.glob("runs/*/row.json"))) == 1  # refused before any flight
    run_campaign(second, tmp_path, merge=True, **kw)
    meta = json.loads((tmp_path / "campaign.json").read_text())
    assert meta["spec"]["grid"] == {"seed": [1]}
    assert [s["grid"] for s in meta["merged_specs"]] == [{"seed": [0]}]
    run_campaign(first, tmp_path, **kw)  # a SPEC flown into this store before: no --merge
    assert len(list(tmp_path.glob("runs/*/row.json"))) == 2


def test_the_driver_itself_lets_two_flight_lists_share_a_store(tmp_path):
    """The paper suite's quick and full runs share their store: the driver has no SPEC."""
    _fly(tmp_path, _flights(0))
    run = _fly(tmp_path, _flights(0, 1))
    assert run.resumed == {0} and run.flown == {1}


# ----------------------------------------------------------------------- the checksums
def test_a_truncated_rollout_under_an_intact_row_is_flown_again(tmp_path):
    flights = _flights(0, 1)
    run = _fly(tmp_path, flights, record=ROLLOUT_ONLY)
    row0 = json.loads((tmp_path / run.rows[0]["directory"] / "row.json").read_text())
    assert set(row0[CHECKSUMS_KEY]) == {"summary.json", "rollout.npz", "error_series.json"}
    assert CHECKSUMS_KEY not in run.rows[0]  # not a column of the table
    rollout = tmp_path / run.rows[0]["directory"] / "rollout.npz"
    good = rollout.read_bytes()
    rollout.write_bytes(good[: len(good) // 2])
    lines: list[str] = []
    again = _fly(tmp_path, flights, lines, record=ROLLOUT_ONLY)
    assert again.flown == {0} and again.resumed == {1}
    assert any(run.rows[0]["directory"] in line and "rollout.npz" in line for line in lines)
    assert rollout.read_bytes() == good  # flown again: the same deterministic file
    assert _fly(tmp_path, flights, record=ROLLOUT_ONLY).resumed == {0, 1}


def test_a_changed_summary_and_a_missing_rollout_are_flown_again(tmp_path):
    flights = _flights(0, 1)
    run = _fly(tmp_path, flights, record=ROLLOUT_ONLY)
    summary = tmp_path / run.rows[0]["directory"] / "summary.json"
    summary.write_text(summary.read_text().replace('"status"', '"status" ', 1))
    (tmp_path / run.rows[1]["directory"] / "rollout.npz").unlink()
    lines: list[str] = []
    again = _fly(tmp_path, flights, lines, record=ROLLOUT_ONLY)
    assert again.flown == {0, 1}
    assert any("summary.json does not match" in line for line in lines)
    assert any("rollout.npz is missing" in line for line in lines)



def test_an_intact_store_flies_nothing_and_a_changed_error_series_flies_again(tmp_path):
    """The error series every stored flight keeps is among the checked files: an intact
    store resumes without flying (it was refused as "not a flight file" and flown again),
    a changed series is named and flown again."""
    flights = _flights(0, 1)
    run = _fly(tmp_path, flights, record=ROLLOUT_ONLY)
    series = tmp_path / run.rows[0]["directory"] / "error_series.json"
    assert "error_series.json" in json.loads(
        (series.parent / "row.json").read_text())[CHECKSUMS_KEY]
    assert _fly(tmp_path, flights, record=ROLLOUT_ONLY).flown == set()
    series.write_text(series.read_text().replace("[", "[ ", 1))
    lines: list[str] = []
    assert _fly(tmp_path, flights, lines, record=ROLLOUT_ONLY).flown == {0}
    assert any("error_series.json does not match" in line for line in lines)

def test_rows_without_checksums_are_checked_by_loading_then_given_them(tmp_path):
    flights = _flights(0, 1)
    run = _fly(tmp_path, flights, record=ROLLOUT_ONLY)
    folders = [tmp_path / run.rows[i]["directory"] for i in (0, 1)]
    for folder in folders:  # rows as written before the checksums existed
        row = json.loads((folder / "row.json").read_text())
        del row[CHECKSUMS_KEY]
        (folder / "row.json").write_text(json.dumps(row))
    blob = (folders[0] / "rollout.npz").read_bytes()
    (folders[0] / "rollout.npz").write_bytes(blob[:-200])
    lines: list[str] = []
    again = _fly(tmp_path, flights, lines, record=ROLLOUT_ONLY)
    assert again.flown == {0} and again.resumed == {1}
    assert any("rollout.npz cannot be loaded" in line for line in lines)
    import hashlib

    adopted = json.loads((folders[1] / "row.json").read_text())[CHECKSUMS_KEY]
    assert adopted == {name: hashlib.sha256((folders[1] / name).read_bytes()).hexdigest()
                       for name in ("error_series.json", "rollout.npz", "summary.json")}
    assert CHECKSUMS_KEY in json.loads((folders[0] / "row.json").read_text())  # flown anew


def test_an_unreadable_row_is_named_and_flown_again(tmp_path):
    flights = _flights(0)
    run = _fly(tmp_path, flights)
    (tmp_path / run.rows[0]["directory"] / "row.json").write_text("{not json")
    lines: list[str] = []
    assert _fly(tmp_path, flights, lines).flown == {0}
    assert any(run.rows[0]["directory"] in line and "row.json cannot be read" in line
               for line in lines)


# --------------------------------------------------------------------------- readers
def test_readers_name_the_flight_and_file_they_cannot_read(tmp_path, capsys):
    from types import SimpleNamespace

    from decm_mj.experiments.paper.flights import record_from_row
    from decm_mj.experiments.store.folders import stored_summary

    run = _fly(tmp_path, _flights(0), record=ROLLOUT_ONLY)
    row = run.rows[0]
    folder = tmp_path / row["directory"]
    (folder / "rollout.npz").write_bytes(b"not a zip")
    experiment = SimpleNamespace(name="tiny/one", settings=RunSettings(duration=SHORT),
                                 groups=("tracking",))
    record = record_from_row(tmp_path, experiment, row)  # goes on without the rollout
    assert record.summary is not None and record.derived == {}
    err = capsys.readouterr().err
    assert row["directory"] in err and "rollout.npz cannot be read" in err
    (folder / "summary.json").write_text("[1, 2")
    lines: list[str] = []
    assert stored_summary(tmp_path, row, log=lines.append) is None
    assert len(lines) == 1 and row["directory"] in lines[0] and "summary.json" in lines[0]
    assert stored_summary(tmp_path, {**row, "directory": "../elsewhere"},
                          log=lines.append) is None
    assert "outside" in lines[-1] or "not a relative path" in lines[-1]


# ----------------------------------------------------------------- paths inside the store
def test_a_row_naming_a_folder_outside_is_refused_and_touches_nothing_outside(tmp_path):
    out, outside = tmp_path / "store", tmp_path / "outside"
    (outside / "runs" / "x").mkdir(parents=True)
    (outside / "runs" / "x" / "summary.json").write_text('{"status": "ok"}')
    flights = _flights(0)
    run = _fly(out, flights)
    row_file = out / run.rows[0]["directory"] / "row.json"
    row = json.loads(row_file.read_text())
    for directory in ("../outside/runs/x", str(outside / "runs" / "x")):
        row_file.write_text(json.dumps({**row, "directory": directory}))
        before = _tree(outside)
        lines: list[str] = []
        again = _fly(out, flights, lines)
        assert again.flown == {0}
        assert any("refused" in line for line in lines)
        assert _tree(outside) == before


def test_a_by_name_folder_linked_outside_is_refused_before_any_flight(tmp_path):
    out, outside = tmp_path / "store", tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("mine")
    out.mkdir()
    (out / "by-name").symlink_to(outside, target_is_directory=True)
    before = _tree(outside)
    with pytest.raises(OutsideStore, match="symbolic link") as info:
        _fly(out, _flights(0), names=["study/one"])
    assert "\n" not in str(info.value)
    assert _tree(outside) == before and sorted(os.listdir(outside)) == ["keep.txt"]
    assert not (out / "runs").exists()  # nothing flown


def test_a_name_link_pointing_outside_is_replaced_not_followed(tmp_path):
    out, outside = tmp_path / "store", tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("mine")
    (out / "by-name").mkdir(parents=True)
    (out / "by-name" / "one").symlink_to(outside, target_is_directory=True)
    before = _tree(outside)
    run = _fly(out, _flights(0), names=["one"])
    assert (out / "by-name" / "one").resolve() == (out / run.rows[0]["directory"]).resolve()
    assert _tree(outside) == before


def test_overwrite_checks_the_whole_manifest_before_removing_anything(tmp_path):
    from decm_mj.experiments.outputs import MANIFEST, land, remove_listed, staging_dir

    folder, victim = tmp_path / "run", tmp_path / "victim.txt"
    folder.mkdir()
    victim.write_text("not yours")
    (folder / "summary.json").write_text("{}")
    for bad in ("../victim.txt", str(victim), "sub/../../victim.txt"):
        (folder / MANIFEST).write_text(json.dumps({"written_by": "x",
                                                   "files": ["summary.json", bad]}))
        with pytest.raises(ValueError, match="nothing was removed") as info:
            remove_listed(folder)
        assert repr(bad) in str(info.value)
        staged = staging_dir(folder)
        (staged / MANIFEST).write_text(json.dumps({"written_by": "x", "files": []}))
        with pytest.raises(ValueError):
            land(staged, folder, overwrite=True)
        assert victim.read_text() == "not yours" and (folder / "summary.json").is_file()
    (folder / MANIFEST).write_text(json.dumps({"written_by": "x", "files": ["summary.json"]}))
    assert remove_listed(folder) == ["summary.json"] and victim.is_file()


# ------------------------------------------------------------ two processes, one store
_SWEEP = """
import sys
from decm_mj.experiments.campaign import run_campaign
seeds = [int(s) for s in sys.argv[2].split(",")]
spec = {{"base": {{"task": "task1", "duration": {duration}}}, "grid": {{"seed": seeds}}}}
run_campaign(spec, sys.argv[1], inline=True, progress=False, report=False, merge=True,
             lock_wait_s=300, log=lambda *_: None)
"""


def test_two_sweeps_on_one_store_lose_no_row(tmp_path):
    """Two processes fly two SPECs into one store at the same time (``--merge``, the second
    waiting for the lock): every flight of both keeps its intact row."""
    script = _SWEEP.format(duration=SHORT)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    seeds = ("0,1,2", "2,3,4")
    procs = [subprocess.Popen([sys.executable, "-c", script, str(tmp_path), s], env=env,
                              stderr=subprocess.PIPE, text=True) for s in seeds]
    for p in procs:
        assert p.wait(timeout=600) == 0, p.stderr.read()
    addresses = {flight_address(f) for f in _flights(0, 1, 2, 3, 4)}
    rows = [json.loads(p.read_text()) for p in tmp_path.glob("runs/*/row.json")]
    assert {r["flight"] for r in rows} == addresses
    from decm_mj.experiments.store.resume import finished_rows

    assert len(finished_rows(tmp_path, sorted(addresses), ["failed"] * 5)) == 5
    meta = json.loads((tmp_path / "campaign.json").read_text())
    assert len(meta["merged_specs"]) == 1


# ---------------------------------------------------------------- the plan cache entries
def test_a_damaged_plan_cache_entry_is_named_moved_aside_and_made_again(tmp_path,
                                                                        monkeypatch):
    from decm_mj.experiments.store.plans import CORRUPT_SUFFIX, prepare_plans
    from decm_mj.fileio import CACHE_ENV

    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    # a plan the package does not ship (state margin 0.02): made into the user cache
    flights = [resolve(RunSettings(task="task1", duration=SHORT, state_margin=0.02))]
    first = prepare_plans(flights, InlineExecutor(), log=lambda *_: None)
    assert first[0]["status"] == "ok" and not first[0]["hit"]
    cache = tmp_path / "cache" / "plans"
    reference = sorted(cache.glob("consistent-*.npz"))
    plan = sorted(set(cache.glob("*.npz")) - set(reference))
    assert len(plan) == 1 and len(reference) == 1  # the plan and its consistent reference
    for entry in (plan[0], reference[0]):
        blob = entry.read_bytes()
        entry.write_bytes(blob[: len(blob) // 3])
        lines: list[str] = []
        again = prepare_plans(flights, InlineExecutor(), log=lines.append)
        assert again[0]["status"] == "ok"
        assert not (again[0]["hit"] and again[0]["reference_hit"])  # made again
        assert any(str(entry) in line and "moved aside" in line for line in lines)
        assert entry.with_name(entry.name + CORRUPT_SUFFIX).is_file()
        assert entry.read_bytes() != blob[: len(blob) // 3]
        made = prepare_plans(flights, InlineExecutor(), log=lines.append)[0]
        assert made["hit"] and made["reference_hit"]


def test_half_written_files_of_a_killed_writer_are_removed_by_the_next(tmp_path):
    import tempfile

    run = _fly(tmp_path, _flights(0), names=["one"])
    folder = tmp_path / run.rows[0]["directory"]
    left = [Path(tempfile.mkstemp(dir=folder, prefix=".rollout.npz.", suffix=".npz")[1]),
            Path(tempfile.mkstemp(dir=tmp_path, prefix=".results.csv.", suffix=".tmp")[1]),
            tmp_path / "by-name" / ".one.tmp"]
    left[2].symlink_to("../runs")
    keep = [tmp_path / ".hidden", folder / "notes.txt", tmp_path / ".notes.txt.tmp"]
    for path in keep:
        path.write_text("the user's")
    lines: list[str] = []
    assert _fly(tmp_path, _flights(0), lines, names=["one"]).resumed == {0}
    assert not any(p.exists() or p.is_symlink() for p in left)
    assert all(p.read_text() == "the user's" for p in keep)
    assert any("removed 3 half-written" in line for line in lines)
