"""The scripts in examples/ run from the repository root and produce what they promise."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
#: generous: a fresh clone compiles the numba kernels on the first contraction flight
TIMEOUT_S = 600


def run_example(name: str, *args: str) -> str:
    """Run examples/<name> in a subprocess from the repo root; return its stdout."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
    assert proc.returncode == 0, (
        f"{name} exited with {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc.stdout


def numbers_after(label: str, text: str) -> list[float]:
    """The numbers on the first line containing ``label``, after it."""
    line = next(ln for ln in text.splitlines() if label in ln)
    tail = line.split(label, 1)[1]
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", tail)]


def test_every_example_is_covered():
    assert {p.name for p in EXAMPLES.glob("*.py")} == {
        "own_controller.py", "own_disturbance.py", "dm_control_env.py", "plot_rollout.py",
        "gymnasium_policies.py"}


def test_gymnasium_policies_prints_one_line_per_policy_and_episode():
    out = run_example("gymnasium_policies.py", "--seeds", "1", "--time-limit", "1")
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines()
            if ln.split() and ln.split()[0] in ("de-ccm", "hover", "random")}
    assert set(rows) == {"de-ccm", "hover", "random"}, out
    for _, seed, total, steps, status in rows.values():
        assert seed == "0" and math.isfinite(float(total)) and int(steps) > 0
        assert status in ("ok", "crashed", "flipped", "diverged")
    assert int(rows["de-ccm"][3]) == 500  # 1 s of 2 ms actions, flown to the time limit


def test_own_controller_hovers_closer_to_the_setpoint(tmp_path):
    out = run_example("own_controller.py", str(tmp_path))
    assert "status ok" in out
    start, _, final, _ = numbers_after("position error", out)[:4]
    assert math.isfinite(final) and final < 0.5 * start
    with np.load(tmp_path / "rollout.npz") as z:
        assert z["x"].shape[1] == 6 and np.all(np.isfinite(z["x"]))


def test_own_disturbance_is_estimated_by_de_ccm(tmp_path):
    out = run_example("own_disturbance.py", str(tmp_path))
    assert "status ok" in out
    d_true = numbers_after("d_true", out)[1:3]  # after "at t = 2 s:"
    d_est = numbers_after("d_est", out)[1:3]
    assert all(math.isfinite(v) for v in d_true + d_est)
    assert np.hypot(*np.subtract(d_true, d_est)) <= 0.1  # within the EEB
    with np.load(tmp_path / "rollout.npz") as z:
        np.testing.assert_allclose(z["d_true"][-1], d_true, atol=1e-3)


def test_dm_control_environment_gives_finite_rewards():
    out = run_example("dm_control_env.py", "20")
    total, steps = numbers_after("total reward", out)[:2]
    assert math.isfinite(total) and 0.0 <= total <= steps == 20


def test_plot_rollout_writes_a_png(tmp_path):
    run_example("plot_rollout.py", "--out", str(tmp_path))
    png = tmp_path / "rollout.png"
    assert png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "run" / "summary.json").exists()


@pytest.mark.parametrize("name", ["own_controller.py", "own_disturbance.py",
                                  "dm_control_env.py", "plot_rollout.py"])
def test_examples_are_short(name):
    assert len((EXAMPLES / name).read_text().splitlines()) <= 75
