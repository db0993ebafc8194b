"""A task plugin: the four-posts obstacle field, shipped as a TOML file inside the package.

Registered as ``four-posts`` (entry point group ``decm_mj.tasks``); the value is a function
returning the task file's path (a TaskSpec would do as well)."""

from __future__ import annotations

from pathlib import Path


def four_posts() -> Path:
    """The path of the packaged task file."""
    return Path(__file__).with_name("four_posts.toml")
