"""The flight's code provenance (``git_commit``) read from the repository's files equals
``git rev-parse HEAD`` in every layout git leaves: a loose ref, packed refs, a detached
HEAD, a linked worktree; a folder that is no repository gives None."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from decm_mj.fileio import _head_from_files, git_commit

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(repo: Path, *args: str) -> str:
    env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t", "HOME": str(repo.parent), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True,
                         check=True, env=env)
    return out.stdout.strip()


def _commit(repo: Path, name: str) -> str:
    (repo / name).write_text(name)
    _git(repo, "add", name)
    _git(repo, "commit", "-q", "-m", name)
    return _git(repo, "rev-parse", "HEAD")


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    r = tmp_path / "repo"
    r.mkdir()
    _git(r, "init", "-q", "-b", "main")
    _commit(r, "a")
    return r


def test_loose_ref_packed_refs_and_detached_head(repo: Path):
    head = _git(repo, "rev-parse", "HEAD")
    assert _head_from_files(repo) == head == git_commit(repo)
    _git(repo, "pack-refs", "--all")
    assert not (repo / ".git" / "refs" / "heads" / "main").exists()
    assert _head_from_files(repo) == head
    second = _commit(repo, "b")  # a loose ref again, newer than the packed one
    assert second != head and _head_from_files(repo) == second
    _git(repo, "checkout", "-q", "--detach", head)
    assert _head_from_files(repo) == head == git_commit(repo)


def test_linked_worktree(repo: Path, tmp_path: Path):
    _git(repo, "pack-refs", "--all")
    _git(repo, "worktree", "add", "-q", "-b", "side", str(tmp_path / "side"))
    side = tmp_path / "side"
    assert (side / ".git").is_file()
    assert _head_from_files(side) == _git(side, "rev-parse", "HEAD")
    newer = _commit(side, "c")
    assert _head_from_files(side) == newer
    assert _head_from_files(repo) == _git(repo, "rev-parse", "HEAD") != newer


def test_not_a_repository(tmp_path: Path):
    assert _head_from_files(tmp_path) is None
    assert git_commit(tmp_path) is None
    (tmp_path / ".git").write_text("not a gitdir line\n")
    assert _head_from_files(tmp_path) is None


def test_this_checkout():
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        pytest.skip("not a git checkout")
    assert git_commit() == subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                                          capture_output=True, text=True).stdout.strip()
