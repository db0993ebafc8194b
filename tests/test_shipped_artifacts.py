"""The artifacts that ship with the package are there (a missing one is a packaging bug, so
these tests fail rather than skip), the built wheel carries the MuJoCo scenes of the
top-level models/ folder byte for byte and an installed wheel finds them, and learned models
written to the user cache under the folder's old name are still found."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from decm_mj import learning
from decm_mj.ccm.metric import AUTHORS_METRIC_PATH, DEFAULT_METRIC_PATH
from decm_mj.fileio import PACKAGE_DATA_DIR
from decm_mj.learning import LEARNED_DIR, LEARNING_CASES, load_learned_model
from decm_mj.learning.dataset import DEFAULT_EXPLORATION_DATASET
from decm_mj.planning.cache import COMMITTED_PLAN_DIR
from decm_mj.simulation import mjcf

ROOT = Path(__file__).resolve().parent.parent
#: What the build needs from the checkout (copied, so the build leaves the tree untouched).
BUILD_INPUTS = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "models", "decm_mj",
                "tasks")


def test_every_shipped_artifact_exists():
    shipped = [DEFAULT_METRIC_PATH, AUTHORS_METRIC_PATH, DEFAULT_EXPLORATION_DATASET,
               *(LEARNED_DIR / f"{n}.npz" for n in LEARNING_CASES[1:]),
               mjcf.VEHICLE_PATH, mjcf.MODEL_PATH]
    missing = [str(p) for p in shipped if not p.is_file()]
    assert not missing, f"shipped artifacts missing: {missing}"
    assert sorted(COMMITTED_PLAN_DIR.glob("*.npz")), "no committed plans"
    assert not (PACKAGE_DATA_DIR / "models").exists(), "the learned models live in learned/"
    assert not (PACKAGE_DATA_DIR / "quad2d.xml").exists(), "the MJCF lives in models/"


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built offline from a copy of the checkout's build inputs."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in BUILD_INPUTS:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    out = tmp / "dist"
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(out), str(src)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    wheels = sorted(out.glob("decm_mj-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_the_wheel_carries_the_scenes_and_the_data_as_in_the_source(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        scenes = {n.removeprefix("decm_mj/models/"): _sha(z.read(n)) for n in names
                  if n.startswith("decm_mj/models/")}
        source = {p.name: _sha(p.read_bytes()) for p in mjcf.SOURCE_MODELS_DIR.glob("*.xml")}
        assert scenes == source
        data = [p for p in PACKAGE_DATA_DIR.rglob("*") if p.is_file()
                and "__pycache__" not in p.parts]
        missing = [str(p) for p in data
                   if f"decm_mj/data/{p.relative_to(PACKAGE_DATA_DIR).as_posix()}" not in names]
        assert not missing, f"package data missing from the wheel: {missing}"
        for p in data:
            rel = f"decm_mj/data/{p.relative_to(PACKAGE_DATA_DIR).as_posix()}"
            assert _sha(z.read(rel)) == _sha(p.read_bytes()), rel
        assert not any(n.startswith("models/") for n in names)


def test_an_installed_wheel_finds_its_scenes_and_artifacts(wheel, tmp_path):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:  # a pure wheel installs by unpacking
        z.extractall(site)
    probe = (
        "import decm_mj, numpy as np\n"
        "from decm_mj.simulation import mjcf\n"
        "from decm_mj.learning import load_learned_model\n"
        "from decm_mj.planning.cache import cached_plan\n"
        "print(decm_mj.__file__)\n"
        "print(mjcf.MODELS_DIR)\n"
        "m = mjcf.compile_model()\n"
        "print(m.ngeom, mjcf.plant_params(m).mass)\n"
        "print(load_learned_model('good').meta['name'])\n"
        "r, key, hit = cached_plan('task1')\n"
        "print(hit, r.cost_J)\n")
    env = dict(os.environ, PYTHONPATH=str(site), DECM_MJ_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONDONTWRITEBYTECODE="1")
    res = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.splitlines()
    assert lines[0] == str(site / "decm_mj" / "__init__.py")
    assert lines[1] == str(site / "decm_mj" / "models")
    assert lines[2] == "4 0.486"
    assert lines[3] == "good"
    assert lines[4].startswith("True ")  # the committed plan, found inside the wheel


def test_a_learned_model_in_the_old_user_cache_folder_is_still_found(tmp_path, monkeypatch):
    monkeypatch.setenv("DECM_MJ_CACHE_DIR", str(tmp_path))
    assert learning.user_learned_model("poor") is None
    old = tmp_path / "models" / "poor.npz"
    old.parent.mkdir()
    shutil.copy2(LEARNED_DIR / "poor.npz", old)
    assert learning.user_learned_model("poor") == old
    model = load_learned_model("poor", path=learning.user_learned_model("poor"))
    x = np.random.default_rng(0).uniform(-1, 1, (5, 6))
    np.testing.assert_array_equal(model(x), load_learned_model("poor")(x))
    # a model under the new name wins over the old folder
    from decm_mj.learning.recipes import user_model_path

    new = user_model_path("poor")
    assert new == tmp_path / "learned" / "poor.npz"
    new.parent.mkdir()
    shutil.copy2(LEARNED_DIR / "poor.npz", new)
    assert learning.user_learned_model("poor") == new
