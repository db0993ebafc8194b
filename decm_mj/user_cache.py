"""The per-user cache directory (standard library only: ``import decm_mj`` reads it before
anything heavy is imported; :mod:`decm_mj.fileio` re-exports it)."""

from __future__ import annotations

import os
from pathlib import Path

#: Environment variable that moves the user cache (plans, metrics, learned models, datasets,
#: compiled kernels).
CACHE_ENV = "DECM_MJ_CACHE_DIR"


def user_cache_dir(*parts: str) -> Path:
    """The per-user cache directory (not created here), or a path inside it.

    ``$DECM_MJ_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/decm-mj``, else
    ``~/.cache/decm-mj``. Subdirectories: ``plans/`` (the plan cache), ``metric.npz``
    (``decm-mj synth-ccm``), ``learned/`` (``decm-mj train``; ``models/`` before the rename,
    still read by :func:`decm_mj.learning.user_learned_model`), ``datasets/``
    (``decm-mj explore``), ``numba/`` (the compiled kernels, :mod:`decm_mj.numba_cache`).
    """
    root = os.environ.get(CACHE_ENV)
    if root:
        base = Path(root).expanduser()
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = Path(xdg).expanduser() / "decm-mj"
    return base.joinpath(*parts)


__all__ = ["CACHE_ENV", "user_cache_dir"]
