"""Progress output: a bar on a terminal, a few plain lines in a log file."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

from decm_mj.simulation.progress import NullProgress, PlainProgress, progress_bar

ROOT = Path(__file__).resolve().parent.parent


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_at_each_tenth_and_at_most_every_interval():
    out, clock = io.StringIO(), _Clock()
    bar = PlainProgress(1000, desc="flights", unit="flight", stream=out, min_interval_s=3.0,
                        clock=clock)
    for _ in range(1000):  # one per second: every tenth (100 s apart) gets its line
        clock.t += 1.0
        bar.update(1)
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in out.getvalue()
    assert lines[0].startswith("flights: 100/1000 flight (10 %)")
    assert lines[-1].startswith("flights: 1000/1000 flight (100 %)")

    out, clock = io.StringIO(), _Clock()
    bar = PlainProgress(1000, desc="fast", unit="x", stream=out, min_interval_s=3.0, clock=clock)
    for _ in range(1000):  # all in 1 s: the first tenth, then nothing until close
        clock.t += 0.001
        bar.update(1)
    bar.close()
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[-1].startswith("fast: 1000/1000 x (100 %)")


def test_assigned_n_and_postfix():
    out, clock = io.StringIO(), _Clock()
    bar = PlainProgress(10.0, desc="simulate", unit="sim s", stream=out, fmt="{:.2f}".format,
                        min_interval_s=0.0, clock=clock)
    bar.set_postfix_str("crashed=1")
    bar.n = 5.0
    bar.refresh()
    assert out.getvalue() == "simulate: 5.00/10.00 sim s (50 %) 0.0 s, crashed=1\n"


def test_factory_chooses_by_stream():
    assert progress_bar(10, desc="d", unit="u", enabled=False) is None
    assert progress_bar(0, desc="d", unit="u") is None
    assert isinstance(progress_bar(10, desc="d", unit="u", stream=io.StringIO()), PlainProgress)
    tty = _Tty()
    bar = progress_bar(10, desc="d", unit="u", stream=tty)
    bar.update(5)
    bar.close()
    assert "\r" in tty.getvalue()  # tqdm's bar
    null = NullProgress()
    null.update(2)
    null.set_postfix_str("x")
    null.close()
    assert null.n == 2


def test_run_to_a_file_writes_few_plain_progress_lines(tmp_path):
    """``decm-mj run --task task1 --out DIR > log.txt 2>&1``: no carriage return, < 20
    progress lines (a 10 s flight wrote about 200 bar updates joined by carriage returns)."""
    log = tmp_path / "log.txt"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    with log.open("wb") as fh:
        proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", "--task", "task1",
                               "--out", str(tmp_path / "run")], stdout=fh,
                              stderr=subprocess.STDOUT, env=env, cwd=tmp_path, timeout=600)
    text = log.read_bytes().decode()
    assert proc.returncode == 0, text
    assert "\r" not in text
    progress = [ln for ln in text.splitlines() if ln.startswith("simulate:")]
    assert 1 <= len(progress) < 20, text
    # the one-line verdict follows the progress (and the compile notice of a slow warm-up)
    verdict = next(ln for ln in text.splitlines()
                   if not ln.startswith(("simulate:", "compiling ", "compiled in ")))
    assert verdict.startswith("ok  task1  de-ccm/min-norm"), text
    assert " J " in verdict and "plan cost J" in text  # then the details


def test_campaign_and_pool_bars_are_plain_off_a_terminal():
    """The campaign's and the experiment pool's bars go through the same factory (stderr is
    captured here, not a terminal)."""
    from decm_mj.experiments.store import driver

    assert isinstance(driver.flight_bar(300, True), PlainProgress)
    assert isinstance(driver.flight_bar(300, False), NullProgress)
    assert isinstance(driver.flight_bar(0, True), NullProgress)
