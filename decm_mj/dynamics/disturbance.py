"""Disturbance fields d(t, x) acting on the propellers (matched: x' = ... + B(x) d).

A field is any object with ``__call__(t, x) -> d`` for a single state x (6,) returning (2,)
in newtons (one value per rotor), plus optional ``batch(x) -> (..., 2)`` for arrays.
Wrap a plain function of x with :func:`state_field` or of (t, x) with :func:`time_state_field`.

The paper's field (docs/run-contract.md, reference setup):
``d(x) = s * rho(p_x, p_z) * 0.5 (v_x^2 + v_z^2) [1, 1]``,
``rho = 1 / ((p_x - 5)^2 + (p_z - 5)^2 + 1)``; the default sign s = -1 is the authors'
code (a drag-like loss of thrust), s = +1 the paper's text.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from decm_mj.params import INPUT_DIM, STATE_DIM

DEFAULT_SIGN = -1.0


def disturbance_intensity(px: np.ndarray, pz: np.ndarray) -> np.ndarray:
    """rho(p_x, p_z) = 1 / ((p_x - 5)^2 + (p_z - 5)^2 + 1), dimensionless, same shape."""
    return 1.0 / ((np.asarray(px) - 5.0) ** 2 + (np.asarray(pz) - 5.0) ** 2 + 1.0)


@dataclass(frozen=True)
class PaperDisturbance:
    """The paper's state-dependent disturbance with a selectable sign (+1 or -1) and a
    scale factor (dimensionless, > 0; 1 = the paper's field; the product with 1.0 is exact,
    so scale 1 gives the unscaled values bitwise)."""

    sign: float = DEFAULT_SIGN
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.sign not in (-1.0, 1.0):
            raise ValueError(f"disturbance sign must be +1 or -1, got {self.sign!r}")
        if not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale)
                and self.scale > 0):
            raise ValueError(f"disturbance scale must be positive and finite, got "
                             f"{self.scale!r}")

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        px, pz, vx, vz = x[0], x[1], x[3], x[4]
        rho = 1.0 / ((px - 5.0) ** 2 + (pz - 5.0) ** 2 + 1.0)
        v = self.sign * rho * 0.5 * (vx * vx + vz * vz) * self.scale
        return np.array([v, v])

    def scalar(self, x: np.ndarray) -> float:
        """The common per-rotor value (both rotors get the same force), N."""
        px, pz, vx, vz = x[0], x[1], x[3], x[4]
        return (self.sign * 0.5 * (vx * vx + vz * vz)
                / ((px - 5.0) ** 2 + (pz - 5.0) ** 2 + 1.0)) * self.scale

    def batch(self, x: np.ndarray) -> np.ndarray:
        """d for states (..., 6) -> (..., 2)."""
        x = np.asarray(x, dtype=float)
        v = self.sign * disturbance_intensity(x[..., 0], x[..., 1]) * 0.5 * (
            x[..., 3] ** 2 + x[..., 4] ** 2) * self.scale
        return np.stack([v, v], axis=-1)


@dataclass(frozen=True)
class ZeroDisturbance:
    """No disturbance."""

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.zeros(INPUT_DIM)

    def batch(self, x: np.ndarray) -> np.ndarray:
        return np.zeros((*np.shape(x)[:-1], INPUT_DIM))


@dataclass(frozen=True)
class ConstantDisturbance:
    """A constant force per rotor (N), for tests and estimator checks."""

    value: tuple[float, float]

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.array(self.value, dtype=float)

    def batch(self, x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.array(self.value, float), (*np.shape(x)[:-1], INPUT_DIM)).copy()


@dataclass(frozen=True)
class _FunctionField:
    fn: Callable
    time_dependent: bool
    name: str

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.fn(t, x) if self.time_dependent else self.fn(x)

    def batch(self, x: np.ndarray) -> np.ndarray:
        if self.time_dependent:
            raise TypeError(f"{self.name} depends on time; evaluate it sample by sample")
        x = np.asarray(x, dtype=float)
        flat = x.reshape(-1, STATE_DIM)
        return np.stack([np.asarray(self.fn(r), float) for r in flat]).reshape(
            *x.shape[:-1], INPUT_DIM)


def state_field(fn: Callable[[np.ndarray], np.ndarray]) -> _FunctionField:
    """Wrap a user function d(x) (state (6,) -> (2,) N) as a disturbance field."""
    return _FunctionField(fn, False, getattr(fn, "__name__", "field"))


def time_state_field(fn: Callable[[float, np.ndarray], np.ndarray]) -> _FunctionField:
    """Wrap a user function d(t, x) (time s, state (6,) -> (2,) N) as a disturbance field."""
    return _FunctionField(fn, True, getattr(fn, "__name__", "field"))


def checked_value(field, t: float, x: np.ndarray) -> np.ndarray:
    """Evaluate a field once and validate it: shape (2,), finite. Names the bad value."""
    d = np.asarray(field(t, x), dtype=float)
    if d.shape != (INPUT_DIM,):
        raise ValueError(
            f"disturbance field {field!r} returned shape {d.shape} at t={t:.6g}; expected (2,)")
    if not np.all(np.isfinite(d)):
        raise ValueError(f"disturbance field {field!r} returned non-finite value {d} at t={t:.6g}")
    return d


#: How a simulation backend evaluates a field: no force, the paper's scalar fast path, or a
#: generic call d(t, x).
MODE_ZERO, MODE_PAPER, MODE_GENERIC = 0, 1, 2


def evaluation_mode(field) -> int:
    """MODE_ZERO for None / ZeroDisturbance, MODE_PAPER for PaperDisturbance, MODE_GENERIC
    for any other callable; TypeError naming the value otherwise."""
    if isinstance(field, PaperDisturbance):
        return MODE_PAPER
    if field is None or isinstance(field, ZeroDisturbance):
        return MODE_ZERO
    if not callable(field):
        raise TypeError(f"disturbance field must be callable d(t, x), got {field!r}")
    return MODE_GENERIC


def true_disturbance(x: np.ndarray, sign: float = DEFAULT_SIGN) -> np.ndarray:
    """The reference d(x) for states (..., 6) -> (..., 2), N, default sign -1."""
    return PaperDisturbance(sign).batch(x)


__all__ = [
    "DEFAULT_SIGN", "ConstantDisturbance", "PaperDisturbance", "ZeroDisturbance",
    "checked_value", "disturbance_intensity", "evaluation_mode", "state_field", "time_state_field",
    "true_disturbance",
]

