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
    the lists ``energy``, ``t_rel`` (s since t0), ``valid_for_ratio`` (not saturated and
    geodesic converged), ``saturated_flags``, ``states`` (the true states, 6 floats each,
    flat in one float array: no per-sample Python object for the garbage collector to
    traverse) and ``command_us``, and updates the counters in place (the hot loop avoids
    method calls); :meth:`add` and :meth:`add_applied` do the same for other users.
    ``has_eeb``: whether the controller reported an estimation error bound;
    ``first_eeb_violation_t``: s since t0 of the first sample with ||d_est - d|| > EEB (nan
    if none)."""

    def __init__(self, control_dt: float, rate: float, t0: float = 0.0,
                 certificate_settings: CertificateSettings | None = None,
                 static: StaticHypotheses | None = None) -> None:
        self.control_dt = control_dt
        self.rate = rate
        self.t0 = t0
        self.certificate_settings = certificate_settings or CertificateSettings()
        self.static = static or StaticHypotheses()
        #: per control sample (rre_satisfied, geodesic_converged, ||d_check - d_true|| N or
        #: nan, the bound the law used N or nan): the certificate's hypotheses
        self.monitors: list[tuple[bool, bool, float, float]] = []
        self.energy: list[float] = []
        self.t_rel: list[float] = []
        self.valid_for_ratio: list[bool] = []
        self.saturated_flags: list[bool] = []
        self.states = array("d")
        self.command_us: list[float] = []
        self.has_eeb = False
        self.first_eeb_violation_t = math.nan
        self.cost_input = 0.0
        self.max_position_error = 0.0
        self.max_settled_error = 0.0  # max error at t - t0 >= SETTLED_AFTER_S
        self.final_position_error = math.nan
        self.saturated_samples = 0
        self.rre_violations = 0
        self.eeb_violations = 0
        self.guard_clipped_samples = 0
        self.geodesic_failures = 0
        self.contact_samples = 0

    @property
    def n(self) -> int:
        """Number of control samples recorded."""
        return len(self.energy)

    def add(self, t_rel: float, position_error: float, energy: float, saturated: bool,
            geodesic_converged: bool, rre_satisfied: bool, eeb_violated: bool,
            command_us: float, state=None, has_eeb: bool = False) -> None:
        """Record one control sample (time since t0 in s, ||p - p*|| m, energy, flags, the
        true state (6,) if known, whether the controller has an EEB)."""
        self.energy.append(energy)
        self.t_rel.append(t_rel)
        self.valid_for_ratio.append((not saturated) and geodesic_converged)
        self.saturated_flags.append(bool(saturated))
        if state is not None:
            self.states.extend([float(v) for v in state])
        self.has_eeb = self.has_eeb or bool(has_eeb)
        if eeb_violated and not self.eeb_violations:
            self.first_eeb_violation_t = t_rel
        self.command_us.append(command_us)
        self.final_position_error = position_error
        if t_rel >= MAX_ERROR_AFTER_S - 1e-12 and position_error > self.max_position_error:
            self.max_position_error = position_error
        if t_rel >= SETTLED_AFTER_S - 1e-12 and position_error > self.max_settled_error:
            self.max_settled_error = position_error
        self.saturated_samples += bool(saturated)
        self.geodesic_failures += not geodesic_converged
        self.rre_violations += not rre_satisfied
        self.eeb_violations += bool(eeb_violated)
        self.monitors.append((bool(rre_satisfied), bool(geodesic_converged), math.nan,
                              math.nan))

    def add_applied(self, u1: float, u2: float, clipped: bool) -> None:
        """Record the input applied over one control period (for cost_J)."""
        self.cost_input += (u1 * u1 + u2 * u2) * self.control_dt
        self.guard_clipped_samples += bool(clipped)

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
        use = np.isfinite(e) & np.asarray(self.valid_for_ratio, dtype=bool)
        use[0] = False
        t = np.asarray(self.t_rel)[use]
        return t, e[use] / (e[0] * (np.exp(-2.0 * self.rate * t) + ENERGY_FLOOR))

    def per_sample(self) -> dict[str, np.ndarray]:
        """The arrays of the control samples (N of them, the shortest of the per-sample
        records): t_rel (s since t0), energy, saturated, rre_ok (the law's RRE condition
        held for the returned input), geodesic_ok (bool), estimation_error
        (||d_check - d_true|| N, nan where no estimate), eeb (the bound the law used, N,
        nan if none), x (N, 6)."""
        n = min(len(self.energy), len(self.saturated_flags), len(self.monitors),
                len(self.states) // STATE_DIM)
        mon = np.array(self.monitors[:n], dtype=float).reshape(n, 4)
        return {"t_rel": np.asarray(self.t_rel[:n], dtype=float),
                "energy": np.asarray(self.energy[:n], dtype=float),
                "saturated": np.asarray(self.saturated_flags[:n], dtype=bool),
                "rre_ok": mon[:, 0] != 0, "geodesic_ok": mon[:, 1] != 0,
                "estimation_error": mon[:, 2], "eeb": mon[:, 3],
                "x": np.frombuffer(self.states, dtype=float)[:n * STATE_DIM].reshape(
                    n, STATE_DIM).copy()}

    def certificate_fields(self) -> dict:
        """The summary's certificate block (:func:`decm_mj.simulation.certificate.certificate`)
        from the accumulated samples (times in simulation time)."""
        return certificate(self.per_sample(), self.t0, self.control_dt, self.rate,
                           self.certificate_settings, self.static)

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
