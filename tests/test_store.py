"""The one store of flights: ``decm-mj demo``, ``decm-mj paper`` and a campaign write the
same layout (``results.parquet``, ``runs/<address[:16]>/`` with ``row.json`` last) and
resume the same way (a second run flies nothing; a change of the flight code flies again);
the readable names (``names.json``, ``by-name/``); ``make demo``'s recordings (slow)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import pytest

from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store import address as address_mod
from decm_mj.experiments.store.address import flight_address
from decm_mj.experiments.store.driver import fly_store
from decm_mj.experiments.store.executors import InlineExecutor
from decm_mj.experiments.store.names import check_names

ROOT = Path(__file__).resolve().parent.parent
SHORT = 0.02  # s of flight: enough for a summary, rollout and recording


def _files(out: Path) -> dict[str, int]:
    """{path under runs/: mtime_ns} of every stored file."""
    return {str(p.relative_to(out)): p.stat().st_mtime_ns
            for p in sorted((out / "runs").rglob("*")) if p.is_file()}


def _check_layout(out: Path, settings: list[RunSettings]) -> list[dict]:
    """The store layout: results.parquet (and csv) with one row per flight, each in
    runs/<address[:16]>/ holding its row.json; returns the rows."""
    import pyarrow.parquet as pq

    assert (out / "results.csv").is_file()
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == len(settings)
    assert {r["flight"] for r in rows} == {flight_address(resolve(s)) for s in settings}
    for r in rows:
        assert r["directory"] == f"runs/{r['flight'][:16]}"
        stored = json.loads((out / r["directory"] / "row.json").read_text())
        assert stored["flight"] == r["flight"] and stored["flown"]
        assert (out / r["directory"] / "summary.json").is_file()
    return rows


def _demo(out: Path) -> int:
    from decm_mj.commands import demo

    return demo.demo_command(out, progress=False)


def test_demo_paper_and_campaign_write_one_layout_and_resume_alike(tmp_path, monkeypatch,
                                                                   capsys):
    from decm_mj.commands import demo, paper
    from decm_mj.experiments.campaign import run_campaign

    monkeypatch.setattr(demo, "RunSettings", partial(RunSettings, duration=SHORT))
    demo_settings = [RunSettings(task=t, duration=SHORT) for t in ("task1", "task2", "task3")]
    paper_experiments = [
        SimpleNamespace(name="tiny/de-ccm", settings=RunSettings(duration=SHORT),
                        groups=("tracking",), recording=True),
        SimpleNamespace(name="tiny/lqr", settings=RunSettings(controller="lqr",
                                                              duration=SHORT),
                        groups=("tracking",), recording=False),
    ]
    monkeypatch.setattr(paper, "build_experiments", lambda cfg, studies: paper_experiments)
    spec = {"base": {"task": "task1", "duration": SHORT}, "grid": {"seed": [0, 1]}}
    campaign_settings = [RunSettings(task="task1", duration=SHORT, seed=s) for s in (0, 1)]
    runs = {
        "demo": (lambda out: _demo(out), demo_settings),
        "paper": (lambda out: paper.paper_command(out, quick=True, jobs=1, progress=False),
                  [e.settings for e in paper_experiments]),
        "campaign": (lambda out: run_campaign(spec, out, jobs=1, progress=False,
                                              record="all", log=print),
                     campaign_settings),
    }
    for kind, (fly, settings) in runs.items():
        out = tmp_path / kind
        fly(out)
        rows = _check_layout(out, settings)
        stored = _files(out)
        capsys.readouterr()
        fly(out)  # the same command again: every flight is finished, nothing flies
        printed = capsys.readouterr().out
        assert _files(out) == stored, kind
        assert _check_layout(out, settings) == rows or kind == "campaign", kind
        if kind == "demo":
            assert printed.count("already flown") == 3
        elif kind == "paper":
            assert "2 already flown (resumed)" in printed
        else:
            assert "2 finished earlier, 0 to fly" in printed
    # the readable names of the named stores
    names = json.loads((tmp_path / "paper" / "names.json").read_text())
    assert sorted(names) == ["tiny/de-ccm", "tiny/lqr"]
    assert (tmp_path / "paper" / "by-name" / "tiny" / "de-ccm" / "recording.rrd").is_file()
    assert not (tmp_path / "paper" / "by-name" / "tiny" / "lqr" / "recording.rrd").exists()
    assert (tmp_path / "paper" / "by-name" / "tiny" / "lqr" / "rollout.npz").is_file()
    index = json.loads((tmp_path / "paper" / "index.json").read_text())
    assert [r["directory"] for r in index["runs"]] == [names["tiny/de-ccm"],
                                                       names["tiny/lqr"]]
    for task in ("task1", "task2", "task3"):
        assert (tmp_path / "demo" / f"{task}.rrd").samefile(
            tmp_path / "demo" / "by-name" / task / "recording.rrd")


def test_a_code_change_flies_again_and_moves_the_names(tmp_path, monkeypatch):
    from decm_mj.commands import demo

    monkeypatch.setattr(demo, "RunSettings", partial(RunSettings, duration=SHORT))
    out = tmp_path / "recordings"
    assert _demo(out) == 0
    first = json.loads((out / "names.json").read_text())
    monkeypatch.setattr(address_mod, "code_version", lambda: "another flight code")
    assert _demo(out) == 0
    second = json.loads((out / "names.json").read_text())
    assert set(first.values()).isdisjoint(second.values())  # three new addresses
    assert len(list(out.glob("runs/*/row.json"))) == 6  # the old flights stay until deleted
    for task, directory in second.items():
        assert (out / "by-name" / task).resolve() == (out / directory).resolve()
        assert (out / f"{task}.rrd").samefile(out / directory / "recording.rrd")


def test_a_flight_that_could_not_run_is_flown_again(tmp_path, monkeypatch):
    from decm_mj.experiments import flight

    calls = []

    def broken(resolved, limits=None):
        calls.append(resolved.settings.task)
        raise RuntimeError("boom")

    monkeypatch.setattr(flight, "fly", broken)
    flights = [resolve(RunSettings(task="task1", duration=SHORT))]
    for attempt in (1, 2):
        run = fly_store(flights, tmp_path, InlineExecutor(), names=["x"], progress=False,
                        record="all", log=lambda *_: None)
        assert run.flown == {0} and run.resumed == set()
        assert run.rows[0]["status"] == "error" and not run.rows[0]["flown"]
        assert "RuntimeError: boom" in run.rows[0]["error"]
        assert calls == ["task1"] * attempt
    assert not (tmp_path / "names.json").exists()  # only finished flights get a name


@pytest.mark.parametrize("names", [["a", "a/../b"], ["/abs"], ["a//b"], ["."], ["a\\b"]])
def test_bad_names_are_refused(names):
    with pytest.raises(ValueError, match="bad flight name"):
        check_names(names, len(names))


def test_names_must_match_the_flights():
    with pytest.raises(ValueError, match="2 names for 1 flights"):
        check_names(["a", "b"], 1)


@pytest.mark.slow
def test_make_demo_leaves_the_three_recordings(tmp_path):
    """The Makefile's demo recipe, run as written (its venv's decm-mj replaced by this
    interpreter): recordings/task1.rrd .. task3.rrd exist and are the stored recordings."""
    recipe = re.search(r"^demo:.*\n\t(.+)$", (ROOT / "Makefile").read_text(), re.M).group(1)
    assert recipe.strip() == "$(VENV)/bin/decm-mj demo --out recordings"
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "demo", "--out", "recordings"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=1800,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = tmp_path / "recordings"
    names = json.loads((out / "names.json").read_text())
    for task in ("task1", "task2", "task3"):
        rrd = out / f"{task}.rrd"
        assert rrd.is_file() and rrd.read_bytes()[:4] == b"RRF2"
        assert rrd.samefile(out / names[task] / "recording.rrd")


def test_ctrl_c_in_the_demo_keeps_the_finished_flights_and_the_rerun_resumes(tmp_path,
                                                                             monkeypatch,
                                                                             capsys):
    from decm_mj.commands import demo
    from decm_mj.simulation import interrupt

    monkeypatch.setattr(demo, "RunSettings", partial(RunSettings, duration=SHORT))
    printed = []

    def summary_then_ctrl_c(summary, out_dir):  # Ctrl-C right after the first flight
        printed.append(summary["task"])
        interrupt.request_interrupt()

    monkeypatch.setattr(demo, "print_summary", summary_then_ctrl_c)
    out = tmp_path / "recordings"
    try:
        assert demo.demo_command(out, progress=False) == 130
    finally:
        interrupt.clear_interrupt()
    assert printed == ["task1"]
    assert list(json.loads((out / "names.json").read_text())) == ["task1"]
    assert (out / "task1.rrd").is_file() and not (out / "task2.rrd").exists()
    monkeypatch.setattr(demo, "print_summary", lambda summary, out_dir: printed.append(
        summary["task"]))
    assert demo.demo_command(out, progress=False) == 0
    assert printed == ["task1", "task2", "task3"]  # task1 was not flown again
    assert "task1: already flown" in capsys.readouterr().out
    assert all((out / f"task{i}.rrd").is_file() for i in (1, 2, 3))
