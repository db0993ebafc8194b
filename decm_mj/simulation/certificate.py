"""Theorem 1 as an implication, checked at every control sample (summary.json
``certificate``, docs/run-contract.md). Telemetry: never a reason to stop a flight.

Theorem 1 says: if the input stays unsaturated, the law's robust Riemann energy (RRE)
condition holds for the applied input, the disturbance estimate is within its bound and the
geodesic is the minimizer, then dE/dt <= -2 lambda E, so for any earlier time s
E(t) <= E(s) exp(-2 lambda (t - s)). This module reports the *hypotheses* and the
*conclusion* apart:

* hypotheses, per control sample, each with the share of samples on which it held and its
  first failure: ``H_U`` the command was not clipped to U; ``H_RRE`` the RRE condition held
  for the returned input; ``H_EEB`` ||d_check - d_true|| <= the bound the law used (d_check
  is the disturbance value the law put into its condition: DE-CCM's filtered estimate with
  its EEB; the learned value d_hat(x) with bound 0 for CCM and Ad-CCM, with b_d for RCCM);
  ``H_geo`` the geodesic converged; ``H_X`` the true state is in X (exactly X: also the
  time outside and the largest excursion per coordinate). X does not cut the check: where
  the local hypotheses hold the decay follows at that sample; the CCM property on X is what
  makes such an input exist, so leaving X is a reported hypothesis failure of its own.
  The static hypotheses of the settings (:func:`static_hypotheses`) are reported with them.
* conclusion, on every maximal span of consecutive samples where H_U, H_RRE, H_EEB and
  H_geo hold: E(t) + E_f <= (1 + tol) (min over earlier samples s of the span of
  E(s) exp(-2 lambda (t - s)) + E_f). The floor E_f is stated in metres
  (:class:`CertificateSettings`): the energy of a position offset of ``floor_m`` at hover.

Pure functions of per-sample arrays (``RunStatistics.per_sample()`` or a rollout's logged
arrays); times in the block are simulation times (s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decm_mj.dynamics.body_forces import is_matched
from decm_mj.params import STATE_NAMES, STATE_SET, Box

#: Tolerance on the conclusion's ratio: it holds at a sample while the ratio <= 1 + this.
DEFAULT_TOLERANCE = 0.05
#: The floor of the conclusion, as a position offset at hover (m): what the testbed cannot
#: resolve. The plan is a trajectory of the dynamics only to 0.13 / 0.13 / 0.22 mm per
#: collocation segment (tasks 1-3: open loop under u* from each knot to the next); the
#: sample-and-hold at the 0.2 ms control step leaves a residual of 0.34-0.56 mm (the lowest
#: level of a `cancel` flight's energy after 2 s, tasks 1-3; 0.19-0.47 mm at 0.1 ms); the
#: geodesic's tolerance is relative (1e-8 E) and the estimation error is the theorem's own
#: hypothesis (H_EEB). Together about 0.6-0.8 mm: rounded up, 1 mm (docs/findings.md,
#: *The certificate's floor*).
DEFAULT_FLOOR_M = 1e-3
#: Riemann energy per squared metre of a position offset at hover: the p-block of M(0)
#: of the default metric is diag(8.212, 8.201) (M depends on phi and v_x only, so the
#: geodesic of a pure position offset is straight and E = dp^T M_pp dp). Tested.
HOVER_ENERGY_PER_M2 = 8.2
#: ``held`` is null when the span hypotheses held on less than this share of the samples.
MIN_APPLICABLE_FRACTION = 0.5
#: H_X also reports the share of the samples from this time after t0 on (s): the start
#: offsets of the tasks carry the state out of X on purpose in the first seconds.
DEFAULT_X_AFTER_S = 2.0
#: At most this many episodes of violations are listed in the block; violating samples
#: less than EPISODE_GAP_S (s) apart are one episode.
MAX_EPISODES = 20
EPISODE_GAP_S = 0.05
#: The span hypotheses (those that cut the check), in order.
SPAN_HYPOTHESES = ("H_U", "H_RRE", "H_EEB", "H_geo")


def _finite_nonnegative(name: str, v) -> None:
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and v >= 0):
        raise ValueError(f"certificate {name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class CertificateSettings:
    """tolerance: allowed excess of the conclusion's ratio over 1 (>= 0); floor_m: the floor
    as a position offset at hover (m, >= 0); energy_per_m2: E per m^2 of such an offset;
    min_applicable_fraction: below this share of samples with the span hypotheses, ``held``
    is null (in [0, 1]); x_after_s: H_X's second share starts this long after t0 (s);
    state_set: X."""

    tolerance: float = DEFAULT_TOLERANCE
    floor_m: float = DEFAULT_FLOOR_M
    energy_per_m2: float = HOVER_ENERGY_PER_M2
    min_applicable_fraction: float = MIN_APPLICABLE_FRACTION
    x_after_s: float = DEFAULT_X_AFTER_S
    state_set: Box = STATE_SET

    def __post_init__(self) -> None:
        for name in ("tolerance", "floor_m", "energy_per_m2", "min_applicable_fraction",
                     "x_after_s"):
            _finite_nonnegative(name, getattr(self, name))
        if self.min_applicable_fraction > 1:
            raise ValueError("certificate min_applicable_fraction must be in [0, 1], got "
                             f"{self.min_applicable_fraction!r}")

    @property
    def energy_floor(self) -> float:
        """E_f = energy_per_m2 floor_m^2 (energy units)."""
        return self.energy_per_m2 * self.floor_m ** 2


@dataclass(frozen=True)
class StaticHypotheses:
    """The hypotheses fixed by a flight's settings. unmodelled_delay_s: input delay the
    controller does not model (s); unmodelled_motor_tau_s: motor lag it does not model (s);
    disturbance_matched: the disturbance acts through B only (false for a field with a body
    force or torque, ``body(t, x)``: outside Theorem 1's model);
    plant_matches_model: no plant mismatch; state_exact: no measurement noise."""

    unmodelled_delay_s: float = 0.0
    unmodelled_motor_tau_s: float = 0.0
    disturbance_matched: bool = True
    plant_matches_model: bool = True
    state_exact: bool = True

    @property
    def hold(self) -> bool:
        return (self.unmodelled_delay_s == 0 and self.unmodelled_motor_tau_s == 0
                and self.disturbance_matched and self.plant_matches_model and self.state_exact)

    def to_dict(self) -> dict:
        return {"hold": self.hold, "unmodelled_delay_s": float(self.unmodelled_delay_s),
                "unmodelled_motor_tau_s": float(self.unmodelled_motor_tau_s),
                "disturbance_matched": bool(self.disturbance_matched),
                "plant_matches_model": bool(self.plant_matches_model),
                "state_exact": bool(self.state_exact)}


def static_hypotheses(config, controller=None, noise_std=None,
                      disturbance=None) -> StaticHypotheses:
    """The static hypotheses of a :class:`decm_mj.simulation.config.SimulationConfig`: its
    delay and motor lag minus what the controller models (its optional attributes
    ``modelled_delay_s``, ``modelled_motor_tau_s``), mismatch, measurement noise and
    whether the disturbance field is matched (:func:`~decm_mj.dynamics.body_forces.is_matched`)."""
    delay = float(getattr(config, "delay", 0.0) or 0.0)
    tau = float(getattr(config, "motor_tau", 0.0) or 0.0)
    mismatch = getattr(config, "mismatch", None)
    noise = np.asarray(0.0 if noise_std is None else noise_std, dtype=float)
    return StaticHypotheses(
        unmodelled_delay_s=max(0.0, delay - float(getattr(controller, "modelled_delay_s", 0.0))),
        unmodelled_motor_tau_s=max(0.0, tau - float(getattr(controller, "modelled_motor_tau_s",
                                                            0.0))),
        disturbance_matched=is_matched(disturbance),
        plant_matches_model=mismatch is None or bool(mismatch.is_nominal),
        state_exact=not bool(np.any(noise > 0)))


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def _hypothesis(t: np.ndarray, ok: np.ndarray) -> dict:
    return {"share": float(ok.mean()) if ok.size else None,
            "first_failure_s": _first(t, ~ok)}


def span_hypotheses(per_sample: dict) -> dict[str, np.ndarray]:
    """The span hypotheses (N,) bool per sample: H_U, H_RRE, H_EEB, H_geo. H_EEB holds where
    ||d_check - d_true|| <= eeb, and where the law used no bound (eeb nan: not applicable)."""
    sat = np.asarray(per_sample["saturated"], dtype=bool)
    err = np.asarray(per_sample["estimation_error"], dtype=float)
    eeb = np.asarray(per_sample["eeb"], dtype=float)
    with np.errstate(invalid="ignore"):
        eeb_ok = np.where(np.isnan(eeb), True, err <= eeb)
    return {"H_U": ~sat, "H_RRE": np.asarray(per_sample["rre_ok"], dtype=bool),
            "H_EEB": eeb_ok, "H_geo": np.asarray(per_sample["geodesic_ok"], dtype=bool)}


def conclusion_ratio(t_rel: np.ndarray, energy: np.ndarray, applicable: np.ndarray,
                     rate: float, energy_floor: float) -> tuple[np.ndarray, np.ndarray]:
    """(ratio (N,), span id (N,)): on each maximal run of applicable samples with a finite
    energy, ratio_k = (E_k + E_f) / (min over earlier samples s of the run of
    E_s exp(-2 rate (t_k - t_s)) + E_f); nan at the first sample of a run and outside runs;
    span id -1 outside runs."""
    e = np.asarray(energy, dtype=float)
    t = np.asarray(t_rel, dtype=float)
    use = np.asarray(applicable, dtype=bool) & np.isfinite(e)
    ratio = np.full(e.shape, np.nan)
    span = np.full(e.shape, -1, dtype=int)
    if not use.any():
        return ratio, span
    starts = np.flatnonzero(use & ~np.r_[False, use[:-1]])
    ends = np.flatnonzero(use & ~np.r_[use[1:], False]) + 1
    for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
        span[a:b] = j
        if 2.0 * rate * (t[b - 1] - t[a]) > 600.0:  # exp would overflow: the recursion
            m = math.inf
            for k in range(a + 1, b):
                m = min(m, e[k - 1]) * math.exp(-2.0 * rate * (t[k] - t[k - 1]))
                ratio[k] = (e[k] + energy_floor) / (m + energy_floor)
            continue
        # m_k = min_{a <= s < k} E_s exp(-2 rate (t_k - t_s)) = exp(-2 rate t_k) *
        # min_{s < k} E_s exp(2 rate t_s); computed relative to t_a so nothing overflows
        g = e[a:b] * np.exp(2.0 * rate * (t[a:b] - t[a]))
        running = np.minimum.accumulate(g)[:-1]
        m = running * np.exp(-2.0 * rate * (t[a + 1:b] - t[a]))
        ratio[a + 1:b] = (e[a + 1:b] + energy_floor) / (m + energy_floor)
    return ratio, span


def _episodes(t: np.ndarray, over: np.ndarray, ratio: np.ndarray) -> list[list[float]]:
    """[start s, end s, largest ratio] of each episode: violating samples less than
    EPISODE_GAP_S apart belong to one episode (a ratio that crosses 1 + tol at every other
    sample is one episode, not one per sample)."""
    idx = np.flatnonzero(over)
    if not idx.size:
        return []
    cut = np.flatnonzero(np.diff(t[idx]) > EPISODE_GAP_S) + 1
    groups = np.split(idx, cut)[:MAX_EPISODES]
    return [[float(t[g[0]]), float(t[g[-1]]), float(np.max(ratio[g]))] for g in groups]


def _x_block(t: np.ndarray, t_rel: np.ndarray, x: np.ndarray, control_dt: float,
             s: CertificateSettings) -> dict:
    lo, hi = s.state_set.lo, s.state_set.hi
    beyond = np.maximum(np.maximum(lo - x, x - hi), 0.0) if len(x) else np.zeros((0, 6))
    inside = ~np.any(beyond > 0, axis=1)
    late = t_rel >= s.x_after_s - 1e-9
    out = _hypothesis(t, inside)
    out.update({
        "share_after_s": float(inside[late].mean()) if late.any() else None,
        "after_s": float(s.x_after_s),
        "time_outside_s": float(np.count_nonzero(~inside) * control_dt),
        "max_excursion": {name: float(beyond[:, i].max()) if len(x) else 0.0
                          for i, name in enumerate(STATE_NAMES)},
    })
    return out


def certificate(per_sample: dict, t0: float, control_dt: float, rate: float,
                settings: CertificateSettings | None = None,
                static: StaticHypotheses | None = None) -> dict:
    """The certificate block of one flight.

    per_sample: arrays of N control samples (``RunStatistics.per_sample()``): t_rel (s since
    t0), energy, saturated, rre_ok, geodesic_ok (bool), estimation_error (N, nan: none),
    eeb (N, nan: none), x (N, 6). rate: the contraction rate lambda (1/s; nan: none).
    Fields: held, applicable_fraction, static_hypotheses, hypotheses {H_U, H_RRE, H_EEB,
    H_geo, H_X}, conclusion (docs/run-contract.md, *The certificate block*).
    """
    s = settings or CertificateSettings()
    static = static or StaticHypotheses()
    t_rel = np.asarray(per_sample["t_rel"], dtype=float).reshape(-1)
    n = len(t_rel)
    energy = np.asarray(per_sample["energy"], dtype=float).reshape(-1)
    x = np.asarray(per_sample["x"], dtype=float).reshape(-1, len(STATE_NAMES))
    hyp = span_hypotheses(per_sample)
    for name, arr in (("energy", energy), ("x", x), *hyp.items()):
        if len(arr) != n:
            raise ValueError(f"certificate inputs disagree in length: t_rel {n}, {name} "
                             f"{len(arr)}")
    t = t0 + t_rel
    applicable = np.logical_and.reduce(list(hyp.values())) if n else np.zeros(0, bool)
    hypotheses = {name: _hypothesis(t, ok) for name, ok in hyp.items()}
    hypotheses["H_X"] = _x_block(t, t_rel, x, control_dt, s)
    has_rate = math.isfinite(rate) and rate > 0 and bool(np.isfinite(energy).any())
    ratio, span = conclusion_ratio(t_rel, energy, applicable, rate, s.energy_floor) \
        if has_rate else (np.full(n, np.nan), np.full(n, -1))
    checked = np.isfinite(ratio)
    over = checked & (ratio > 1.0 + s.tolerance)
    applicable_fraction = float(applicable.mean()) if n else 0.0
    first = int(np.flatnonzero(over)[0]) if over.any() else None
    if not has_rate or applicable_fraction < s.min_applicable_fraction or not checked.any():
        held = None
    else:
        held = not over.any()
    conclusion = {
        "tolerance": float(s.tolerance),
        "floor_m": float(s.floor_m),
        "energy_floor": float(s.energy_floor),
        "rate": float(rate) if has_rate else None,
        "checked_samples": int(np.count_nonzero(checked)),
        "spans": int(span.max() + 1) if has_rate and n else 0,
        "ratio_max": float(np.max(ratio[checked])) if checked.any() else None,
        "within_tolerance_share": float(1.0 - np.count_nonzero(over) / checked.sum())
        if checked.any() else None,
        "first_violation_s": None if first is None else float(t[first]),
        "first_violation_ratio": None if first is None else float(ratio[first]),
        "violation_samples": int(np.count_nonzero(over)),
        "violation_episodes": _episodes(t, over, ratio),
    }
    return {"held": held, "applicable_fraction": applicable_fraction,
            "min_applicable_fraction": float(s.min_applicable_fraction),
            "static_hypotheses": static.to_dict(), "hypotheses": hypotheses,
            "conclusion": conclusion}


def rollout_per_sample(rollout, t0: float | None = None) -> dict[str, np.ndarray]:
    """The per-sample arrays of :func:`certificate` from a rollout's logged arrays (at the
    log samples; at every control sample with ``--log-dt`` equal to the control step).
    The rollout's last row (the final state after an early end) carries no energy."""
    t = np.asarray(rollout.t, dtype=float)
    t0 = float(t[0]) if t0 is None and len(t) else float(t0 or 0.0)
    err = np.hypot(*(np.asarray(rollout.d_est) - np.asarray(rollout.d_true)).T) \
        if len(t) else np.zeros(0)
    return {"t_rel": t - t0, "energy": np.asarray(rollout.energy, dtype=float),
            "saturated": np.asarray(rollout.saturated, dtype=bool),
            "rre_ok": np.asarray(rollout.rre_satisfied, dtype=bool),
            "geodesic_ok": np.asarray(rollout.geodesic_converged, dtype=bool),
            "estimation_error": err, "eeb": np.asarray(rollout.eeb, dtype=float),
            "x": np.asarray(rollout.x, dtype=float)}


