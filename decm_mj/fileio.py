"""File I/O shared by every layer: package data, atomic writes, JSON, provenance.

- :data:`PACKAGE_DATA_DIR`: the shipped artifacts (metric, learned models in ``learned/``,
  plans, datasets; the MuJoCo scenes live in the repository's top-level ``models/``, see
  :mod:`decm_mj.simulation.mjcf`), read-only at run time: no command writes there unless given the
  developer-only flag ``--to-package`` (``synth-ccm``, ``train``, ``explore``) or run as
  ``python -m decm_mj.planning.cache --rebuild-committed``.
- :func:`user_cache_dir`: where commands put what they make when no ``--out`` is given
  (``$DECM_MJ_CACHE_DIR``, else ``$XDG_CACHE_HOME/decm-mj``, else ``~/.cache/decm-mj``).
- :func:`atomic_write` (bytes or text) and :func:`atomic_savez` (arrays): the one atomic
  writer: a file is written to a temporary name in the target directory and renamed into
  place, so a reader never sees half a file and a failed write leaves nothing behind. The
  result is readable by everyone (0644; ``mkstemp`` would leave 0600).
- :func:`json_default`: the one JSON encoder hook for numpy values and paths.
- :func:`sha256_file`, :func:`git_commit`: provenance of artifacts and code.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from decm_mj.user_cache import CACHE_ENV as CACHE_ENV  # re-exported
from decm_mj.user_cache import user_cache_dir as user_cache_dir

PACKAGE_DIR = Path(__file__).resolve().parent
PACKAGE_DATA_DIR = PACKAGE_DIR / "data"


def _atomic(path: str | os.PathLike, write, suffix: str) -> Path:
    """Write ``path`` atomically: ``write(tmp)`` fills a temporary file beside it, which is
    then made readable by everyone and renamed into place (removed if ``write`` raises)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def atomic_write(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; returns the path."""
    blob = data.encode() if isinstance(data, str) else bytes(data)
    return _atomic(path, lambda tmp: Path(tmp).write_bytes(blob), ".tmp")


def atomic_savez(path: str | os.PathLike, *, compressed: bool = True, **arrays) -> Path:
    """Write ``arrays`` to ``path`` (.npz) atomically; returns the path."""
    return _atomic(path, lambda tmp: (np.savez_compressed if compressed else np.savez)(
        tmp, **arrays), ".npz")


def json_default(value):
    """``json.dumps(default=...)`` hook: numpy scalars and arrays as Python values, paths as
    strings; anything else is a TypeError naming its type."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"not JSON-serializable: {type(value).__name__} {value!r}")


def sha256_file(path: str | os.PathLike | None) -> str | None:
    """Hex SHA-256 of a file's bytes, or None when ``path`` is None or does not exist."""
    if path is None or not Path(path).is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def git_commit(root: str | os.PathLike = PACKAGE_DIR.parent) -> str | None:
    """The commit of the checkout that holds the package (``root``: its folder), or None
    (installed copy, no git). Read from the repository's files (HEAD, the ref, packed-refs;
    worktrees too) without starting a process; anything else is asked of ``git rev-parse``."""
    commit = _head_from_files(Path(root))
    if commit is not None:
        return commit
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return (out.stdout.strip() or None) if out.returncode == 0 else None


def _is_object_id(text: str) -> bool:
    return len(text) in (40, 64) and all(c in "0123456789abcdef" for c in text)


def _head_from_files(root: Path) -> str | None:
    """HEAD's commit of the repository whose work tree is ``root`` (its ``.git`` folder, or a
    worktree's ``.git`` file), or None where the files do not say it plainly."""
    try:
        dot_git = root / ".git"
        if dot_git.is_file():  # a linked worktree: "gitdir: <path>"
            line = dot_git.read_text().strip()
            if not line.startswith("gitdir: "):
                return None
            git_dir = (root / line[len("gitdir: "):]).resolve()
        elif dot_git.is_dir():
            git_dir = dot_git
        else:
            return None
        head = (git_dir / "HEAD").read_text().strip()
        if _is_object_id(head):
            return head  # detached
        if not head.startswith("ref: refs/"):
            return None
        ref = head[len("ref: "):]
        common = git_dir
        if (git_dir / "commondir").is_file():
            common = (git_dir / (git_dir / "commondir").read_text().strip()).resolve()
        for folder in dict.fromkeys((git_dir, common)):
            loose = folder / ref
            if loose.is_file():
                value = loose.read_text().strip()
                return value if _is_object_id(value) else None
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text().splitlines():
                parts = line.split(" ")
                if len(parts) == 2 and parts[1] == ref and _is_object_id(parts[0]):
                    return parts[0]
    except (OSError, UnicodeDecodeError):
        return None
    return None
