"""``decm-mj plugins new controller NAME``: the package it writes flies as written through
``decm-mj run`` and a two-flight ``decm-mj sweep`` (by module:attribute on PYTHONPATH), its
own tests pass, its pyproject declares the entry point, and bad names are one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from decm_mj.cli import main

ROOT = Path(__file__).resolve().parents[1]
NAME, MODULE = "tmpl-pd", "tmpl_pd"
TARGET = f"{MODULE}.control:make_controller"


def _cli(*argv: str, cwd: Path, env_path: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl",
           "PYTHONPATH": os.pathsep.join([str(env_path), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", "decm_mj.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


@pytest.fixture(scope="module")
def package(tmp_path_factory) -> Path:
    where = tmp_path_factory.mktemp("template")
    proc = _cli("plugins", "new", "controller", NAME, cwd=where, env_path=where)
    assert proc.returncode == 0, proc.stderr
    assert f"--controller {TARGET}" in proc.stdout
    return where / NAME


def test_it_writes_module_test_and_entry_point(package):
    written = {p.relative_to(package).as_posix() for p in package.rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    assert written == {"README.md", "pyproject.toml", f"{MODULE}/__init__.py",
                       f"{MODULE}/control.py", "tests/test_control.py"}
    project = tomllib.loads((package / "pyproject.toml").read_text())
    assert project["project"]["name"] == NAME
    assert project["project"]["entry-points"]["decm_mj.controllers"] == {NAME: TARGET}


def test_its_own_tests_pass(package):
    env = {**os.environ, "MUJOCO_GL": "egl",
           "PYTHONPATH": os.pathsep.join([str(package), str(ROOT)])}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(package / "tests")], cwd=package, env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "6 passed" in proc.stdout


def test_it_flies_through_run(package, tmp_path):
    proc = _cli("run", "--controller", TARGET, "--duration", "1", "--quiet", "--out",
                str(tmp_path / "run"), cwd=tmp_path, env_path=package)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["controller"] == TARGET
    assert summary[f"{MODULE}_max_position_error_m"] > 0
    assert (tmp_path / "run" / "recording.rrd").exists()


def test_it_flies_a_two_flight_sweep(package, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'name = "template"\n[base]\ntask = "task1"\ncontroller = "{TARGET}"\n'
                    "duration = 0.5\n[grid]\ncontroller_options = [{kp = 16.0}, {kp = 9.0}]\n")
    proc = _cli("sweep", str(spec), "--out", str(tmp_path / "campaign"), "--jobs", "1",
                "--quiet", cwd=tmp_path, env_path=package)
    assert proc.returncode == 0, proc.stderr
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "campaign" / "results.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "ok"]


@pytest.mark.parametrize(("name", "message"), [
    ("My-PD", "must be lower-case letters"),
    ("json", "a module named 'json' is importable already"),
])
def test_a_bad_name_is_one_line(tmp_path, capsys, name, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(["plugins", "new", "controller", name]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_an_existing_folder_is_refused(tmp_path, capsys):
    (tmp_path / "here").mkdir()
    assert main(["plugins", "new", "controller", "fresh-pd", "--out", str(tmp_path / "here")]
                ) == 2
    assert "exists; the package goes into a new folder" in capsys.readouterr().err
