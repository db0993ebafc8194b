"""Where numba keeps decm-mj's compiled kernels: one folder per version of the package's
sources.

numba's on-disk cache (``cache=True``) checks only the source file of the function it
compiled. A kernel that calls kernels of other files has their machine code compiled into
its own, so after one of those files changes the caller's cache entry still holds the old
callee: a checkout or an upgrade that changes only a callee runs stale code, silently. (This
happened here: the control step kept a geodesic energy kernel two versions old, one that
raised nothing where the current one raised ZeroDivisionError.) So ``import decm_mj`` points
numba's cache at ``<user cache>/numba/<hash of every Python source of the package>``
(:func:`decm_mj.user_cache.user_cache_dir`): any change of any source compiles every kernel
afresh, once, and two versions never share an entry. The folders of the
:data:`KEEP_VERSIONS` most recently used versions are kept, older ones removed.

A ``NUMBA_CACHE_DIR`` set by the user is respected (then keeping it apart per version is the
user's business). Standard library only: nothing heavy is imported.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

from decm_mj.user_cache import user_cache_dir
from decm_mj.version import source_digest

#: numba's environment variable for its cache folder.
NUMBA_ENV = "NUMBA_CACHE_DIR"
#: Versions whose compiled kernels are kept (the most recently used).
KEEP_VERSIONS = 4
PACKAGE_DIR = Path(__file__).resolve().parent


def sources_hash(package_dir: Path = PACKAGE_DIR) -> str:
    """The first 16 hex characters of :func:`decm_mj.version.source_digest` of every
    ``*.py`` under ``package_dir``."""
    return source_digest(package_dir)[:16]


def kernel_cache_dir(package_dir: Path = PACKAGE_DIR) -> Path:
    """``<user cache>/numba/<sources hash>``: this version's compiled kernels."""
    return user_cache_dir("numba", sources_hash(package_dir))


def prune(root: Path, keep: int = KEEP_VERSIONS) -> list[Path]:
    """Remove the version folders of ``root`` beyond the ``keep`` most recently used (by
    modification time); returns those removed. Folders that vanish meanwhile (another
    process pruning) are skipped."""
    try:
        folders = [p for p in root.iterdir() if p.is_dir()]
    except FileNotFoundError:
        return []

    def used(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except FileNotFoundError:
            return 0.0

    removed = []
    for p in sorted(folders, key=used, reverse=True)[keep:]:
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


def use_versioned_cache(package_dir: Path = PACKAGE_DIR) -> Path | None:
    """Point numba's cache at this version's folder (module docstring): sets
    ``NUMBA_CACHE_DIR`` (read by numba when it is imported, and by worker processes) and,
    if numba is already imported, its ``config.CACHE_DIR``. Returns the folder, or None when
    the user set ``NUMBA_CACHE_DIR`` themselves or the folder cannot be made (numba then
    caches beside the sources, as it does by default)."""
    if os.environ.get(NUMBA_ENV):
        return None
    folder = kernel_cache_dir(package_dir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        now = time.time()
        os.utime(folder, (now, now))  # most recently used
        prune(folder.parent)
    except OSError:
        return None
    os.environ[NUMBA_ENV] = str(folder)
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.config.CACHE_DIR = str(folder)
    return folder


__all__ = ["KEEP_VERSIONS", "NUMBA_ENV", "kernel_cache_dir", "prune", "sources_hash",
           "use_versioned_cache"]
