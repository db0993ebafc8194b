"""Run statistics accumulated at the control rate (summary.json, docs/run-contract.md).

:class:`RunStatistics` receives one call per control sample and turns the accumulated
values into the summary fields: cost_J, position errors
(``max_position_error_after_1s_m``: the maximum at t - t0 >= 1 s, null for a shorter
flight), energy statistics and
energy_bound_ratio_max, monitor counts (saturation, RRE, EEB, guard clipping, geodesic
failures), controller timing. Undefined values (e.g. energies of a controller without one)
are reported as None so the dict is valid JSON.
"""

from __future__ import annotations

import math
from array import array

import numpy as np

from decm_mj.params import STATE_DIM
from decm_mj.simulation.certificate import (
    CertificateSettings,
    StaticHypotheses,
    certificate,
    certificate_trace,
)

#: Relative floor of the energy bound: E(t) / (E(0) (exp(-2 lambda t) + ENERGY_FLOOR)).
ENERGY_FLOOR = 1e-4
#: Position errors before this time after t0 are excluded from
#: max_position_error_after_1s_m (s; the name states this value).
MAX_ERROR_AFTER_S = 1.0
#: The start transient excluded from max_position_error_after_4s_m (s): the tracking error
#: once the deliberate start offset has decayed (lambda = 1/s: E falls by e^-8 in 4 s).
SETTLED_AFTER_S = 4.0


