"""A user's controller outside decm_mj (the plugin tests fly it by ``module:attr`` and, through
the example package's entry point, by name): an LQR about hover tracking the plan, with its
gain scaled by the option ``gain_scale``; ``fail_at`` (s) makes ``command`` raise at that time
(a plugin failing mid-flight, or at its first command with 0), ``fail_in_reset`` makes
``reset`` raise, ``u_offset`` (N) is added to the command (nan: a non-finite command).
Unknown options are rejected.

Also the bad plugins of the tests: a factory that raises, one returning an object without
``command``, an attribute that is not a factory, and a factory whose controllers fail in
``reset`` from the second one built on (decm-mj's check before a flight builds the first)."""

from __future__ import annotations

import math

import numpy as np

from decm_mj.controllers.hover import hover_lqr_gain
from decm_mj.params import input_set
from decm_mj.types import ControlOutput

OPTIONS = ("gain_scale", "fail_at", "fail_in_reset", "u_offset")


class FixtureTracker:
    """u = u*(t) - gain_scale K (x - x*(t)), clipped to the input box."""

    name = "fixture-tracker"
    rate = math.nan

    def __init__(self, reference, params, gain_scale: float, fail_at: float | None,
                 fail_in_reset: bool = False, u_offset: float = 0.0) -> None:
        self.reference = reference
        self.fail_in_reset, self.u_offset = fail_in_reset, u_offset
        self.gain = gain_scale * hover_lqr_gain(params)
        self.gain_scale = gain_scale
        self.fail_at = fail_at
        box = input_set(params)
        self.lo, self.hi = box.lo, box.hi
        self.commands = 0

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        if self.fail_in_reset:
            raise RuntimeError("fixture reset failure")
        self.commands = 0

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        if self.fail_at is not None and t >= self.fail_at:
            raise RuntimeError(f"fixture failure at t = {t:.3f} s")
        x_ref, u_ref = self.reference.sample(np.array([t]))
        x_ref, u_ref = x_ref[0], u_ref[0]
        raw = u_ref - self.gain @ (x - x_ref) + self.u_offset
        u = np.clip(raw, self.lo, self.hi)
        self.commands += 1
        return ControlOutput(u=u, x_ref=x_ref, u_ref=u_ref, saturated=bool(np.any(u != raw)))

    def summary_fields(self) -> dict:
        return {"fixture_gain_scale": self.gain_scale, "fixture_commands": self.commands}


def make_tracker(context) -> FixtureTracker:
    """The factory: options gain_scale (> 0, default 1) and fail_at (s, default none)."""
    unknown = sorted(set(context.options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown option {unknown[0]!r}; valid: {', '.join(OPTIONS)}")
    scale = float(context.options.get("gain_scale", 1.0))
    if not scale > 0:
        raise ValueError(f"gain_scale must be > 0, got {scale}")
    fail_at = context.options.get("fail_at")
    return FixtureTracker(context.reference, context.params, scale,
                          None if fail_at is None else float(fail_at),
                          bool(context.options.get("fail_in_reset", False)),
                          float(context.options.get("u_offset", 0.0)))


def raising_factory(context):
    raise RuntimeError("this factory always fails")


def no_command_factory(context):
    return object()


NOT_A_FACTORY = 42

_BUILT = []


def fails_when_flown(context) -> FixtureTracker:
    """The first controller built is sound, every later one fails in reset: it passes the
    check before the flight and fails in the flight itself, before its first sample."""
    _BUILT.append(1)
    return FixtureTracker(context.reference, context.params, 1.0, None,
                          fail_in_reset=len(_BUILT) > 1)
