"""Theorem 1 as an implication, checked at every control sample (summary.json
``certificate``, docs/run-contract.md, *The certificate block*). Telemetry: never a reason
to stop a flight.

Theorem 1 says: if the input stays in U, the law's robust Riemann energy (RRE) condition
holds for it, the disturbance estimate is within its bound where the input acts, the
geodesic is the minimizer and the reference is a trajectory of the model, then
dE/dt <= -2 lambda E, so E(t) <= E(s) exp(-2 lambda (t - s)) for any earlier s. The block
reports the theorem's parts apart:

* **static hypotheses** of the settings (:func:`static_hypotheses`): the input delay and the
  motor lag the controller models, compared with the plant's in whole control steps (a
  model error in either direction fails), a matched disturbance, no plant mismatch, no
  measurement noise. One failed: the theorem says nothing about the flight, ``held`` is
  null with the reason.
* **span hypotheses**, per control sample (:data:`SPAN_HYPOTHESES`): ``H_U`` the applied
  input in U (neither the controller's clip nor the motor guard's), ``H_RRE`` the RRE
  condition held for the law's input, ``H_EEB`` ||d_check - d_true|| <= the bound the law
  used, with d_true where the input acts (a predictor's input acts the assumed delay
  later), ``H_geo`` the geodesic converged, ``H_ref`` the reference's unmatched defect
  within the threshold that the floor covers
  (:mod:`decm_mj.simulation.certificate_diagnostics`), ``H_matched`` no unmatched force
  acts where the input acts (a field that says when its body force acts, such as a push:
  the samples where it acts are not checked, the rest are), ``H_primary`` the certified
  law's input acts (a runtime-assurance supervisor marks the samples its recovery
  controller flew: ``not_checked``). ``H_X`` (the state in X) is reported, not deciding.
* **conclusion**, on every maximal span of consecutive samples where the span hypotheses
  hold: E(t) <= (1 + tol) m(t) + E_f, m(t) = min over the span's earlier samples s of
  E(s) exp(-2 lambda (t - s)); ratio(t) = E(t) / ((1 + tol) m(t) + E_f) holds at <= 1.
  With a predictor the energy checked is the true state's against the reference at the
  same time, and the hypotheses of the sample whose input acts at t decide it.
* **diagnostics** explain each violation episode, or flag it ``unexplained``.

``held``: true (static hypotheses held and the conclusion held on every checked span),
false (static hypotheses held and the conclusion was violated), null (a static hypothesis
failed, no contraction rate or energy, or too little could be checked); ``reason`` is one
sentence, ``reason_code`` one of :data:`REASON_CODES`.

Pure functions of per-sample arrays (``RunStatistics.per_sample()`` or a rollout's logged
arrays); times in the block are simulation times (s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decm_mj.params import HOVER_ENERGY_PER_M2, STATE_NAMES, STATE_SET, Box
from decm_mj.simulation.certificate_diagnostics import (
    DIAGNOSTIC_WORDS,
    DiagnosticThresholds,
    attribute_episodes,
    flight_diagnostics,
    sampled_data_excess,
)
from decm_mj.simulation.certificate_static import StaticHypotheses, static_hypotheses

#: Tolerance on the conclusion: it holds at a sample while E <= (1 + tol) m + E_f.
DEFAULT_TOLERANCE = 0.05
#: The floor of the conclusion, as a position offset at hover (m): the testbed's
#: resolution (docs/findings.md, *The certificate's floor*).
DEFAULT_FLOOR_M = 1e-3
#: ``held`` is null when the span hypotheses held on less than this share of the samples.
MIN_APPLICABLE_FRACTION = 0.5
#: H_X also reports the share of the samples from this time after t0 on (s): the start
#: offsets of the tasks carry the state out of X on purpose in the first seconds.
DEFAULT_X_AFTER_S = 2.0
#: The estimator period the sampled-data diagnostic uses when the flight has none (s).
DEFAULT_DIAGNOSTIC_PERIOD_S = 0.002
#: At most this many episodes of violations are listed in the block; violating samples
#: less than EPISODE_GAP_S (s) apart are one episode.
MAX_EPISODES = 20
EPISODE_GAP_S = 0.05
#: The span hypotheses (those that cut the check), in order.
SPAN_HYPOTHESES = ("H_U", "H_RRE", "H_EEB", "H_geo", "H_ref", "H_matched", "H_primary")
#: What ``reason_code`` can be (docs/run-contract.md lists their meaning).
REASON_CODES = ("held", "conclusion_violated", "unexplained", "unmodelled_delay",
                "delay_model_error", "unmodelled_motor_lag", "motor_lag_model_error",
                "unmatched_disturbance", "plant_mismatch", "measurement_noise", "no_rate",
                "too_little_checked", "ended_early")


def _finite_nonnegative(name: str, v) -> None:
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and v >= 0):
        raise ValueError(f"certificate {name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class CertificateSettings:
    """tolerance: allowed excess over the decayed bound, E <= (1 + tol) m + E_f (>= 0);
    floor_m: the floor as a position offset at hover (m, >= 0); energy_per_m2: E per m^2 of
    such an offset; min_applicable_fraction: below this share of samples with the span
    hypotheses, ``held`` is null (in [0, 1]); x_after_s: H_X's second share starts this
    long after t0 (s); state_set: X."""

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


# ----------------------------------------------------------------------- span hypotheses

def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def _hypothesis(t: np.ndarray, ok: np.ndarray) -> dict:
    return {"share": float(ok.mean()) if ok.size else None,
            "first_failure_s": _first(t, ~ok)}


def _column(per_sample: dict, name: str, n: int, default, dtype=float) -> np.ndarray:
    value = per_sample.get(name)
    if value is None:
        return np.full(n, default, dtype=dtype)
    return np.asarray(value, dtype=dtype)


def estimation_errors(per_sample: dict, delay_samples: int = 0) -> np.ndarray:
    """(N,) ||d_check_k - d_true_{k+D}|| (N): the estimate the law used at sample k against
    the disturbance where its input acts, D samples later (nan where that sample is beyond
    the flight, or where the law reports no estimate). Without per-sample d_check / d_true
    arrays, the precomputed ``estimation_error`` (D must be 0)."""
    d_check, d_true = per_sample.get("d_check"), per_sample.get("d_true")
    if d_check is None or d_true is None:
        if delay_samples:
            raise ValueError("a delayed H_EEB needs the per-sample d_check and d_true")
        return np.asarray(per_sample["estimation_error"], dtype=float)
    d_check = np.asarray(d_check, dtype=float).reshape(-1, 2)
    d_true = np.asarray(d_true, dtype=float).reshape(-1, 2)
    n = len(d_check)
    err = np.full(n, np.nan)
    if n > delay_samples:
        diff = d_check[: n - delay_samples] - d_true[delay_samples:]
        err[: n - delay_samples] = np.hypot(diff[:, 0], diff[:, 1])
    return err


def _ahead(mask: np.ndarray, delay_samples: int) -> np.ndarray:
    """mask_{k+D} at sample k (false beyond the flight)."""
    if not delay_samples:
        return mask
    out = np.zeros_like(mask)
    out[: max(len(mask) - delay_samples, 0)] = mask[delay_samples:]
    return out


def span_hypotheses(per_sample: dict, thresholds: DiagnosticThresholds | None = None,
                    delay_samples: int = 0) -> dict[str, np.ndarray]:
    """The span hypotheses (N,) bool per sample, of the law's input at sample k:
    H_U (neither the controller's clip, ``saturated``, nor the guard's, ``guard_clipped``),
    H_RRE, H_EEB (||d_check - d_true|| <= eeb with d_true where the input acts; holds where
    the law used no bound: eeb nan), H_geo, H_ref (reference_defect <= the threshold; holds
    where the controller reports no defect, and then ``held`` cannot be true, see
    :func:`certificate`), H_matched (no unmatched force acts in the control period where
    the input acts: ``unmatched_acting`` at sample k + D), H_primary (the certified law
    computed the input: not ``not_checked``)."""
    n = len(np.asarray(per_sample["t_rel"]))
    sat = _column(per_sample, "saturated", n, False, bool)
    guard = _column(per_sample, "guard_clipped", n, False, bool)
    err = estimation_errors(per_sample, delay_samples)
    eeb = np.asarray(per_sample["eeb"], dtype=float)
    with np.errstate(invalid="ignore"):
        eeb_ok = np.where(np.isnan(eeb), True, err <= eeb)
    defect = _column(per_sample, "reference_defect", n, np.nan)
    thr = thresholds.reference if thresholds is not None else math.nan
    with np.errstate(invalid="ignore"):
        ref_ok = ~(defect > thr) if math.isfinite(thr) else np.ones(n, bool)
    unmatched = _ahead(_column(per_sample, "unmatched_acting", n, False, bool), delay_samples)
    flown_by_other = _column(per_sample, "not_checked", n, False, bool)
    return {"H_U": ~(sat | guard), "H_RRE": np.asarray(per_sample["rre_ok"], dtype=bool),
            "H_EEB": eeb_ok, "H_geo": np.asarray(per_sample["geodesic_ok"], dtype=bool),
            "H_ref": ref_ok, "H_matched": ~unmatched, "H_primary": ~flown_by_other}


def _acting(ok: np.ndarray, delay_samples: int) -> np.ndarray:
    """The hypothesis of the input acting at each sample: sample j's is sample j - D's
    (false for the first D samples, which the hover input flies before any command)."""
    if not delay_samples:
        return ok
    out = np.zeros_like(ok)
    out[delay_samples:] = ok[: len(ok) - delay_samples]
    return out


# ---------------------------------------------------------------------------- conclusion

def conclusion_ratio(t_rel: np.ndarray, energy: np.ndarray, applicable: np.ndarray,
                     rate: float, energy_floor: float, tolerance: float = DEFAULT_TOLERANCE,
                     with_argmin: bool = False):
    """(ratio (N,), span id (N,)) and, with ``with_argmin``, the argmin s (N,) of m: on each
    maximal run of applicable samples with a finite energy,
    ratio_k = E_k / ((1 + tol) m_k + E_f), m_k = min over earlier samples s of the run of
    E_s exp(-2 rate (t_k - t_s)); nan at the first sample of a run and outside runs; span id
    and argmin -1 there."""
    e = np.asarray(energy, dtype=float)
    t = np.asarray(t_rel, dtype=float)
    use = np.asarray(applicable, dtype=bool) & np.isfinite(e)
    ratio = np.full(e.shape, np.nan)
    span = np.full(e.shape, -1, dtype=int)
    argmin = np.full(e.shape, -1, dtype=int)
    grow = 1.0 + tolerance
    starts = np.flatnonzero(use & ~np.r_[False, use[:-1]])
    ends = np.flatnonzero(use & ~np.r_[use[1:], False]) + 1
    for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
        span[a:b] = j
        if 2.0 * rate * (t[b - 1] - t[a]) > 600.0:  # exp would overflow: the recursion
            m, s = math.inf, a
            for k in range(a + 1, b):
                decay = math.exp(-2.0 * rate * (t[k] - t[k - 1]))
                if e[k - 1] < m:  # the earliest sample attaining the minimum
                    m, s = e[k - 1], k - 1
                m *= decay
                ratio[k] = e[k] / (grow * m + energy_floor)
                argmin[k] = s
            continue
        # m_k = exp(-2 rate t_k) min_{s < k} E_s exp(2 rate t_s), relative to t_a
        g = e[a:b] * np.exp(2.0 * rate * (t[a:b] - t[a]))
        running = np.minimum.accumulate(g)
        m = running[:-1] * np.exp(-2.0 * rate * (t[a + 1:b] - t[a]))
        ratio[a + 1:b] = e[a + 1:b] / (grow * m + energy_floor)
        if with_argmin:  # the earliest sample attaining the running minimum
            idx = np.arange(b - a)
            new_min = np.r_[True, g[1:] < running[:-1]]
            best = np.maximum.accumulate(np.where(new_min, idx, 0))
            argmin[a + 1:b] = a + best[:-1]
    return (ratio, span, argmin) if with_argmin else (ratio, span)


def _episodes(t: np.ndarray, over: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample index of each episode: violating samples less than
    EPISODE_GAP_S apart belong to one episode."""
    idx = np.flatnonzero(over)
    if not idx.size:
        return []
    cut = np.flatnonzero(np.diff(t[idx]) > EPISODE_GAP_S) + 1
    return [(int(g[0]), int(g[-1])) for g in np.split(idx, cut)]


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


