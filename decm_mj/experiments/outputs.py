"""Where commands write: output paths checked before any work, manifests, atomic landing.

Rules (docs/run-contract.md, *Output folders*):

* an output path is checked before anything is computed (:func:`check_output_file`,
  :func:`check_output_dir`): it must not be an existing file where a folder is expected (or
  a folder where a file is expected), and its nearest existing parent must be a writable
  folder; otherwise ValueError with one line naming the flag and the path;
* every folder a command fills holds ``manifest.json``: the files that command wrote
  (:func:`read_manifest`). ``--overwrite`` removes exactly those files and never anything
  else (:func:`remove_listed`);
* a flight's files are written into a temporary sibling folder and land together by one
  rename (:func:`land`), so a folder never mixes two flights and a reader never sees half of
  one. When the target folder also holds files of the user (not in a manifest), the rename
  of the folder is impossible: the files are then moved one by one, the manifest last.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from decm_mj.fileio import atomic_write

#: The manifest of a results folder.
MANIFEST = "manifest.json"
#: The files of one flight, besides its folder's own (manifest.json, or a store's row.json):
#: summary.json always, rollout.npz and recording.rrd when kept (docs/run-contract.md).
FLIGHT_FILES = ("summary.json", "rollout.npz", "recording.rrd")


def _writable_ancestor(path: Path, flag: str) -> None:
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{flag} {str(path)!r}: {str(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {str(path)!r}: folder {str(parent)!r} is not writable")


def check_output_file(path: str | os.PathLike, flag: str = "--out",
                      suffix: str | None = None) -> Path:
    """``path`` as a Path if a file can be written there (ValueError naming ``flag``)."""
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        raise ValueError(f"{flag} must end in {suffix}, got {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{flag} {str(path)!r} is a folder; give a file path")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{flag} {str(path)!r} is not writable")
    _writable_ancestor(path, flag)
    return path


def check_output_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """``path`` as a Path if it is (or can become) a writable folder."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {str(path)!r} exists and is not a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise ValueError(f"{flag} {str(path)!r}: folder is not writable")
        if not os.access(path.parent, os.W_OK | os.X_OK):
            raise ValueError(f"{flag} {str(path)!r}: its parent {str(path.parent)!r} is not "
                             "writable (the results land by renaming a sibling folder)")
    else:
        _writable_ancestor(path, flag)
    return path


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The manifest of ``folder`` ({"written_by", "files"}), or None if there is none."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        files = [str(f) for f in data["files"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a decm-mj manifest ({exc})") from None
    data["files"] = files
    return data


def write_manifest(folder: str | os.PathLike, files, written_by: str, **extra) -> Path:
    """Write ``manifest.json`` listing ``files`` (names relative to the folder)."""
    data = {"written_by": written_by, "files": sorted(str(f) for f in files), **extra}
    return atomic_write(Path(folder) / MANIFEST, json.dumps(data, indent=1) + "\n")


def check_flight_dir(path: str | os.PathLike, overwrite: bool, flag: str = "--out") -> Path:
    """Check that one flight may be written into ``path`` (before flying).

    A new or empty folder is fine; a folder holding another flight's results needs
    ``overwrite`` (its manifest says which files are replaced); flight files without a
    manifest are never replaced (ValueError in every case)."""
    path = check_output_dir(path, flag)
    if not path.is_dir():
        return path
    manifest = read_manifest(path)
    if manifest is not None:
        if not overwrite:
            listed = ", ".join(manifest["files"])
            raise ValueError(f"{flag} {str(path)!r} holds another flight's results ({listed}); "
                             "pass --overwrite to replace them or choose another folder")
        return path
    stale = [name for name in FLIGHT_FILES if (path / name).exists()]
    if stale:
        raise ValueError(f"{flag} {str(path)!r} holds {', '.join(stale)} without a "
                         f"{MANIFEST} (not written by this decm-mj); remove them or choose "
                         "another folder")
    return path


def remove_listed(folder: str | os.PathLike) -> list[str]:
    """Delete the files the folder's manifest lists, and the manifest; returns their names.
    Files the manifest does not list are left alone. The whole manifest is checked before
    anything is removed: an entry that is not a plain file name of the folder (``../x``,
    ``a/b``, an absolute path) is a ValueError naming it, and nothing is removed."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest is None:
        return []
    for name in manifest["files"]:
        if (not name or name in (".", "..") or "/" in name or "\\" in name
                or os.path.isabs(name)):
            raise ValueError(f"{folder / MANIFEST} lists {name!r}, outside the folder or not "
                             "a plain file name of it; nothing was removed")
    removed = []
    for name in manifest["files"]:
        target = folder / name
        if target.is_symlink() or target.is_file():  # a link itself, never what it points at
            target.unlink()
            removed.append(name)
    (folder / MANIFEST).unlink()
    return removed


def staging_dir(target: str | os.PathLike) -> Path:
    """A new temporary folder beside ``target`` (same file system, so :func:`land` can
    rename it)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))


def land(staged: str | os.PathLike, target: str | os.PathLike, overwrite: bool) -> Path:
    """Move the files of ``staged`` (which holds a manifest) to ``target``.

    ``target`` absent or empty: one rename of the folder. Holding a previous manifest:
    with ``overwrite`` its listed files are removed first (ValueError without it). Holding
    other files too: the staged files are moved one by one, the manifest last.
    """
    staged, target = Path(staged), Path(target)
    if target.is_dir():
        if read_manifest(target) is not None:
            if not overwrite:
                raise ValueError(f"{str(target)!r} holds another flight's results; pass "
                                 "--overwrite to replace them")
            remove_listed(target)
        if not any(target.iterdir()):
            try:
                target.rmdir()
            except OSError:  # e.g. the current directory: move the files one by one
                pass
    if not target.exists():
        os.rename(staged, target)
        os.chmod(target, 0o755)
        return target
    names = sorted(p.name for p in staged.iterdir())
    for name in [n for n in names if n != MANIFEST] + [MANIFEST]:
        if (staged / name).exists():
            os.replace(staged / name, target / name)
    shutil.rmtree(staged, ignore_errors=True)
    return target


__all__ = ["FLIGHT_FILES", "MANIFEST", "check_flight_dir", "check_output_dir",
           "check_output_file", "land", "read_manifest", "remove_listed",
           "staging_dir", "write_manifest"]