def _json_float(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


class RunStatistics:
    """Accumulator for one run. The simulation loop appends one entry per control sample to
    the lists ``energy``, ``t_rel`` (s since t0), ``saturated_flags``, ``rre_ok``, ``geodesic_ok``,
    ``eeb``, ``guard_clipped``, ``states`` (the true states, 6 floats each, flat in one
    float array: no per-sample Python object for the garbage collector to traverse),
    ``disturbances`` (d_check, d_true: 4 floats each, flat) and ``command_us`` (the hot loop
    avoids method calls), and updates the sums in place; :meth:`add` and
    :meth:`add_applied` do the same for other users; :meth:`per_sample` returns the
    per-sample values as arrays. The monitor counts (``saturated_samples``,
    ``rre_violations``, ``geodesic_failures``, ``eeb_violations``),
    ``estimation_error`` (||d_check - d_true|| per sample) and ``first_eeb_violation_t``
    (s since t0 of the first sample with ||d_est - d|| > EEB, nan if none) are computed from
    the per-sample lists.
    ``has_eeb``: whether the controller reported an estimation error bound (an estimate
    and a finite EEB at some sample)."""

    def __init__(self, control_dt: float, rate: float, t0: float = 0.0,
                 certificate_settings: CertificateSettings | None = None,
                 static: StaticHypotheses | None = None) -> None:
        self.control_dt = control_dt
        self.rate = rate
        self.t0 = t0
        self.certificate_settings = certificate_settings or CertificateSettings()
        self.static = static or StaticHypotheses(control_dt=control_dt)
        #: the predictor's D control periods (the law's input at k acts at k + D)
        self.delay_samples = 0
        #: T_s of the certificate's sampled-data diagnostic (s; None: the default)
        self.estimator_dt: float | None = None
        #: the controller's per-sample certificate inputs (``certificate_samples``)
        self.extra_samples: dict = {}
        #: why the controller's ``certificate_samples`` failed (None: it did not)
        self.samples_error: str | None = None
        #: the certificate's per-sample trace (``certificate_trace``), once the block is made
        self.certificate_trace: dict | None = None
        #: whether the controller runs an estimator (the EEB monitor counts only then; the
        #: estimation error is recorded for every controller that reports the value it uses)
        self.estimates = True
        # per-sample accumulators: lists the loop appends a controller's values to (any
        # number-like: a plugin's numpy scalars too); the batched loop hands over typed
        # arrays (array("d"), flags array("b")) of the same values instead
        self.energy: list[float] = []
        self.t_rel: list[float] = []
        self.saturated_flags: list[bool] = []
        self.rre_ok: list[bool] = []
        self.geodesic_ok: list[bool] = []
        self.eeb: list[float] = []
        self.guard_clipped: list[bool] = []
        #: per sample d_check (2) then d_true (2), N, flat
        self.disturbances = array("d")
        self.states = array("d")
        self.command_us: list[float] = []
        self.cost_input = 0.0
        self.max_position_error = 0.0
        self.max_settled_error = 0.0  # max error at t - t0 >= SETTLED_AFTER_S
        self.final_position_error = math.nan
        self.guard_clipped_samples = 0
        self.contact_samples = 0

    @property
    def n(self) -> int:
        """Number of control samples recorded."""
        return len(self.energy)

    @property
    def saturated_samples(self) -> int:
        """Control samples whose command the controller clipped to U."""
        return int(sum(self.saturated_flags))

    @property
    def rre_violations(self) -> int:
        """Control samples whose command violated the (robust) Riemann energy condition."""
        return len(self.rre_ok) - int(sum(self.rre_ok))

    @property
    def geodesic_failures(self) -> int:
        """Control samples whose geodesic did not converge."""
        return len(self.geodesic_ok) - int(sum(self.geodesic_ok))

    def _disturbance_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(d_check (K, 2), d_true (K, 2)) N of the recorded samples (nan: no estimate)."""
        q = len(self.disturbances) // 4
        dist = np.frombuffer(self.disturbances, dtype=float)[: 4 * q].reshape(q, 4)
        return dist[:, :2], dist[:, 2:]

    @property
    def estimation_error(self) -> np.ndarray:
        """(K,) ||d_check - d_true|| N per sample (nan where the law reports no estimate)."""
        d_check, d_true = self._disturbance_pairs()
        return np.hypot(*(d_check - d_true).T)

    @property
    def has_eeb(self) -> bool:
        """Whether the controller estimates and reported an estimate with a finite EEB at
        some sample."""
        if not self.estimates:
            return False
        d_check = self._disturbance_pairs()[0]
        eeb = np.asarray(self.eeb[: len(d_check)], dtype=float)
        return bool(np.any(~np.isnan(d_check[:, 0]) & ~np.isnan(eeb)))

    def _eeb_violated(self) -> np.ndarray:
        """(K,) bool: ||d_est - d_true|| > EEB (false where either is nan, and everywhere for
        a controller without an estimator)."""
        error = self.estimation_error
        if not self.estimates:
            return np.zeros(error.shape, dtype=bool)
        return error > np.asarray(self.eeb[: len(error)], dtype=float)

    @property
    def eeb_violations(self) -> int:
        """Control samples with ||d_est - d_true|| > EEB."""
        return int(np.count_nonzero(self._eeb_violated()))

    @property
    def first_eeb_violation_t(self) -> float:
        """s since t0 of the first sample with ||d_est - d_true|| > EEB (nan if none)."""
        violated = self._eeb_violated()
        return float(self.t_rel[int(np.argmax(violated))]) if violated.any() else math.nan

    def valid_for_ratio(self) -> np.ndarray:
        """(K,) bool: the samples the energy ratio uses (not saturated, geodesic converged)."""
        n = min(len(self.saturated_flags), len(self.geodesic_ok))
        return (np.asarray(self.geodesic_ok[:n], dtype=bool)
                & ~np.asarray(self.saturated_flags[:n], dtype=bool))

    def sample_lists(self) -> tuple:
        """The per-sample accumulators the simulation loop appends to, in this order:
        energy, t_rel, command_us, states, saturated_flags, rre_ok,
        geodesic_ok, eeb, guard_clipped, disturbances."""
        return (self.energy, self.t_rel, self.command_us, self.states,
                self.saturated_flags, self.rre_ok, self.geodesic_ok, self.eeb,
                self.guard_clipped, self.disturbances)

    def add(self, t_rel: float, position_error: float, energy: float, saturated: bool,
            geodesic_converged: bool, rre_satisfied: bool, d_check, d_true,
            eeb: float, command_us: float, state=None) -> None:
        """Record one control sample (time since t0 in s, ||p - p*|| m, energy, flags, the
        disturbance value the law used d_check (2,) N (None: none) and the one applied
        d_true (2,) N, the EEB N (nan if none), the controller's time in us, the true state
        (6,) if known)."""
        self.energy.append(energy)
        self.t_rel.append(t_rel)
        self.saturated_flags.append(bool(saturated))
        self.rre_ok.append(bool(rre_satisfied))
        self.geodesic_ok.append(bool(geodesic_converged))
        self.eeb.append(eeb)
        if state is not None:
            self.states.extend([float(v) for v in state])
        self.guard_clipped.append(False)
        check = (math.nan, math.nan) if d_check is None else tuple(map(float, d_check))
        self.disturbances.extend((*check, *map(float, d_true)))
        self.command_us.append(command_us)
        self.final_position_error = position_error
        if t_rel >= MAX_ERROR_AFTER_S - 1e-12 and position_error > self.max_position_error:
            self.max_position_error = position_error
        if t_rel >= SETTLED_AFTER_S - 1e-12 and position_error > self.max_settled_error:
            self.max_settled_error = position_error

    def add_applied(self, u1: float, u2: float, clipped: bool) -> None:
        """Record the input applied over one control period (for cost_J)."""
        self.cost_input += (u1 * u1 + u2 * u2) * self.control_dt
        self.guard_clipped_samples += bool(clipped)
        if clipped and self.guard_clipped:  # the input of the latest sample
            self.guard_clipped[-1] = True

    def per_sample(self) -> dict[str, np.ndarray]:
        """The values of every control sample k = 0..K-1 (K samples with monitors; a flight
        ended by a verdict or a controller failure has none at its last state), as arrays:

        ``t_rel`` (K,) s since t0; ``energy`` (K,) the Riemann energy (nan without one);
        ``saturated`` (K,) bool, the command was clipped to U; ``rre_ok`` (K,) bool, the
        applied command satisfies the (robust) Riemann energy condition (the law's
        ``rre_satisfied``); ``geodesic_ok`` (K,) bool, the geodesic converged (true without
        a geodesic); ``estimation_error`` (K,) N, ||d_est - d_true|| with d_true the
        disturbance applied in the first physics step of the control period that starts at
        the sample (evaluated at its start: the sample's time and state; the same d over
        the whole period at the default control_dt = sim_dt; at the final sample, which
        starts no period, d at its state), nan when the controller estimates nothing or
        reports no d_est; ``eeb`` (K,) N, the estimation
        error bound the law used (nan if none); ``x`` (K, 6) the true states;
        ``guard_clipped`` (K,) bool, the motor guard clipped the input applied in the period's
        first physics step; ``d_check``, ``d_true`` (K, 2) N, the disturbance value the law
        used (nan if none) and the one applied in that step; and the controller's
        ``certificate_samples`` (:attr:`extra_samples`, each (K,)).
        """
        error = self.estimation_error
        columns = (self.t_rel, self.energy, self.saturated_flags, self.rre_ok,
                   self.geodesic_ok, error, self.eeb, self.guard_clipped)
        n = min(len(c) for c in columns)  # equal, unless user code raised inside a sample
        x = np.full((n, STATE_DIM), math.nan)  # nan for samples added without a state
        m = min(n, len(self.states) // STATE_DIM)
        x[:m] = np.frombuffer(self.states, dtype=float)[: m * STATE_DIM].reshape(m, STATE_DIM)
        dist = np.full((n, 4), math.nan)
        q = min(n, len(self.disturbances) // 4)
        dist[:q] = np.frombuffer(self.disturbances, dtype=float)[: 4 * q].reshape(q, 4)
        extra = {name: np.asarray(v)[:n] for name, v in self.extra_samples.items()}
        return {
            "t_rel": np.asarray(self.t_rel[:n], dtype=float),
            "energy": np.asarray(self.energy[:n], dtype=float),
            "saturated": np.asarray(self.saturated_flags[:n], dtype=bool),
            "rre_ok": np.asarray(self.rre_ok[:n], dtype=bool),
            "geodesic_ok": np.asarray(self.geodesic_ok[:n], dtype=bool),
            "estimation_error": error[:n],
            "eeb": np.asarray(self.eeb[:n], dtype=float),
            "x": x,
            "guard_clipped": np.asarray(self.guard_clipped[:n], dtype=bool),
            "d_check": dist[:, :2], "d_true": dist[:, 2:],
            **extra,
        }

    def energy_fields(self) -> dict:
        """energy_initial, energy_peak, energy_mean, energy_bound_ratio_max (None if
        undefined: no finite energies, E(0) <= 0, or no contraction rate)."""
        e = np.asarray(self.energy, dtype=float)
        finite = np.isfinite(e)
        out = {"energy_initial": None, "energy_peak": None, "energy_mean": None,
               "energy_bound_ratio_max": None}
        if not finite.any():
            return out
        out["energy_initial"] = _json_float(e[0])
        out["energy_peak"] = _json_float(np.max(e[finite]))
        out["energy_mean"] = _json_float(np.mean(e[finite]))
        _, ratio = self.energy_ratios()
        if ratio.size:
            out["energy_bound_ratio_max"] = float(ratio.max())
        return out

    def energy_ratios(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_rel (M,) s, E(t) / (E(0) (exp(-2 lambda t) + ENERGY_FLOOR)) (M,)) at the samples
        after the first with a finite energy, not saturated and a converged geodesic; empty
        when undefined (no finite E(0) > 0, or no contraction rate)."""
        e = np.asarray(self.energy, dtype=float)
        empty = (np.zeros(0), np.zeros(0))
        if not e.size or not (math.isfinite(e[0]) and e[0] > 0 and math.isfinite(self.rate)):
            return empty
        use = np.isfinite(e) & self.valid_for_ratio()[: e.size]
        use[0] = False
        t = np.asarray(self.t_rel)[use]
        return t, e[use] / (e[0] * (np.exp(-2.0 * self.rate * t) + ENERGY_FLOOR))

    def certificate_fields(self) -> dict:
        """The summary's certificate block (:func:`decm_mj.simulation.certificate.certificate`)
        from the accumulated samples (times in simulation time)."""
        per_sample = self.per_sample()
        block = certificate(per_sample, self.t0, self.control_dt, self.rate,
                            self.certificate_settings, self.static,
                            delay_samples=self.delay_samples, estimator_dt=self.estimator_dt)
        self.certificate_trace = certificate_trace(per_sample, self.t0, self.rate,
                                                   self.certificate_settings,
                                                   self.delay_samples)
        if self.samples_error is not None:
            block["samples_error"] = self.samples_error
        return block

    def fields(self, simulated_s: float) -> dict:
        """The summary fields computed from the accumulated samples."""
        us = np.asarray(self.command_us, dtype=float)
        out = {
            "cost_J": float(self.cost_input + 5.0 * simulated_s),
            "final_position_error_m": _json_float(self.final_position_error),
            # null when no control sample reached t - t0 >= MAX_ERROR_AFTER_S
            "max_position_error_after_1s_m": (
                float(self.max_position_error)
                if self.t_rel and self.t_rel[-1] >= MAX_ERROR_AFTER_S - 1e-12 else None),
            # null when no control sample reached t - t0 >= SETTLED_AFTER_S
            "max_position_error_after_4s_m": (
                float(self.max_settled_error)
                if self.t_rel and self.t_rel[-1] >= SETTLED_AFTER_S - 1e-12 else None),
            "saturated_samples": int(self.saturated_samples),
            "rre_violations": int(self.rre_violations),
            "eeb_violations": int(self.eeb_violations) if self.has_eeb else None,
            "guard_clipped_samples": int(self.guard_clipped_samples),
            "geodesic_failures": int(self.geodesic_failures),
            "control_samples": int(self.n),
            "controller_median_us": float(np.median(us)) if us.size else None,
            "controller_p99_us": float(np.percentile(us, 99)) if us.size else None,
        }
        out.update(self.energy_fields())
        out["certificate"] = self.certificate_fields()
        return out


__all__ = ["ENERGY_FLOOR", "MAX_ERROR_AFTER_S", "SETTLED_AFTER_S", "RunStatistics"]
