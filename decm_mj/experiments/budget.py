"""What a flight or a campaign will cost, estimated and checked before anything is allocated.

A flight keeps every control sample's monitors (energy, flags, estimation error, the true
state: about :data:`CONTROL_SAMPLE_BYTES` per sample at the peak, when the summary is
assembled) and every logged sample's row of ``rollout.npz`` (its fields, and the 9-point
geodesic of a metric controller: :func:`logged_row_bytes`). Its memory therefore grows
linearly with its simulated time::

    memory  = duration / control_dt * CONTROL_SAMPLE_BYTES + duration / log_dt * row bytes
    compute = duration / control_dt * SECONDS_PER_CONTROL_SAMPLE

(``duration``: the setting, or, when it is the plan's arrival time, the task's largest
arrival time ``horizon[1]``, so the check needs no plan). A campaign's memory is that of
its largest flight times the flights that run at once (its local workers), its compute the
sum over its flights. Both take resolved flights
(:class:`~decm_mj.experiments.resolve.Flight`: the task is known, nothing is planned).
:func:`check_flight` and :func:`check_campaign` refuse, with one line
naming the setting, an estimate above :class:`ResourceLimits` (``--max-memory-gb``,
``--max-hours``; defaults :data:`DEFAULT_MAX_MEMORY_GB` and :data:`DEFAULT_MAX_HOURS`).
The constants were measured on the 2-core development machine (docs/run-contract.md,
*Resource limits*); the process's own ~0.4 GB (Python, MuJoCo, casadi, numba) is not in the
estimate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from decm_mj.experiments.resolve import Flight

#: Peak bytes per control sample of a flight (the per-sample monitors while flying and the
#: arrays the summary makes of them): measured 577 B (de-ccm, task 1, 40 and 120 s).
CONTROL_SAMPLE_BYTES = 600
#: Wall seconds per control sample of a flight, for the compute estimate: de-ccm measured
#: 51 us per sample (200 s in 51 s) with the machine's two cores loaded; the other
#: controllers are faster.
SECONDS_PER_CONTROL_SAMPLE = 5e-5
#: Points of the geodesic a metric controller logs per logged sample (9 x 6 floats).
LOGGED_GEODESIC_POINTS = 9
#: Default limits: estimated memory of what runs at once (GB), estimated compute (hours).
DEFAULT_MAX_MEMORY_GB = 8.0
DEFAULT_MAX_HOURS = 24.0
_GB = 1e9


class ResourceLimitError(ValueError):
    """A flight or campaign whose estimate exceeds a limit; the message is one line."""


def _limit(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ResourceLimits:
    """The largest estimates accepted: ``max_memory_gb`` (GB, 1e9 bytes, of what runs at
    once) and ``max_hours`` (hours of compute: one flight, or the sum over a campaign)."""

    max_memory_gb: float = DEFAULT_MAX_MEMORY_GB
    max_hours: float = DEFAULT_MAX_HOURS

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_memory_gb", _limit("--max-memory-gb",
                                                         self.max_memory_gb))
        object.__setattr__(self, "max_hours", _limit("--max-hours", self.max_hours))


@dataclass(frozen=True)
class FlightEstimate:
    """A flight's estimate: ``duration_s`` (s simulated), ``duration_source`` (what set it:
    "duration" or the task's horizon), ``control_samples`` and ``logged_samples`` (floats:
    a huge duration must not overflow), ``memory_bytes``, ``compute_s`` (wall s)."""

    duration_s: float
    duration_source: str
    control_samples: float
    logged_samples: float
    memory_bytes: float
    compute_s: float


def logged_row_bytes() -> int:
    """Bytes of one logged sample: the fields of ``rollout.npz`` (float64, booleans one
    byte) and the logged geodesic (:data:`LOGGED_GEODESIC_POINTS` x 6 floats)."""
    from decm_mj.simulation.rollout import Rollout

    fields = sum(a.nbytes for a in Rollout.empty(1).arrays().values())
    return fields + LOGGED_GEODESIC_POINTS * 6 * 8


def flight_duration(flight: Flight) -> tuple[float, str]:
    """(the longest the flight can run, s; what sets it): its ``duration``, or the task's
    largest arrival time when the flight lasts the plan's arrival time."""
    if flight.settings.duration is not None:
        return float(flight.settings.duration), "duration"
    spec = flight.task
    return float(spec.horizon[1]), f"the horizon of task {spec.name!r} (the plan's T_a)"


