"""dm_control's OpenGL backend on a machine without a display.

dm_control chooses its rendering backend once, when ``dm_control._render`` is first imported:
``MUJOCO_GL`` if set, else the first of GLFW, EGL, OSMesa that imports. Without a display,
GLFW still imports but warns (``GLFWError: X11: The DISPLAY environment variable is
missing``) and cannot render, and auto-selection never reaches EGL. Nothing in the suite
renders, so :func:`no_display_backend` imports dm_control with ``MUJOCO_GL=disable`` there:
no warning, and a ``physics.render`` raises dm_control's "No OpenGL rendering backend" instead
of failing inside GLFW. To render on such a machine, set ``MUJOCO_GL=egl`` (or ``osmesa``)
before importing: a value that is set is never touched.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

#: The value dm_control reads as "no rendering backend".
NO_BACKEND = "disable"


def lacks_display(environ: Mapping[str, str] | None = None, platform: str | None = None
                  ) -> bool:
    """Whether dm_control would try GLFW without a display: Linux, ``MUJOCO_GL`` unset, and
    neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set (other systems have a window server)."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    return (platform.startswith("linux") and "MUJOCO_GL" not in environ
            and not environ.get("DISPLAY") and not environ.get("WAYLAND_DISPLAY"))


@contextmanager
def no_display_backend() -> Iterator[None]:
    """Within the block, ``MUJOCO_GL=disable`` when :func:`lacks_display`; the environment is
    restored on exit (the choice stays with dm_control, which read it at import)."""
    if not lacks_display():
        yield
        return
    os.environ["MUJOCO_GL"] = NO_BACKEND
    try:
        yield
    finally:
        os.environ.pop("MUJOCO_GL", None)


__all__ = ["NO_BACKEND", "lacks_display", "no_display_backend"]