def certificate_trace(per_sample: dict, t0: float, rate: float,
                      settings: CertificateSettings | None = None) -> dict:
    """For the recording: t (N,) simulation times, ratio (N,) the conclusion's ratio (nan
    where not checked) and failed_spans [(start s, end s, "H_U, H_EEB"), ...] the runs of
    samples where a span hypothesis failed (names of those that failed in the run),
    applicable (N,) bool where the span hypotheses held."""
    s = settings or CertificateSettings()
    t_rel = np.asarray(per_sample["t_rel"], dtype=float)
    hyp = span_hypotheses(per_sample)
    applicable = np.logical_and.reduce(list(hyp.values())) if len(t_rel) else np.zeros(0, bool)
    ratio = conclusion_ratio(t_rel, per_sample["energy"], applicable, rate, s.energy_floor)[0] \
        if math.isfinite(rate) and rate > 0 else np.full(len(t_rel), np.nan)
    bad = ~applicable
    spans = []
    if bad.any():
        starts = np.flatnonzero(bad & ~np.r_[False, bad[:-1]])
        ends = np.flatnonzero(bad & ~np.r_[bad[1:], False])
        for a, b in zip(starts, ends, strict=True):
            names = [k for k, ok in hyp.items() if not ok[a:b + 1].all()]
            spans.append((float(t0 + t_rel[a]), float(t0 + t_rel[b]), ", ".join(names)))
    return {"t": t0 + t_rel, "ratio": ratio, "applicable": applicable, "failed_spans": spans}


