"""Atomic writing of ``.npz`` artifacts (metric, trajectories, rollouts, datasets, models).

A file is written to a temporary name in the target directory and renamed into place, so a
reader never sees half a file and a failed write leaves nothing behind. The result is
readable by everyone (0644; ``mkstemp`` would leave 0600).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_savez(path: str | os.PathLike, *, compressed: bool = True, **arrays) -> Path:
    """Write ``arrays`` to ``path`` (.npz) atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
    os.close(fd)
    try:
        (np.savez_compressed if compressed else np.savez)(tmp, **arrays)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
