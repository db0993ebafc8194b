"""Every path a store reads from its own files (a row's ``directory``, a ``names.json``
entry, a manifest's file) is resolved inside the store, symbolic links followed: one that
leads outside (``../``, an absolute path, a link pointing out) is refused with one line
naming the file that holds it (:class:`OutsideStore`) and nothing is touched through it."""

from __future__ import annotations

import os
from pathlib import Path


class OutsideStore(ValueError):
    """A path taken from a store's file leads outside the store."""


def _is_within(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def _check_relative(root, relative: object, source: str) -> str:
    text = str(relative)
    if not isinstance(relative, str | os.PathLike) or not text or os.path.isabs(text) or (
            ".." in Path(text).parts):
        raise OutsideStore(f"{source}: path {relative!r} is not a relative path inside the "
                           f"store {root}; refused")
    return text


def inside(root: str | os.PathLike, relative: object, source: str) -> Path:
    """``root / relative`` if it is a relative path that stays inside ``root`` once every
    symbolic link on it is resolved; else OutsideStore naming ``source`` (the file the
    path was read from) and the path."""
    root_path = Path(root).resolve()
    text = _check_relative(root, relative, source)
    resolved = (root_path / text).resolve()
    if not _is_within(resolved, root_path):
        raise OutsideStore(f"{source}: path {relative!r} leads outside the store {root} (to "
                           f"{resolved}); refused")
    return Path(root) / text


def no_link_outside(root: str | os.PathLike, relative: str, source: str) -> Path:
    """``root / relative`` for the store to write: a relative path whose existing folders
    below ``root`` are real folders, not symbolic links (a ``by-name`` folder linked
    elsewhere is refused before anything is created). The last part itself may be a link:
    it is replaced, never followed."""
    text = _check_relative(root, relative, source)
    part = Path(root)
    for name in Path(text).parts[:-1]:
        part = part / name
        if part.is_symlink():
            raise OutsideStore(f"{source}: {part} is a symbolic link (to "
                               f"{os.readlink(part)}); the store writes through no link; "
                               f"refused")
    return Path(root) / text


__all__ = ["OutsideStore", "inside", "no_link_outside"]
