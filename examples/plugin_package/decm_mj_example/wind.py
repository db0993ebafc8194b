"""A disturbance plugin: a steady sideways wind with a sinusoidal gust, as a body force.

Registered as ``sine-wind`` (entry point group ``decm_mj.disturbances``); options are the
factory's keyword arguments (``--disturbance-option mean=0.3``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SineWind:
    """F_x(t) = mean + amplitude sin(2 pi frequency t + phase) in N (world frame); no
    matched part, no torque. The phase comes from the seed."""

    mean: float
    amplitude: float
    frequency: float
    phase: float

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.zeros(2)  # nothing through the rotors

    def body(self, t: float, x: np.ndarray) -> np.ndarray:
        fx = self.mean + self.amplitude * math.sin(2 * math.pi * self.frequency * t + self.phase)
        return np.array([fx, 0.0, 0.0])


def make_sine_wind(mean: float = 0.2, amplitude: float = 0.3, frequency: float = 0.5,
                   seed: int = 0) -> SineWind:
    """The factory: forces in N, frequency in Hz; ``seed`` (the flight's, unless given) picks
    the gust's phase."""
    if not frequency > 0:
        raise ValueError(f"frequency must be > 0 Hz, got {frequency!r}")
    phase = float(np.random.default_rng(seed).uniform(0, 2 * math.pi))
    return SineWind(float(mean), float(amplitude), float(frequency), phase)
