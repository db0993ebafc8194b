"""Certificate telemetry: did Theorem 1's promise hold on a flight? (summary.json
``certificate``, docs/run-contract.md). Never a reason to stop a flight.

The promise, as checked here: after the settling time (the first second, in which the 2 m
start offsets saturate the inputs on purpose) the state stayed in the state set X enlarged
by a slack per coordinate, the input never saturated, and the energy ratio
E(t) / (E(0) (exp(-2 lambda t) + floor)) stayed at most 1 + a tolerance. The slack is a
fraction of each coordinate's interval in X (:data:`DEFAULT_SLACK_FRACTION`): the plans of
tasks 1 and 2 ride v_z = +-1, the edge of X, so without a slack millimetre-per-second
tracking errors would break it.

The telemetry is computed from the statistics accumulated at every control sample
(:class:`decm_mj.simulation.summary.RunStatistics`): times are simulation times (s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decm_mj.params import STATE_NAMES, STATE_SET, Box

#: Slack of X per coordinate, as a fraction of the coordinate's interval width.
DEFAULT_SLACK_FRACTION = 0.05
#: Tolerance on the energy ratio: the promise holds while the ratio is <= 1 + this.
DEFAULT_ENERGY_TOLERANCE = 0.05
#: The settling time (s after t0) before which the promise is not checked.
DEFAULT_SETTLE_S = 1.0


@dataclass(frozen=True)
class CertificateSettings:
    """settle_s: s after t0 before which nothing is checked; slack_fraction: X's slack per
    coordinate as a fraction of its width (>= 0); energy_tolerance: allowed excess of the
    energy ratio over 1 (>= 0); state_set: X."""

    settle_s: float = DEFAULT_SETTLE_S
    slack_fraction: float = DEFAULT_SLACK_FRACTION
    energy_tolerance: float = DEFAULT_ENERGY_TOLERANCE
    state_set: Box = STATE_SET

    def __post_init__(self) -> None:
        for name in ("settle_s", "slack_fraction", "energy_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"certificate {name} must be a finite number >= 0, got {v!r}")

    def slack(self) -> np.ndarray:
        """The slack (6,) per state coordinate (m, rad, m/s, rad/s)."""
        return self.slack_fraction * (self.state_set.hi - self.state_set.lo)


def _first_time(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def certificate(t: np.ndarray, x: np.ndarray, saturated: np.ndarray, t0: float,
                control_dt: float, ratio_t: np.ndarray, ratio: np.ndarray,
                eeb_violations: int | None, first_eeb_violation_s: float | None,
                settings: CertificateSettings | None = None) -> dict:
    """The certificate block of one flight.

    t (N,) simulation times of the control samples (s); x (N, 6) the true states; saturated
    (N,) bool; t0 the start time (s); control_dt (s; each sample stands for one period);
    ratio_t, ratio (M,): the energy ratio at the samples where it is defined (not saturated,
    geodesic converged; empty without a contraction rate); eeb_violations: count, None for a
    controller without an estimation error bound; first_eeb_violation_s: its first time.

    Fields: held (None without an energy ratio: no contraction certificate), broken_by
    (which of "X", "saturation", "energy" failed after settling), settle_s, slack
    ({coordinate: slack}), slack_fraction, tolerance, time_outside_X_s, first_exit_time_s
    (first sample outside X itself), first_break_time_s (first sample after settling
    outside X + slack, saturated, or with the ratio above 1 + tolerance),
    max_excursion_beyond_X ({coordinate: largest distance beyond X}, 0 if never outside),
    saturated_fraction, first_saturation_time_s, energy_bound_ratio_max (whole flight),
    energy_bound_ratio_max_after_settle, eeb_violations, first_eeb_violation_time_s.
    """
    s = settings or CertificateSettings()
    t = np.asarray(t, dtype=float).reshape(-1)
    x = np.asarray(x, dtype=float).reshape(-1, len(STATE_NAMES))
    saturated = np.asarray(saturated, dtype=bool).reshape(-1)
    if not (len(t) == len(x) == len(saturated)):
        raise ValueError(f"certificate inputs disagree in length: t {len(t)}, x {len(x)}, "
                         f"saturated {len(saturated)}")
    ratio_t = np.asarray(ratio_t, dtype=float).reshape(-1)
    ratio = np.asarray(ratio, dtype=float).reshape(-1)
    lo, hi = s.state_set.lo, s.state_set.hi
    beyond = np.maximum(np.maximum(lo - x, x - hi), 0.0) if len(x) else np.zeros((0, 6))
    outside = np.any(beyond > 0, axis=1)
    slack = s.slack()
    late = t - t0 >= s.settle_s - 1e-9
    out_slack = np.any(beyond > slack, axis=1) & late
    sat_late = saturated & late
    late_ratio = ratio_t - t0 >= s.settle_s - 1e-9
    over = late_ratio & (ratio > 1.0 + s.energy_tolerance)
    broken = []
    if out_slack.any():
        broken.append("X")
    if sat_late.any():
        broken.append("saturation")
    if over.any():
        broken.append("energy")
    breaks = [v for v in (_first_time(t, out_slack), _first_time(t, sat_late),
                          _first_time(ratio_t, over)) if v is not None]
    has_ratio = ratio.size > 0
    return {
        "held": (not broken) if has_ratio else None,
        "broken_by": broken,
        "settle_s": float(s.settle_s),
        "slack": {name: float(v) for name, v in zip(STATE_NAMES, slack, strict=True)},
        "slack_fraction": float(s.slack_fraction),
        "tolerance": float(s.energy_tolerance),
        "time_outside_X_s": float(np.count_nonzero(outside) * control_dt),
        "first_exit_time_s": _first_time(t, outside),
        "first_break_time_s": min(breaks) if breaks else None,
        "max_excursion_beyond_X": {name: float(beyond[:, i].max()) if len(x) else 0.0
                                   for i, name in enumerate(STATE_NAMES)},
        "saturated_fraction": float(saturated.mean()) if len(saturated) else 0.0,
        "first_saturation_time_s": _first_time(t, saturated),
        "energy_bound_ratio_max": float(ratio.max()) if has_ratio else None,
        "energy_bound_ratio_max_after_settle": float(ratio[late_ratio].max())
        if late_ratio.any() else None,
        "eeb_violations": None if eeb_violations is None else int(eeb_violations),
        "first_eeb_violation_time_s": None if eeb_violations is None else (
            first_eeb_violation_s),
    }


def certificate_events(summary: dict) -> list[tuple[float, str]]:
    """The events of a flight for the recording's timeline, from its summary: (time s,
    label) for the first exit from X, the first break of the certificate, the first
    saturation, the first EEB violation and the crash (or another early end), by time."""
    block = summary.get("certificate") or {}
    events = []
    for key, label in (("first_exit_time_s", "first exit from X"),
                       ("first_break_time_s", "certificate broken ({})"),
                       ("first_saturation_time_s", "first input saturation"),
                       ("first_eeb_violation_time_s", "first EEB violation")):
        t = block.get(key)
        if t is not None:
            events.append((float(t), label.format(", ".join(block.get("broken_by") or []))))
    crash = summary.get("crash")
    if isinstance(crash, dict) and crash.get("time_s") is not None:
        events.append((float(crash["time_s"]), f"crash into {crash.get('obstacle')} at "
                       f"{float(crash.get('impact_speed_m_s') or 0.0):.3g} m/s"))
    elif summary.get("status") not in (None, "ok") and summary.get("end_time_s") is not None:
        events.append((float(summary["end_time_s"]), f"{summary['status']}: "
                       f"{summary.get('reason') or ''}"))
    return sorted(events)


__all__ = ["DEFAULT_ENERGY_TOLERANCE", "DEFAULT_SETTLE_S", "DEFAULT_SLACK_FRACTION",
           "CertificateSettings", "certificate", "certificate_events"]
