"""What explains a violation of the certificate's conclusion: per-sample diagnostics, their
thresholds (derived from the floor, the tolerance and the rate, never fitted to flights)
and the attribution of each violation episode (docs/run-contract.md, *The certificate
block*).

The conclusion (:mod:`decm_mj.simulation.certificate`) checks, on a span where Theorem 1's
hypotheses hold, E(t) <= (1 + tol) m(t) + E_f with m(t) = min_s E(s) exp(-2 lambda (t - s)).
A residual that the continuous-time theorem does not see raises E above its certified
decay; each diagnostic measures one such residual, and its threshold is the largest size
that residual can have everywhere without carrying E past the bound on its own (so a
diagnostic below its threshold cannot explain a violation):

* ``end_of_hold``: the RRE condition at the *end* of each hold interval, for the input held
  since the sample (the law's input, the next state and the next reference):
  excess e = max(0, phi0 + phi1^T (u_held - u*)) (energy units per second: half of dE/dt
  beyond -2 lambda E). An excess e gives dE/dt <= -2 lambda E + 2 e, so
  E(t) <= E(s) exp(-2 lambda (t - s)) + (e / lambda)(1 - exp(-2 lambda (t - s))): the
  bound holds for every s while e <= lambda E_f. (No threshold proportional to E is
  safe: an excess c E compounds, E then decays at 2 lambda - 2 c and leaves any
  (1 + tol) band.)
* ``sampled_data``: over one estimator period T_s, the excess of the energy over its
  certified decay, Delta = E(t + T_s) - E(t) exp(-2 lambda T_s), in units of E_f. An excess
  Delta every period adds up to Delta / (1 - exp(-2 lambda T_s)): the bound holds while
  Delta <= (1 - exp(-2 lambda T_s)) E_f. It is read from the energy itself, so every
  violation shows it: it is reported per flight (it separates the laws) and never used to
  explain an episode.
* ``reference``: the unmatched defect of the reference in use, r = (I - B B^+) (xdot* -
  F(x*, u*)), weighted by M(x*): delta = sqrt(r^T M(x*) r). B is a Killing field of the
  metric (the strong CCM condition), so gamma_s(0)^T M(x*) B = phi1^T and the input
  compensates the matched part of the defect; no input compensates the unmatched part where
  phi1 vanishes (the law then asks for unbounded corrections), and it adds up to
  2 sqrt(E) delta to dE/dt (Cauchy-Schwarz in M(x*), gamma_s(0)^T M(x*) gamma_s(0) = E).
  Then sqrt(E) obeys dy/dt <= -lambda y + delta and
  E(t) <= m + 2 sqrt(m) delta / lambda + (delta / lambda)^2, which stays below
  (1 + tol) m + E_f for every m while delta <= lambda sqrt(tol E_f / (1 + tol)). This
  threshold, the same at every energy (a property of the reference), is also the span
  hypothesis H_ref.
* ``prediction`` (predictor feedback): the M-norm of the difference between the predicted
  state and the true state when the input acts (the Riemann distance to first order). The
  law certifies the predicted state's energy, whose square root decays to sqrt(m); an
  offset a moves the true state's by up to a, and (sqrt(m) + a)^2 <= (1 + tol) m + E_f for
  every m while a <= sqrt(tol E_f / (1 + tol)) (the reference's bound without the rate).

Each diagnostic is reported per flight by its largest value, its largest value in units of
its threshold (``max_over_threshold``) and the share of samples above the threshold.

Attribution. An episode is a run of violating samples less than ``EPISODE_GAP_S`` apart.
At a violating sample t the energy exceeds its bound by v(t) = E(t) - (1 + tol) m(t) - E_f,
and m(t) is attained at s*(t): over (s*, t] the energy decayed slower than certified, so
the cause lies there. A diagnostic of :data:`EXPLAINING` explains the episode when, at one
of its samples, the diagnostic's own contribution to E(t) over (s*, t] reaches v(t):

* end_of_hold: the sum over samples k in (s*, t] of e_k dt exp(-2 lambda (t - t_k)) (the
  end-of-hold excess e_k, reached at the end of a hold interval from <= 0 at its start,
  contributes 2 e_k dt / 2 to E);
* reference: the sum of 2 sqrt(E_k) delta_k dt exp(-2 lambda (t - t_k));
* prediction: 2 sqrt(E(t)) a(t) + a(t)^2 (the offset at t).

An episode none explains is ``unexplained``: a bug or a missing hypothesis, to be
investigated, never tuned away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The diagnostics, in the order the block lists them.
DIAGNOSTICS = ("end_of_hold", "sampled_data", "reference", "prediction")
#: Those that can explain an episode (independent of the energy the conclusion checks).
EXPLAINING = ("end_of_hold", "reference", "prediction")
#: What each diagnostic names in a reason.
DIAGNOSTIC_WORDS = {
    "end_of_hold": "the RRE condition failing at the end of the hold interval (the input "
                   "held between samples: chatter)",
    "sampled_data": "the energy rising over an estimator period (sampled-data excess)",
    "reference": "the reference's unmatched defect (not a trajectory of the model)",
    "prediction": "the predictor's error",
}


@dataclass(frozen=True)
class DiagnosticThresholds:
    """The constants of the diagnostics' thresholds (module docstring): rate lambda (1/s; nan
    without one), energy_floor E_f, tolerance tol, estimator_dt T_s (s)."""

    rate: float
    energy_floor: float
    tolerance: float
    estimator_dt: float

    @classmethod
    def derive(cls, rate: float, energy_floor: float, tolerance: float,
               estimator_dt: float) -> DiagnosticThresholds:
        """From lambda (1/s), E_f, tol and T_s (s); every threshold is nan without a rate."""
        ok = math.isfinite(rate) and rate > 0
        return cls(rate if ok else math.nan, energy_floor, tolerance, estimator_dt)

    @property
    def reference(self) -> float:
        """H_ref's threshold on the weighted unmatched defect, lambda sqrt(tol E_f / (1 +
        tol)) (sqrt(energy) / s)."""
        return self.rate * math.sqrt(self.tolerance * self.energy_floor / (1 + self.tolerance))

    def threshold(self, name: str) -> float:
        """The threshold of diagnostic ``name`` (units of the diagnostic; nan without a
        rate)."""
        tol, floor = self.tolerance, self.energy_floor
        if name == "end_of_hold":
            return self.rate * floor
        if name == "sampled_data":  # in units of E_f
            return 1.0 - math.exp(-2.0 * self.rate * self.estimator_dt)
        if name == "reference":
            return self.reference
        if name == "prediction":
            return math.sqrt(tol * floor / (1.0 + tol)) if math.isfinite(self.rate) \
                else math.nan
        raise ValueError(f"unknown diagnostic {name!r}; valid: {', '.join(DIAGNOSTICS)}")

    def to_dict(self) -> dict:
        """Each threshold, for the summary."""
        return {name: _json(self.threshold(name)) for name in DIAGNOSTICS}


def _json(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def sampled_data_excess(energy: np.ndarray, applicable: np.ndarray, rate: float,
                        period_samples: int, control_dt: float, energy_floor: float
                        ) -> np.ndarray:
    """(N,) [E_{k+n} - E_k exp(-2 lambda n dt)] / E_f for k where samples k..k+n all satisfy
    the span hypotheses (nan elsewhere and at the last n samples); n = period_samples."""
    e = np.asarray(energy, dtype=float)
    n = int(period_samples)
    out = np.full(e.shape, np.nan)
    if n < 1 or e.size <= n or not energy_floor > 0:
        return out
    ok = np.asarray(applicable, dtype=bool) & np.isfinite(e)
    # all of k..k+n applicable: a running count of failures
    bad = np.concatenate([[0], np.cumsum(~ok)])
    window_ok = (bad[n + 1:] - bad[:-n - 1]) == 0
    decay = math.exp(-2.0 * rate * n * control_dt)
    excess = (e[n:] - e[:-n] * decay) / energy_floor
    out[:-n] = np.where(window_ok, excess, np.nan)
    return out


def _nanmax(a: np.ndarray | None) -> float | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    finite = a[np.isfinite(a)]
    return float(finite.max()) if finite.size else None


def flight_diagnostics(diag: dict[str, np.ndarray | None], thresholds: DiagnosticThresholds,
                       applicable: np.ndarray) -> dict:
    """The per-flight diagnostics block: for each diagnostic with data, its largest value,
    its largest value in units of its threshold, and the share of its samples above the
    threshold; for end_of_hold also the share of the samples (where
    the span hypotheses held) on which the held input satisfied the RRE condition at the
    end of the hold."""
    out = {}
    for name in DIAGNOSTICS:
        a = diag.get(name)
        if a is None or not np.isfinite(np.asarray(a, dtype=float)).any():
            out[name] = None
            continue
        a = np.asarray(a, dtype=float)
        thr = thresholds.threshold(name)
        finite = np.isfinite(a)
        largest = _nanmax(a)
        ok = math.isfinite(thr) and thr > 0
        entry = {"max": largest, "max_over_threshold": largest / thr if ok else None,
                 "above_threshold_share": float(np.mean(a[finite] > thr)) if ok else None}
        if name == "end_of_hold":
            use = np.isfinite(a) & np.asarray(applicable, dtype=bool)
            entry["held_share"] = float(np.mean(a[use] <= 0.0)) if use.any() else None
        out[name] = entry
    return out


def _accumulated(c: np.ndarray, t: np.ndarray, rate: float, lo: int, ks: np.ndarray,
                 starts: np.ndarray) -> np.ndarray:
    """A_k = sum over j in (starts_k, k] of c_j exp(-2 rate (t_k - t_j)) for the samples ks
    (starts >= lo), by prefix sums relative to t_lo; where the window is too long for the
    exponentials, inf wherever c is positive in it (any excess then counts)."""
    hi = int(ks.max())
    if 2.0 * rate * (t[hi] - t[lo]) > 600.0:
        positive = np.concatenate([[0], np.cumsum(np.nan_to_num(c[lo:hi + 1]) > 0)])
        return np.where(positive[ks - lo + 1] > positive[starts - lo + 1], np.inf, 0.0)
    w = np.exp(2.0 * rate * (t[lo:hi + 1] - t[lo]))
    q = np.cumsum(np.nan_to_num(c[lo:hi + 1]) * w)
    return (q[ks - lo] - q[starts - lo]) / w[ks - lo]


def attribute_episodes(episodes: list[tuple[int, int]], argmin: np.ndarray,
                       violation: np.ndarray, t: np.ndarray, energy: np.ndarray,
                       diag: dict[str, np.ndarray | None], rate: float
                       ) -> list[list[str]]:
    """For each episode (first, last sample index), the diagnostics of :data:`EXPLAINING`
    whose contribution reaches the violation v at one of its violating samples (module
    docstring); argmin: s* per sample (>= the span's first sample where v > 0); violation:
    v per sample (<= 0 or nan where the bound holds); t: times (s); energy: E per sample.
    An empty list where none does."""
    if not episodes:
        return []
    e = np.maximum(np.nan_to_num(np.asarray(energy, dtype=float)), 0.0)
    dt = np.diff(t, prepend=t[0])
    out = []
    for first, last in episodes:
        ks = first + np.flatnonzero(violation[first:last + 1] > 0)
        if not ks.size:
            out.append([])
            continue
        starts = argmin[ks]
        lo = int(starts.min())
        names = []
        for name in EXPLAINING:
            values = diag.get(name)
            if values is None:
                continue
            v = np.nan_to_num(np.asarray(values, dtype=float))
            if name == "prediction":
                reach = 2.0 * np.sqrt(e[ks]) * v[ks] + v[ks] * v[ks]
            else:
                c = v * dt if name == "end_of_hold" else 2.0 * np.sqrt(e) * v * dt
                reach = _accumulated(c, t, rate, lo, ks, starts)
            if np.any(reach >= violation[ks]):
                names.append(name)
        out.append(names)
    return out


__all__ = [
    "DIAGNOSTICS",
    "DIAGNOSTIC_WORDS",
    "EXPLAINING",
    "DiagnosticThresholds",
    "attribute_episodes",
    "flight_diagnostics",
    "sampled_data_excess",
]
