"""The package version (one definition; ``decm_mj.__version__`` re-exports it) and the digest
of the package's sources (the code version of a flight's address, numba's cache folder).
Standard library only."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

__version__ = "0.1.0"


def source_digest(package_dir: Path, include: Callable[[str], bool] | None = None,
                  prefix: bytes = b"") -> str:
    """SHA-256 (hex) of ``prefix`` then, in path order, every ``*.py`` under
    ``package_dir`` whose path relative to it (posix) ``include`` accepts (default all):
    its relative path, a NUL, its bytes, a NUL."""
    h = hashlib.sha256(prefix)
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir).as_posix()
        if include is None or include(rel):
            h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()