# ------------------------------------------------------------------------------ the block

@dataclass(frozen=True)
class _Checked:
    """What the conclusion's check found (internal)."""

    ratio: np.ndarray
    span: np.ndarray
    argmin: np.ndarray
    over: np.ndarray
    applicable: np.ndarray


def _diagnostic_series(per_sample: dict, energy: np.ndarray, applicable: np.ndarray,
                       rate: float, control_dt: float, period_s: float,
                       s: CertificateSettings) -> dict[str, np.ndarray | None]:
    n = len(energy)
    period = max(1, round(period_s / control_dt)) if control_dt > 0 else 1
    sampled = (sampled_data_excess(energy, applicable, rate, period, control_dt,
                                   s.energy_floor) if math.isfinite(rate) and rate > 0
               else None)
    out: dict[str, np.ndarray | None] = {"sampled_data": sampled}
    for key, name in (("end_of_hold", "end_of_hold_excess"),
                      ("reference", "reference_defect"),
                      ("prediction", "prediction_error")):
        v = per_sample.get(name)
        out[key] = None if v is None else np.asarray(v, dtype=float).reshape(n)
    return out


def certificate(per_sample: dict, t0: float, control_dt: float, rate: float,
                settings: CertificateSettings | None = None,
                static: StaticHypotheses | None = None, *, delay_samples: int = 0,
                estimator_dt: float | None = None, plan_conditions: dict | None = None
                ) -> dict:
    """The certificate block of one flight.

    per_sample: arrays of N control samples (``RunStatistics.per_sample()``): t_rel (s since
    t0), energy (the law's), saturated, rre_ok, geodesic_ok (bool), eeb (N, nan: none), x
    (N, 6), and either estimation_error (N,) or d_check, d_true (N, 2); optional:
    guard_clipped (N,) bool, reference_defect (N,) (the M-weighted unmatched defect of the
    law's reference; without it H_ref is not evaluated and ``held`` cannot be true),
    end_of_hold_excess (N,), prediction_error (N,), energy_true (N,) (a predictor's: the
    true state's energy against the present reference, which the conclusion then checks),
    unmatched_acting (N,) bool (an unmatched force acts in the control period from the
    sample: H_matched), not_checked (N,) bool (the samples whose input another controller
    than the certified law computed, e.g. a supervisor's recovery: H_primary).
    rate: lambda (1/s; nan: none). delay_samples: the predictor's D control periods (the
    hypotheses of sample k decide the energy at k + D). estimator_dt: T_s of the
    sampled-data diagnostic (s). plan_conditions: the plan-level sufficient conditions
    (reported, not deciding).
    Fields: held, reason, reason_code, applicable_fraction, static_hypotheses, hypotheses
    {H_U, H_RRE, H_EEB, H_geo, H_ref, H_matched, H_primary, H_X}, conclusion, diagnostics,
    plan_conditions
    (docs/run-contract.md, *The certificate block*).
    """
    s = settings or CertificateSettings()
    static = static or StaticHypotheses(control_dt=control_dt)
    t_rel = np.asarray(per_sample["t_rel"], dtype=float).reshape(-1)
    n = len(t_rel)
    law_energy = np.asarray(per_sample["energy"], dtype=float).reshape(-1)
    true_energy = per_sample.get("energy_true")
    energy = law_energy if true_energy is None else np.asarray(true_energy, float).reshape(-1)
    x = np.asarray(per_sample["x"], dtype=float).reshape(-1, len(STATE_NAMES))
    has_rate = math.isfinite(rate) and rate > 0 and bool(np.isfinite(energy).any())
    period_s = estimator_dt or DEFAULT_DIAGNOSTIC_PERIOD_S
    thresholds = DiagnosticThresholds.derive(rate if has_rate else math.nan, s.energy_floor,
                                             s.tolerance, period_s)
    hyp = span_hypotheses(per_sample, thresholds, delay_samples)
    for name, arr in (("energy", energy), ("x", x), *hyp.items()):
        if len(arr) != n:
            raise ValueError(f"certificate inputs disagree in length: t_rel {n}, {name} "
                             f"{len(arr)}")
    t = t0 + t_rel
    acting = {k: _acting(v, delay_samples) for k, v in hyp.items()}
    applicable = np.logical_and.reduce(list(acting.values())) if n else np.zeros(0, bool)
    hypotheses = {name: _hypothesis(t, ok) for name, ok in hyp.items()}
    ref_evaluated = per_sample.get("reference_defect") is not None
    hypotheses["H_ref"]["evaluated"] = ref_evaluated
    hypotheses["H_ref"]["threshold"] = (float(thresholds.reference)
                                        if math.isfinite(thresholds.reference) else None)
    guard = _column(per_sample, "guard_clipped", n, False, bool)
    sat = _column(per_sample, "saturated", n, False, bool)
    hypotheses["H_U"].update({"controller_clipped_samples": int(np.count_nonzero(sat)),
                              "guard_clipped_samples": int(np.count_nonzero(guard))})
    hypotheses["H_X"] = _x_block(t, t_rel, x, control_dt, s)
    if has_rate:
        ratio, span, argmin = conclusion_ratio(t_rel, energy, applicable, rate,
                                               s.energy_floor, s.tolerance, with_argmin=True)
    else:
        ratio, span, argmin = np.full(n, np.nan), np.full(n, -1), np.full(n, -1)
    checked = np.isfinite(ratio)
    over = checked & (ratio > 1.0)
    found = _Checked(ratio, span, argmin, over, applicable)
    diag = _diagnostic_series(per_sample, energy, applicable, rate, control_dt, period_s, s)
    episodes = _episodes(t, over)
    with np.errstate(divide="ignore", invalid="ignore"):
        violation = np.where(over, energy * (1.0 - 1.0 / ratio), 0.0)
    explained = attribute_episodes(episodes, argmin, violation, t, energy, diag, rate)
    # outside Theorem 1's hypotheses the conclusion is telemetry: its episodes are explained
    # by the failed static hypotheses (their reason codes) besides any diagnostic
    explained = [[*names, *static.failures()] for names in explained]
    conclusion = _conclusion_block(s, rate if has_rate else None, t, found, episodes,
                                   explained, energy is not law_energy)
    held, code, reason = _verdict(s, static, has_rate, found, hypotheses, conclusion,
                                  explained, episodes, ref_evaluated)
    return {"held": held, "reason_code": code, "reason": reason,
            "applicable_fraction": float(applicable.mean()) if n else 0.0,
            "min_applicable_fraction": float(s.min_applicable_fraction),
            "static_hypotheses": static.to_dict(), "hypotheses": hypotheses,
            "law_delay_samples": int(delay_samples),
            "conclusion": conclusion,
            "diagnostics": {"thresholds": thresholds.to_dict(),
                            **flight_diagnostics(diag, thresholds, applicable)},
            "plan_conditions": plan_conditions}


