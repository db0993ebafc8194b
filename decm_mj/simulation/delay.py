"""Input-delay buffer: the plant receives the command issued ``delay`` seconds earlier.

Time is counted in physics steps (the delay must be a whole number of steps ``sim_dt``).
A command issued at physics step n is applied from step n + delay_steps on; until the first
delayed command arrives the plant receives a fallback input, by default the nominal hover
input m g / 2 per rotor (what the vehicle would hold before the controller's first command
reaches it). With zero delay a command applies at the step where it is issued.

The buffer keeps both sides: :attr:`InputDelayBuffer.commanded` (latest command) and
:attr:`InputDelayBuffer.applied` (what the plant gets now).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


class InputDelayBuffer:
    """FIFO of (apply_step, u1, u2) for a delay of ``delay_steps`` physics steps (>= 0)."""

    __slots__ = ("_queue", "applied", "commanded", "delay_steps")

    def __init__(self, delay_steps: int, fallback: tuple[float, float]) -> None:
        if not (isinstance(delay_steps, int) and delay_steps >= 0):
            raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
        self.delay_steps = delay_steps
        self._queue: deque[tuple[int, float, float]] = deque()
        self.applied = (float(fallback[0]), float(fallback[1]))
        self.commanded = self.applied

    def push(self, step: int, u1: float, u2: float) -> None:
        """Record a command issued at physics step ``step`` (non-decreasing)."""
        self.commanded = (u1, u2)
        self._queue.append((step + self.delay_steps, u1, u2))

    def advance(self, step: int) -> tuple[float, float]:
        """The input applied at physics step ``step``: the newest command due by then."""
        q = self._queue
        while q and q[0][0] <= step:
            _, u1, u2 = q.popleft()
            self.applied = (u1, u2)
        return self.applied

    def next_change(self) -> int | None:
        """The physics step at which the applied input next changes (None if never)."""
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)


@dataclass(frozen=True)
class ActuationPreset:
    """Named actuation numbers of a class of real vehicles (only these: not their mass or
    size, the vehicle stays the project's planar quadrotor).

    motor_tau_s: first-order thrust lag time constant of each rotor (s);
    delay_ms: input latency (ms), the plant's input delay.
    """

    name: str
    motor_tau_s: float
    delay_ms: float
    source: str


#: The actuation presets by name (``--actuation``). slow-motors: a 72 ms motor time
#: constant, the order identified from flight data for small (tens of grams) research
#: quadrotors, and 20 ms input latency, a radio link plus motion capture on common research
#: platforms. The numbers are borrowed as actuation figures only.
ACTUATION_PRESETS = {
    "slow-motors": ActuationPreset(
        "slow-motors", 0.072, 20.0,
        "motor time constant of the order identified for small research quadrotors; "
        "radio plus motion-capture latency of common research platforms"),
}


def actuation_preset(name: str) -> ActuationPreset:
    """The preset by name; ValueError listing the valid names otherwise."""
    if name not in ACTUATION_PRESETS:
        raise ValueError(f"unknown actuation preset {name!r}; valid: "
                         f"{', '.join(ACTUATION_PRESETS)}")
    return ACTUATION_PRESETS[name]


__all__ = ["ACTUATION_PRESETS", "ActuationPreset", "InputDelayBuffer", "actuation_preset"]
