"""A store's readable names: ``names.json`` ({name: "runs/<address[:16]>"}) and
``by-name/<name>``, a relative symbolic link to the flight's folder (names with ``/`` make
sub-folders; where the file system has no links, ``names.json`` alone). The demo names its
flights by task, the paper by experiment; a campaign's flights have no names."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from decm_mj.experiments.store.paths import inside, no_link_outside
from decm_mj.fileio import atomic_write

#: The store's index of readable names, and the folder of links beside ``runs/``.
NAMES_FILE = "names.json"
LINKS_DIR = "by-name"


def check_names(names: Sequence[str | None] | None, count: int) -> list[str | None]:
    """The readable names of ``count`` flights (None: unnamed), checked: relative paths
    without empty, ``.`` or ``..`` parts (ValueError naming the bad one)."""
    if names is None:
        return [None] * count
    names = list(names)
    if len(names) != count:
        raise ValueError(f"{len(names)} names for {count} flights")
    for name in names:
        if name is None:
            continue
        if not isinstance(name, str) or "\\" in name or any(
                p in ("", ".", "..") for p in name.split("/")):
            raise ValueError(f"bad flight name {name!r}: use a relative path of plain names")
    return names


def link(target: Path, link_path: Path) -> bool:
    """Point ``link_path`` at ``target`` (a relative symbolic link, replaced atomically);
    False where the file system has no links."""
    link_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = link_path.with_name(f".{link_path.name}.tmp")
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(os.path.relpath(target, link_path.parent), tmp, target_is_directory=True)
        os.replace(tmp, link_path)
    except (OSError, NotImplementedError):
        return False
    return True


def link_name(out: Path, directory: str, name: str) -> bool:
    """Point ``out/by-name/<name>`` at the flight folder ``out/<directory>``; both paths
    stay inside the store and no folder on the way to the link is itself a link
    (:class:`~decm_mj.experiments.store.paths.OutsideStore` otherwise, before anything is
    created). False where the file system has no links."""
    target = inside(out, directory, NAMES_FILE)
    where = no_link_outside(out, f"{LINKS_DIR}/{name}", f"the link of {name!r}")
    return link(target, where)


def second_name(source: Path, target: Path) -> None:
    """Give the file ``source`` the second name ``target``: a hard link, or an atomic copy
    across file systems (the demo's ``<task>.rrd``)."""
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(source, tmp)
        os.replace(tmp, target)
    except OSError:
        tmp.unlink(missing_ok=True)
        atomic_write(target, source.read_bytes())


def name_index(rows: Mapping[int, Mapping], names: Sequence[str | None]) -> dict[str, str]:
    """{name: its folder} of the named flights that flew."""
    return {names[i]: str(row["directory"]) for i, row in sorted(rows.items())
            if names[i] is not None and row.get("flown")}


def write_names(out: Path, rows: Mapping[int, Mapping], names: Sequence[str | None],
                log=print) -> dict[str, str]:
    """Write ``names.json`` and the links ``by-name/<name>``; returns the mapping."""
    index = name_index(rows, names)
    if not index:
        return index
    atomic_write(out / NAMES_FILE, json.dumps(index, indent=1) + "\n")
    for name, directory in index.items():
        if not link_name(out, directory, name):
            log(f"this file system has no symbolic links: the readable names are in "
                f"{out / NAMES_FILE} only")
            break
    return index


def names_unchanged(out: Path, rows: Mapping[int, Mapping], names: Sequence[str | None]) -> bool:
    """Whether the store's table and names already describe exactly these rows: every
    flight named and finished, ``names.json`` equal to theirs, the table present (then
    pyarrow need not even be imported)."""
    if len(rows) != len(names) or None in names or not (out / "results.parquet").is_file():
        return False
    try:
        on_disk = json.loads((out / NAMES_FILE).read_text())
    except (OSError, ValueError):
        return False
    return on_disk == name_index(rows, names)


__all__ = ["LINKS_DIR", "NAMES_FILE", "check_names", "link", "link_name", "name_index",
           "names_unchanged", "second_name", "write_names"]