def _conclusion_block(s: CertificateSettings, rate: float | None, t: np.ndarray,
                      found: _Checked, episodes: list[tuple[int, int]],
                      explained: list[list[str]], true_energy: bool) -> dict:
    checked = np.isfinite(found.ratio)
    over = found.over
    first = int(np.flatnonzero(over)[0]) if over.any() else None
    listed = [{"start_s": float(t[a]), "end_s": float(t[b]),
               "ratio_max": float(np.max(found.ratio[a:b + 1][over[a:b + 1]])),
               "explained_by": names}
              for (a, b), names in list(zip(episodes, explained, strict=True))[:MAX_EPISODES]]
    return {
        "tolerance": float(s.tolerance),
        "floor_m": float(s.floor_m),
        "energy_floor": float(s.energy_floor),
        "rate": rate,
        "energy": "true_state" if true_energy else "law",
        "checked_samples": int(np.count_nonzero(checked)),
        "spans": int(found.span.max() + 1) if rate is not None and len(t) else 0,
        "ratio_max": float(np.max(found.ratio[checked])) if checked.any() else None,
        "within_bound_share": float(1.0 - np.count_nonzero(over) / checked.sum())
        if checked.any() else None,
        "first_violation_s": None if first is None else float(t[first]),
        "first_violation_ratio": None if first is None else float(found.ratio[first]),
        "violation_samples": int(np.count_nonzero(over)),
        "violation_episode_count": len(episodes),
        "unexplained_episodes": sum(1 for names in explained if not names),
        "violation_episodes": listed,
    }


