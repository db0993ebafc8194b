"""Files a writer of the store left half-written when it was killed (``kill -9``, a power
cut): the temporary files of :func:`decm_mj.fileio.atomic_write` (``.<name>.<8 random
characters><suffix>`` beside their target) and of a readable name's link
(``.<name>.tmp``). The writer that holds the store's lock
(:mod:`~decm_mj.experiments.store.lock`) removes them from the store's own folders
(``runs/*/``, ``by-name/``, and in the store's folder itself those of its own files,
:data:`ROOT_FILES`: the folder may be one of yours) before it writes: no other process
writes there."""

from __future__ import annotations

import os
import re
from pathlib import Path

#: The files a store writes into its own folder (besides runs/ and by-name/).
ROOT_FILES = ("results.parquet", "results.csv", "names.json", "campaign.json", "README.md",
              "index.json", "manifest.json")
#: A temporary file of atomic_write (mkstemp's 8 characters) or of a name's link.
_PARTIAL = re.compile(r"^\..+\.([a-z0-9_]{8}(\.tmp|\.npz|\.json|\.rrd)?|tmp)$")


def stale_partials(out: str | os.PathLike) -> list[Path]:
    """The half-written files in the store ``out`` (see the module docstring)."""
    out = Path(out)
    folders = [out, *sorted((out / "runs").glob("*/"))]
    if (out / "by-name").is_dir() and not (out / "by-name").is_symlink():
        folders += [out / "by-name", *(p for p in sorted((out / "by-name").rglob("*"))
                                      if p.is_dir() and not p.is_symlink())]
    found = []
    for folder in folders:
        if folder.is_symlink() or not folder.is_dir():
            continue
        found += [p for p in sorted(folder.iterdir())
                  if _PARTIAL.match(p.name) and (p.is_symlink() or p.is_file())
                  and (folder != out or p.name[1:].startswith(tuple(f + "." for f in
                                                                    ROOT_FILES)))]
    return found


def remove_stale_partials(out: str | os.PathLike, log=print) -> int:
    """Remove :func:`stale_partials` (call it holding the store's lock); one line to
    ``log`` when there were any; returns how many."""
    found = stale_partials(out)
    for path in found:
        path.unlink(missing_ok=True)
    if found:
        log(f"removed {len(found)} half-written file(s) a killed writer left in {out}")
    return len(found)


__all__ = ["ROOT_FILES", "remove_stale_partials", "stale_partials"]
