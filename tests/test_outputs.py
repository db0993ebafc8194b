"""Output folders are never mixed or lost: --out checked before any flight, manifests,
--overwrite removes only listed files, atomic landing, Ctrl-C keeps what was computed."""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from decm_mj import cli
from decm_mj.experiments import outputs

ROOT = Path(__file__).resolve().parent.parent
SHORT_LQR = ["run", "--task", "task1", "--controller", "lqr", "--duration", "0.02", "--quiet"]


def digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.is_file()}


def env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl")


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# ------------------------------------------------------------------ bad --out, before flying
def test_out_that_is_a_file_is_refused_before_flying(tmp_path, capsys, monkeypatch):
    target = tmp_path / "README.md"
    target.write_text("not a folder")
    flown = []
    monkeypatch.setattr("decm_mj.experiments.flight.run_flight",
                        lambda *a, **k: flown.append(1))
    assert cli.main(["run", "--task", "task1", "--out", str(target)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "README.md" in line and "not a folder" in line
    assert flown == [] and target.read_text() == "not a folder"


def test_read_only_out_is_refused_before_flying(tmp_path, capsys, monkeypatch):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    real_access = os.access
    # root may write anywhere: emulate the permission check for that folder
    monkeypatch.setattr(outputs.os, "access", lambda p, mode: (
        False if Path(p) == locked and mode & os.W_OK else real_access(p, mode)))
    monkeypatch.setattr("decm_mj.experiments.flight.run_flight",
                        lambda *a, **k: pytest.fail("flew despite a read-only --out"))
    assert cli.main(["run", "--out", str(locked / "x")]) == 2
    assert "not writable" in one_error_line(capsys.readouterr().err)
    assert cli.main(["run", "--out", str(locked)]) == 2
    assert "not writable" in one_error_line(capsys.readouterr().err)
    assert list(locked.iterdir()) == []
    locked.chmod(0o755)


def test_subprocess_with_a_file_out_prints_one_line_and_no_progress_bar(tmp_path):
    target = tmp_path / "notes.txt"
    target.write_text("x")
    res = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", "--task", "task1",
                          "--out", str(target)], capture_output=True, text=True, env=env(),
                         timeout=120)
    assert res.returncode == 2
    line = one_error_line(res.stderr)
    assert line.startswith("decm-mj run: error:") and "simulate" not in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


# ------------------------------------------------------------------ another flight's folder
def test_a_folder_with_another_flight_needs_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main([*SHORT_LQR, "--out", str(out)]) in (0, 1)
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["files"]) == ["recording.rrd", "rollout.npz", "summary.json"]
    (out / "notes.txt").write_text("mine")  # a file of the user
    before = digest(out)
    capsys.readouterr()
    assert cli.main([*SHORT_LQR, "--out", str(out)]) == 2
    assert "--overwrite" in one_error_line(capsys.readouterr().err)
    assert digest(out) == before  # nothing touched, nothing flown
    # --overwrite without a recording: the old recording goes, the user's file stays
    assert cli.main([*SHORT_LQR, "--no-recording", "--overwrite", "--out", str(out)]) in (0, 1)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["manifest.json", "notes.txt", "rollout.npz", "summary.json"]
    assert (out / "notes.txt").read_text() == "mine"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recording"] is None
    assert sorted(json.loads((out / "manifest.json").read_text())["files"]) == [
        "rollout.npz", "summary.json"]
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_flight_files_without_a_manifest_are_never_replaced(tmp_path, capsys):
    (tmp_path / "summary.json").write_text("{}")
    assert cli.main([*SHORT_LQR, "--overwrite", "--out", str(tmp_path)]) == 2
    assert "without a manifest.json" in one_error_line(capsys.readouterr().err)
    assert (tmp_path / "summary.json").read_text() == "{}"


def test_landing_is_one_rename_and_overwrite_removes_only_listed_files(tmp_path):
    target = tmp_path / "out"
    staged = outputs.staging_dir(target)
    (staged / "a.txt").write_text("1")
    outputs.write_manifest(staged, ["a.txt"], "test")
    inode = staged.stat().st_ino
    outputs.land(staged, target, overwrite=False)
    assert target.stat().st_ino == inode  # the folder itself was renamed
    (target / "keep.txt").write_text("user")
    staged = outputs.staging_dir(target)
    (staged / "b.txt").write_text("2")
    outputs.write_manifest(staged, ["b.txt"], "test")
    with pytest.raises(ValueError, match="--overwrite"):
        outputs.land(staged, target, overwrite=False)
    outputs.land(staged, target, overwrite=True)
    assert sorted(p.name for p in target.iterdir()) == ["b.txt", "keep.txt", "manifest.json"]
    assert not staged.exists()