def _share(v: float | None) -> str:
    return "n/a" if v is None else f"{100.0 * v:.3g} %"


def _x_note(hypotheses: dict) -> str:
    x = hypotheses["H_X"]
    if x["share"] is None or x["share"] >= 1.0:
        return ""
    return (f"; the state left X on {_share(1.0 - x['share'])} of the samples (reported, "
            "not deciding)")


def _verdict(s: CertificateSettings, static: StaticHypotheses, has_rate: bool,
             found: _Checked, hypotheses: dict, conclusion: dict, explained: list[list[str]],
             episodes: list[tuple[int, int]], ref_evaluated: bool
             ) -> tuple[bool | None, str, str]:
    """(held, reason_code, reason) from what was checked, in the order the block documents:
    no rate, a failed static hypothesis, too little checked, then the conclusion."""
    if not has_rate:
        return None, "no_rate", ("not applicable: the controller reports no contraction rate "
                                 "and Riemann energy")
    failed = static.failures()
    if failed:
        words = "; ".join(static.describe(c) for c in failed)
        return None, failed[0], f"not applicable: the flight is outside Theorem 1's " \
                                f"hypotheses ({words})"
    applicable = float(found.applicable.mean()) if found.applicable.size else 0.0
    if applicable < s.min_applicable_fraction or not np.isfinite(found.ratio).any():
        worst = min(SPAN_HYPOTHESES, key=lambda k: hypotheses[k]["share"]
                    if hypotheses[k]["share"] is not None else 1.0)
        return None, "too_little_checked", (
            f"not applicable: the span hypotheses held on {_share(applicable)} of the samples "
            f"(fewest: {worst} on {_share(hypotheses[worst]['share'])}), below the "
            f"{_share(s.min_applicable_fraction)} needed")
    if not ref_evaluated:
        return None, "too_little_checked", (
            "not applicable: the controller reports no defect of its reference, so H_ref "
            "(the reference is a trajectory of the model) was not checked")
    if not found.over.any():
        return True, "held", (
            f"held: E stayed within (1 + {s.tolerance:g}) of its certified decay plus the "
            f"{s.floor_m * 1e3:.3g} mm floor on all {conclusion['checked_samples']} checked "
            f"samples (span hypotheses on {_share(applicable)}){_x_note(hypotheses)}")
    n_ep = len(episodes)
    unexplained = sum(1 for names in explained if not names)
    head = (f"violated: E rose above its certified decay in {n_ep} episode"
            f"{'s' if n_ep != 1 else ''} from {conclusion['first_violation_s']:.4g} s "
            f"(largest ratio {conclusion['ratio_max']:.4g})")
    if unexplained:
        return False, "unexplained", (
            f"{head}; {unexplained} of them explained by no diagnostic (a bug or a missing "
            "hypothesis: to be investigated)")
    counts: dict[str, int] = {}
    for names in explained:
        for name in names:
            counts[name] = counts.get(name, 0) + 1
    causes = ", ".join(f"{DIAGNOSTIC_WORDS[k]} in {v} of {n_ep}" for k, v in counts.items())
    return False, "conclusion_violated", f"{head}; explained by {causes}"