def certificate_events(summary: dict) -> list[tuple[float, str]]:
    """The events of a flight for the recording's timeline, from its summary: (time s,
    label) for the first failure of each hypothesis, the first violation of the conclusion
    and the crash (or another early end), by time."""
    block = summary.get("certificate") or {}
    events = []
    labels = {"H_U": "first input saturation", "H_RRE": "first RRE condition failure",
              "H_EEB": "first EEB violation", "H_geo": "first geodesic failure",
              "H_X": "first exit from X"}
    for name, h in (block.get("hypotheses") or {}).items():
        if isinstance(h, dict) and h.get("first_failure_s") is not None:
            events.append((float(h["first_failure_s"]), labels.get(name, name)))
    c = block.get("conclusion") or {}
    if c.get("first_violation_s") is not None:
        events.append((float(c["first_violation_s"]), "certificate broken (ratio "
                       f"{float(c.get('first_violation_ratio') or 0.0):.3g})"))
    crash = summary.get("crash")
    if isinstance(crash, dict) and crash.get("time_s") is not None:
        events.append((float(crash["time_s"]), f"crash into {crash.get('obstacle')} at "
                       f"{float(crash.get('impact_speed_m_s') or 0.0):.3g} m/s"))
    elif summary.get("status") not in (None, "ok") and summary.get("end_time_s") is not None:
        events.append((float(summary["end_time_s"]), f"{summary['status']}: "
                       f"{summary.get('reason') or ''}"))
    return sorted(events)


__all__ = ["DEFAULT_FLOOR_M", "DEFAULT_TOLERANCE", "HOVER_ENERGY_PER_M2",
           "MIN_APPLICABLE_FRACTION", "SPAN_HYPOTHESES", "CertificateSettings",
           "StaticHypotheses", "certificate", "certificate_events", "certificate_trace",
           "conclusion_ratio", "rollout_per_sample", "span_hypotheses", "static_hypotheses"]