def test_a_manifest_cannot_point_outside_its_folder(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("x")
    folder = tmp_path / "f"
    folder.mkdir()
    outputs.write_manifest(folder, ["../victim.txt"], "test")
    with pytest.raises(ValueError, match="outside"):
        outputs.remove_listed(folder)
    assert victim.exists()


# ------------------------------------------------------------------ Ctrl-C
def test_ctrl_c_during_run_keeps_the_partial_flight(tmp_path):
    out = tmp_path / "run"
    # a terminal's Ctrl-C goes to the whole foreground process group; send it once the
    # flight is flying (its progress bar is on stderr), after any first-run compilation
    proc = subprocess.Popen([sys.executable, "-m", "decm_mj.cli", "run", "--task", "task1",
                             "--duration", "30", "--out", str(out)], cwd=tmp_path, env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    seen = b""
    while b"simulate" not in seen and proc.poll() is None:
        seen += os.read(proc.stderr.fileno(), 256)
    time.sleep(1.5)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    err = (seen + err).decode()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    lines = [x for x in re.split(r"[\r\n]", err)  # without the bar and the compile notice
             if x.strip() and not x.startswith(("simulate", "compil"))]
    assert len(lines) == 1 and "interrupted" in lines[0], lines
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert 0 < summary["duration_s"] < summary["requested_duration_s"] == 30
    assert summary["end_time_s"] == pytest.approx(summary["duration_s"], abs=1e-9)
    from decm_mj.simulation.rollout import Rollout

    ro = Rollout.load(out / "rollout.npz")
    assert 0 < ro.t[-1] <= summary["duration_s"] + 1e-9
    assert (out / "recording.rrd").is_file()
    assert sorted(json.loads((out / "manifest.json").read_text())["files"]) == [
        "recording.rrd", "rollout.npz", "summary.json"]


def test_the_loop_stops_at_the_next_control_sample_when_asked(monkeypatch):
    from decm_mj.controllers.hover import LqrController
    from decm_mj.params import get_task
    from decm_mj.planning.cache import cached_plan
    from decm_mj.planning.reference import held_at_goal
    from decm_mj.simulation import interrupt
    from decm_mj.simulation.loop import simulate

    plan, _, _ = cached_plan(get_task("task1"))
    reference = held_at_goal(plan.trajectory, None)
    controller = LqrController(reference=reference)
    calls = []
    command = controller.command

    def counting(t, x):
        calls.append(t)
        if len(calls) == 7:
            interrupt.request_interrupt()
        return command(t, x)

    monkeypatch.setattr(controller, "command", counting)
    try:
        ro = simulate(controller, reference, duration=0.01, disturbance=None)
    finally:
        interrupt.clear_interrupt()
    s = ro.summary
    assert s["status"] == "interrupted" and s["control_samples"] == 7
    assert s["duration_s"] == pytest.approx(7 * 2e-4)
    assert s["end_time_s"] == pytest.approx(reference.t0 + 7 * 2e-4)


@pytest.mark.slow
def test_ctrl_c_during_paper_then_a_rerun_resumes(tmp_path):
    out = tmp_path / "results"
    args = ["paper", "--quick", "--jobs", "1", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "decm_mj.cli", *args], cwd=tmp_path,
                            env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    deadline = time.time() + 900
    while time.time() < deadline and proc.poll() is None:  # wait for two finished flights
        if len(list(out.glob("runs/*/row.json"))) >= 2:
            break
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    # a flight is finished when its row.json exists (Ctrl-C stops one without it)
    finished = {row.parent: digest(row.parent) for row in out.glob("runs/*/row.json")}
    assert len(finished) >= 2
    assert all(json.loads((f / "summary.json").read_text())["status"] != "interrupted"
               for f in finished)
    index = json.loads((out / "index.json").read_text())
    statuses = [r["status"] for r in index["runs"]]
    assert "interrupted" in statuses
    res = subprocess.run([sys.executable, "-m", "decm_mj.cli", *args], cwd=tmp_path, env=env(),
                         capture_output=True, text=True, timeout=3600)
    assert res.returncode in (0, 1), res.stderr[-3000:]
    assert f"{len(finished)} already flown (resumed)" in res.stdout
    for folder, files in finished.items():  # not flown again: the same bytes
        assert digest(folder) == files
    index = json.loads((out / "index.json").read_text())
    assert "interrupted" not in [r["status"] for r in index["runs"]]


# ------------------------------------------------------------------ first-run compilation
def test_the_warm_up_says_it_compiles_and_is_not_in_the_flight_time(monkeypatch, capsys):
    import time as _time

    from decm_mj.controllers import hover
    from decm_mj.experiments import flight

    monkeypatch.setattr(flight, "_WARM", set())
    monkeypatch.setattr(flight, "COMPILE_NOTICE_AFTER_S", 0.05)
    real_command = hover.LqrController.command
    real_warm_up = flight.warm_up
    phase = []  # "warm-up" while flight.warm_up runs, then "flight"
    first = []  # the phase of the first controller call

    def warm_up(*args, **kwargs):
        phase.append("warm-up")
        try:
            return real_warm_up(*args, **kwargs)
        finally:
            phase.append("flight")

    def slow_first_call(self, t, x):  # stands in for numba compiling on the first call
        if not first:
            first.append(phase[-1] if phase else "flight")
            _time.sleep(0.5)
        return real_command(self, t, x)

    monkeypatch.setattr(flight, "warm_up", warm_up)
    monkeypatch.setattr(hover.LqrController, "command", slow_first_call)
    settings = flight.RunSettings(controller="lqr", duration=0.01, progress=True)
    result = flight.run_flight(settings)
    err = capsys.readouterr().err
    assert "compiling the control hot path" in err and "compiled in" in err
    s = result.summary
    assert s["hot_path_warmup_s"] >= 0.5
    # the slow first call ran inside the warm-up, so the flight itself did not pay for it
    assert first[0] == "warm-up"
    again = flight.run_flight(settings)
    assert again.summary["hot_path_warmup_s"] is None
    assert "compiling" not in capsys.readouterr().err


# ------------------------------------------------------------------ demo
def test_demo_links_recordings_resumes_and_names_a_working_viewer(tmp_path, monkeypatch,
                                                                  capsys):
    from functools import partial

    from decm_mj.commands import demo
    from decm_mj.experiments.settings import RunSettings

    monkeypatch.setattr(demo, "RunSettings", partial(RunSettings, duration=0.02))
    out = tmp_path / "recordings"
    assert demo.demo_command(out, progress=False) == 0
    printed = capsys.readouterr().out
    assert ".venv/bin/rerun" in printed and "docs/viewing-recordings.md" in printed
    names = json.loads((out / "names.json").read_text())
    assert sorted(names) == ["task1", "task2", "task3"]
    for task in ("task1", "task2", "task3"):
        run_dir = out / names[task]
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["task"] == task
        # the summary names its own recording (relative to the store); <task>.rrd and
        # by-name/<task>/recording.rrd are the same file
        assert summary["recording"] == f"{names[task]}/recording.rrd"
        assert (out / f"{task}.rrd").samefile(run_dir / "recording.rrd")
        assert (out / "by-name" / task / "recording.rrd").samefile(run_dir / "recording.rrd")
        assert f"-> {out / 'by-name' / task}" in printed
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files"] == ["task1.rrd", "task2.rrd", "task3.rrd"]
    before = digest(out / names["task2"])
    assert demo.demo_command(out, progress=False) == 0  # resumes: nothing flown again
    assert printed.count("already flown") == 0
    assert capsys.readouterr().out.count("already flown") == 3
    assert digest(out / names["task2"]) == before


def test_a_batched_demo_flies_the_same_flights_in_one_batch(tmp_path, monkeypatch, capsys):
    """``demo --batch-size 3``: the three tasks in one batch of the batched loop, each flight
    the same as the demo flies one after another (summary values and the stored rollout)."""
    from functools import partial

    import numpy as np

    from decm_mj.commands import demo
    from decm_mj.experiments.settings import RunSettings

    monkeypatch.setattr(demo, "RunSettings", partial(RunSettings, duration=0.3))
    alone, batched = tmp_path / "alone", tmp_path / "batched"
    assert demo.demo_command(alone, progress=False) == 0
    assert demo.demo_command(batched, progress=False, batch_size=3) == 0
    capsys.readouterr()
    for task in ("task1", "task2", "task3"):
        a = json.loads((alone / "by-name" / task / "summary.json").read_text())
        b = json.loads((batched / "by-name" / task / "summary.json").read_text())
        rows = [json.loads((d / "by-name" / task / "row.json").read_text())
                for d in (alone, batched)]
        assert rows[1]["worker"].endswith("(batched)")
        assert not rows[0]["worker"].endswith("(batched)")
        for key in ("status", "cost_J", "final_position_error_m", "energy_peak",
                    "control_samples", "physics_steps", "min_clearance_m"):
            assert a[key] == b[key], (task, key)
        assert a["certificate"]["held"] == b["certificate"]["held"]
        with np.load(alone / "by-name" / task / "rollout.npz") as za, \
                np.load(batched / "by-name" / task / "rollout.npz") as zb:
            assert za["x"].tobytes() == zb["x"].tobytes()
            assert za["u"].tobytes() == zb["u"].tobytes()


def test_the_paper_suite_hands_its_batch_options_to_the_executor(tmp_path, monkeypatch):
    from decm_mj.commands import paper

    seen = {}

    def executor_for(*args, **kwargs):
        seen.update(kwargs)
        raise RuntimeError("stop here")

    monkeypatch.setattr(paper, "executor_for", executor_for)
    with pytest.raises(RuntimeError, match="stop here"):
        paper.paper_command(tmp_path / "r", quick=True, jobs=1, batch_size=8, batch_threads=2)
    assert (seen["batch"].size, seen["batch"].threads) == (8, 2)
    with pytest.raises(ValueError, match="--batch-size must be a whole number >= 1, got 0"):
        paper.paper_command(tmp_path / "r", quick=True, jobs=1, batch_size=0)