def ended_early(block: dict, status: str, end_time_s: float) -> dict:
    """The block of a flight that ended before its horizon (``status`` not ``ok``: a crash,
    a controller failure, an exception): a ``held`` true becomes null with reason code
    ``ended_early``. The theorem speaks of a whole flight, and the samples flown before
    the end say nothing about the contact or the failure that ended it; the reason keeps
    what those samples showed. A violation found before the end stays false, a null stays
    null. end_time_s: simulation time of the end (s). Returns the block, changed in
    place."""
    if status == "ok" or block.get("held") is not True:
        return block
    block["held"] = None
    block["reason_code"] = "ended_early"
    block["reason"] = (f"not applicable: the flight ended {status} at t = {end_time_s:.5g} s, "
                       f"before its horizon; before that, {block.get('reason', '')}")
    return block


# --------------------------------------------------------------------- rollouts, traces

def rollout_per_sample(rollout, t0: float | None = None) -> dict[str, np.ndarray]:
    """The per-sample arrays of :func:`certificate` from a rollout's logged arrays (at the
    log samples; at every control sample with ``--log-dt`` equal to the control step).
    The rollout's last row (the final state after an early end) carries no energy."""
    t = np.asarray(rollout.t, dtype=float)
    t0 = float(t[0]) if t0 is None and len(t) else float(t0 or 0.0)
    out = {"t_rel": t - t0, "energy": np.asarray(rollout.energy, dtype=float),
           "saturated": np.asarray(rollout.saturated, dtype=bool),
           "rre_ok": np.asarray(rollout.rre_satisfied, dtype=bool),
           "geodesic_ok": np.asarray(rollout.geodesic_converged, dtype=bool),
           "d_check": np.asarray(rollout.d_est, dtype=float),
           "d_true": np.asarray(rollout.d_true, dtype=float),
           "eeb": np.asarray(rollout.eeb, dtype=float),
           "x": np.asarray(rollout.x, dtype=float)}
    for name in ("guard_clipped", "reference_defect"):
        value = getattr(rollout, name, None)
        if value is not None:
            out[name] = np.asarray(value)
    return out