def estimate_flight(flight: Flight) -> FlightEstimate:
    """The estimate of one flight (module docstring); no plan is made, nothing allocated."""
    settings = flight.settings
    duration, source = flight_duration(flight)
    control = duration / settings.control_dt
    logged = duration / settings.log_dt
    memory = control * CONTROL_SAMPLE_BYTES + logged * logged_row_bytes()
    return FlightEstimate(duration, source, control, logged, memory,
                          control * SECONDS_PER_CONTROL_SAMPLE)


def _gb(n_bytes: float) -> str:
    return f"{n_bytes / _GB:.3g} GB"


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.3g} h"


def _raise_hint(estimate: FlightEstimate) -> str:
    if estimate.duration_source == "duration":
        return "shorten duration or raise the limit"
    return "give a shorter duration or raise the limit"


def check_flight(flight: Flight, limits: ResourceLimits | None = None,
                 *, label: str = "the flight") -> FlightEstimate:
    """The flight's estimate; ResourceLimitError (one line naming the duration and what set
    it) when its memory or compute exceeds ``limits`` (default :class:`ResourceLimits`)."""
    limits = limits or ResourceLimits()
    settings = flight.settings
    e = estimate_flight(flight)
    what = (f"{label} of {e.duration_s:.6g} s (set by {e.duration_source}; "
            f"{e.control_samples:.3g} control samples of {settings.control_dt:g} s, "
            f"{e.logged_samples:.3g} logged samples of {settings.log_dt:g} s)")
    if e.memory_bytes > limits.max_memory_gb * _GB:
        raise ResourceLimitError(
            f"{what} would need about {_gb(e.memory_bytes)} of memory, more than "
            f"--max-memory-gb {limits.max_memory_gb:g}; {_raise_hint(e)}")
    if e.compute_s > limits.max_hours * 3600:
        raise ResourceLimitError(
            f"{what} would take about {_hours(e.compute_s)}, more than --max-hours "
            f"{limits.max_hours:g}; {_raise_hint(e)}")
    return e


@dataclass(frozen=True)
class CampaignEstimate:
    """A campaign's estimate: ``memory_bytes`` (its largest flight times ``concurrent``
    flights), ``compute_s`` (the sum over its flights), ``largest`` (the index of its
    largest flight) and ``flights``."""

    flights: int
    concurrent: int
    largest: int
    memory_bytes: float
    compute_s: float


def check_campaign(flights: Sequence[Flight], limits: ResourceLimits | None = None, *,
                   concurrent: int = 1) -> CampaignEstimate:
    """The campaign's estimate; ResourceLimitError (one line naming the largest flight)
    when ``concurrent`` of its largest flights would need more memory than ``limits``, or
    all of them more compute. Each flight is estimated from its settings alone (no plan,
    no allocation)."""
    limits = limits or ResourceLimits()
    if not flights:
        return CampaignEstimate(0, 0, -1, 0.0, 0.0)
    estimates = [estimate_flight(f) for f in flights]
    largest = max(range(len(estimates)), key=lambda i: estimates[i].memory_bytes)
    e = estimates[largest]
    at_once = max(1, min(concurrent, len(flights)))
    memory = e.memory_bytes * at_once
    compute = math.fsum(x.compute_s for x in estimates)
    head = (f"flight {largest} lasts {e.duration_s:.6g} s (set by {e.duration_source}; "
            f"{e.control_samples:.3g} control samples of "
            f"{flights[largest].settings.control_dt:g} s)")
    if memory > limits.max_memory_gb * _GB:
        raise ResourceLimitError(
            f"{head}: {at_once} such flight(s) at once would need about {_gb(memory)} of "
            f"memory, more than --max-memory-gb {limits.max_memory_gb:g}; shorten duration, "
            "use fewer --jobs or raise the limit")
    if compute > limits.max_hours * 3600:
        raise ResourceLimitError(
            f"the campaign's {len(flights)} flights would take about {_hours(compute)} of "
            f"compute ({head}), more than --max-hours {limits.max_hours:g}; fly fewer or "
            "shorter flights or raise the limit")
    return CampaignEstimate(len(flights), at_once, largest, memory, compute)


__all__ = ["CONTROL_SAMPLE_BYTES", "DEFAULT_MAX_HOURS", "DEFAULT_MAX_MEMORY_GB",
           "LOGGED_GEODESIC_POINTS", "SECONDS_PER_CONTROL_SAMPLE", "CampaignEstimate",
           "FlightEstimate", "ResourceLimitError", "ResourceLimits", "check_campaign",
           "check_flight", "estimate_flight", "flight_duration", "logged_row_bytes"]
