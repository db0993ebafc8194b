"""No ``decm-mj`` command changes the installed package: every file under decm_mj/ hashes
the same before and after each subcommand (with its smallest arguments); what a command
makes goes to ``--out`` or the user cache ($DECM_MJ_CACHE_DIR)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "decm_mj"


def package_hashes() -> dict[str, str]:
    """SHA-256 of every file under decm_mj/ (bytecode caches excluded: Python's own)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            out[str(path.relative_to(PACKAGE))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def run_cli(args: list[str], tmp_path: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), DECM_MJ_CACHE_DIR=str(tmp_path / "cache"),
               NUMBA_CACHE_DIR=str(tmp_path / "numba"), PYTHONDONTWRITEBYTECODE="1",
               MUJOCO_GL="egl")
    return subprocess.run([sys.executable, "-m", "decm_mj.cli", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_package_unchanged(before: dict[str, str]) -> None:
    after = package_hashes()
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"files of the package changed: {changed}"


def test_quick_commands_leave_the_package_unchanged(tmp_path):
    before = package_hashes()
    commands = [
        ["synth-ccm", "--method", "grid", "--grid", "7", "7", "--rate-margin", "0.05"],
        ["bounds"],
        ["plan", "--task", "task1", "--out", "plan"],
        ["run", "--task", "task1", "--controller", "lqr", "--duration", "0.05", "--quiet",
         "--out", "run"],
    ]
    for args in commands:
        res = run_cli(args, tmp_path)
        # (the short LQR flight may end early: exit 1 is a flight's result, 2 would be an error)
        assert res.returncode in ((0, 1) if args[0] == "run" else (0,)), (args, res.stderr[-2000:])
    assert_package_unchanged(before)
    # synth-ccm without --out wrote into the user cache, not the package
    assert (tmp_path / "cache" / "metric.npz").is_file()
    assert (tmp_path / "plan" / "plan.json").is_file()
    assert (tmp_path / "run" / "summary.json").is_file()


@pytest.mark.slow
def test_slow_commands_leave_the_package_unchanged(tmp_path):
    """train, explore, demo and paper --quick (numba compiles into tmp_path: minutes)."""
    before = package_hashes()
    commands = [
        ["train", "--model", "poor", "--max-epochs", "1"],
        ["explore", "--duration", "0.1"],
        ["demo", "--out", "demo"],
        ["paper", "--quick", "--out", "paper", "--jobs", "1"],
    ]
    for args in commands:
        res = run_cli(args, tmp_path, timeout=3600)
        assert res.returncode in (0, 1), (args, res.stderr[-2000:])
    assert_package_unchanged(before)
    assert (tmp_path / "cache" / "learned" / "poor.npz").is_file()
    assert (tmp_path / "cache" / "datasets" / "exploration.npz").is_file()


def test_to_package_conflicts_with_out(tmp_path):
    res = run_cli(["synth-ccm", "--to-package", "--out", "m.npz"], tmp_path)
    assert res.returncode == 2
    assert "either --out or --to-package" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
