"""numba's kernel cache, one folder per version of the sources (decm_mj/numba_cache.py):
numba's own cache keeps a caller's stale copy of a changed callee; the versioned folder does
not."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from decm_mj import numba_cache

ROOT = Path(__file__).resolve().parent.parent


def _package(tmp_path: Path, value: float) -> Path:
    """A two-file package: caller.py's kernel calls callee.py's, which returns ``value``."""
    pkg = tmp_path / "toy"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(textwrap.dedent(f"""
        import numba

        @numba.njit(cache=True)
        def inner(x):
            return x + {value!r}
    """))
    (pkg / "caller.py").write_text(textwrap.dedent("""
        import numba
        from toy.callee import inner

        @numba.njit(cache=True)
        def outer(x):
            return 2.0 * inner(x)
    """))
    return pkg


def _outer(tmp_path: Path, versioned: bool, env: dict) -> float:
    """outer(1.0) in a fresh interpreter, numba's cache beside the sources or versioned."""
    versioned_lines = (
        "import os\nfrom pathlib import Path\n"
        "from decm_mj.numba_cache import NUMBA_ENV, use_versioned_cache\n"
        "del os.environ[NUMBA_ENV]  # set by import decm_mj for its own sources\n"
        f"use_versioned_cache(Path({str(tmp_path / 'toy')!r}))\n")
    code = (f"import sys; sys.path.insert(0, {str(tmp_path)!r})\n"
            + (versioned_lines if versioned else "")
            + "from toy.caller import outer\nprint(outer(1.0))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True, cwd=tmp_path)
    return float(out.stdout.strip().splitlines()[-1])


def test_a_changed_callee_is_stale_in_numbas_cache_and_fresh_in_the_versioned_one(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != numba_cache.NUMBA_ENV}
    env.update(PYTHONPATH=str(ROOT), DECM_MJ_CACHE_DIR=str(tmp_path / "cache"))
    _package(tmp_path, 1.0)
    assert _outer(tmp_path, False, env) == 4.0
    assert _outer(tmp_path, True, env) == 4.0
    # the callee changes (its file's size too), the caller's file does not
    os.utime(tmp_path / "toy" / "caller.py", (1e9, 1e9))
    _package(tmp_path, 10.0)
    os.utime(tmp_path / "toy" / "caller.py", (1e9, 1e9))
    assert _outer(tmp_path, False, env) == 4.0  # numba's own cache: the old callee
    assert _outer(tmp_path, True, env) == 22.0  # the versioned folder: compiled afresh


def test_the_hash_follows_every_source(tmp_path):
    pkg = _package(tmp_path, 1.0)
    first = numba_cache.sources_hash(pkg)
    assert numba_cache.sources_hash(pkg) == first and len(first) == 16
    (pkg / "callee.py").write_text((pkg / "callee.py").read_text() + "\n# changed\n")
    second = numba_cache.sources_hash(pkg)
    (pkg / "new.py").write_text("")
    assert len({first, second, numba_cache.sources_hash(pkg)}) == 3


def test_the_folder_is_in_the_user_cache_and_old_versions_are_pruned(tmp_path, monkeypatch):
    monkeypatch.setenv("DECM_MJ_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.delenv(numba_cache.NUMBA_ENV, raising=False)
    pkg = _package(tmp_path, 1.0)
    root = tmp_path / "c" / "numba"
    for i in range(6):  # older versions, oldest first
        (root / f"old{i}").mkdir(parents=True)
        os.utime(root / f"old{i}", (1e9 + i, 1e9 + i))
    folder = numba_cache.use_versioned_cache(pkg)
    assert folder == root / numba_cache.sources_hash(pkg) and folder.is_dir()
    assert os.environ[numba_cache.NUMBA_ENV] == str(folder)
    kept = sorted(p.name for p in root.iterdir())
    assert kept == sorted([folder.name, "old3", "old4", "old5"])  # the 4 most recent


def test_a_users_numba_cache_dir_is_respected(tmp_path, monkeypatch):
    monkeypatch.setenv(numba_cache.NUMBA_ENV, str(tmp_path / "mine"))
    monkeypatch.setenv("DECM_MJ_CACHE_DIR", str(tmp_path / "c"))
    assert numba_cache.use_versioned_cache(_package(tmp_path, 1.0)) is None
    assert os.environ[numba_cache.NUMBA_ENV] == str(tmp_path / "mine")
    assert not (tmp_path / "c").exists()


def test_importing_decm_mj_sets_the_folder_and_imports_no_numba(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != numba_cache.NUMBA_ENV}
    env.update(PYTHONPATH=str(ROOT), DECM_MJ_CACHE_DIR=str(tmp_path / "c"))
    code = ("import os, sys, decm_mj\nfrom decm_mj.numba_cache import kernel_cache_dir\n"
            "print(os.environ['NUMBA_CACHE_DIR'] == str(kernel_cache_dir()), "
            "'numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    assert out.stdout.split() == ["True", "False"]