def certificate_trace(per_sample: dict, t0: float, rate: float,
                      settings: CertificateSettings | None = None,
                      delay_samples: int = 0) -> dict:
    """For the recording: t (N,) simulation times, ratio (N,) the conclusion's ratio (nan
    where not checked), failed_spans [(start s, end s, "H_U, H_EEB"), ...] the runs of
    samples where a span hypothesis failed (names of those that failed in the run),
    applicable (N,) bool where the span hypotheses held."""
    s = settings or CertificateSettings()
    t_rel = np.asarray(per_sample["t_rel"], dtype=float)
    ok_rate = math.isfinite(rate) and rate > 0
    thresholds = DiagnosticThresholds.derive(rate if ok_rate else math.nan, s.energy_floor,
                                             s.tolerance, DEFAULT_DIAGNOSTIC_PERIOD_S)
    hyp = {k: _acting(v, delay_samples)
           for k, v in span_hypotheses(per_sample, thresholds, delay_samples).items()}
    applicable = np.logical_and.reduce(list(hyp.values())) if len(t_rel) else np.zeros(0, bool)
    energy = per_sample.get("energy_true", per_sample["energy"])
    ratio = conclusion_ratio(t_rel, energy, applicable, rate, s.energy_floor,
                             s.tolerance)[0] if ok_rate else np.full(len(t_rel), np.nan)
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
    label) for the first failure of each hypothesis, the first violation of the conclusion,
    a runtime-assurance supervisor's switches and the crash (or another early end), by
    time."""
    block = summary.get("certificate") or {}
    events = []
    labels = {"H_U": "first input saturation", "H_RRE": "first RRE condition failure",
              "H_EEB": "first EEB violation", "H_geo": "first geodesic failure",
              "H_ref": "first reference defect above the floor's threshold",
              "H_matched": "an unmatched force acts (not checked while it acts)",
              "H_primary": "first sample flown by the recovery controller (not checked)",
              "H_X": "first exit from X"}
    for name, h in (block.get("hypotheses") or {}).items():
        if isinstance(h, dict) and h.get("first_failure_s") is not None:
            events.append((float(h["first_failure_s"]), labels.get(name, name)))
    c = block.get("conclusion") or {}
    if c.get("first_violation_s") is not None:
        events.append((float(c["first_violation_s"]), "certificate broken (ratio "
                       f"{float(c.get('first_violation_ratio') or 0.0):.6g})"))
    from decm_mj.controllers.supervisor import switch_events  # numba: not at import

    events.extend(switch_events(summary))  # a supervisor's switches
    crash = summary.get("crash")
    if isinstance(crash, dict) and crash.get("time_s") is not None:
        events.append((float(crash["time_s"]), f"crash into {crash.get('obstacle')} at "
                       f"{float(crash.get('impact_speed_m_s') or 0.0):.3g} m/s"))
    elif summary.get("status") not in (None, "ok") and summary.get("end_time_s") is not None:
        events.append((float(summary["end_time_s"]), f"{summary['status']}: "
                       f"{summary.get('reason') or ''}"))
    return sorted(events)


__all__ = ["DEFAULT_FLOOR_M", "DEFAULT_TOLERANCE", "HOVER_ENERGY_PER_M2",
           "MIN_APPLICABLE_FRACTION", "REASON_CODES", "SPAN_HYPOTHESES",
           "CertificateSettings", "StaticHypotheses", "certificate", "certificate_events",
           "certificate_trace", "conclusion_ratio", "ended_early", "estimation_errors",
           "rollout_per_sample",
           "span_hypotheses", "static_hypotheses"]
