"""The record of one suite run (``index.json``) and the metrics derived from its rollout.

:class:`RunRecord` is what :func:`~decm_mj.experiments.paper.flights.run_experiments` returns and
``index.json`` stores (:func:`save_index` / :func:`load_index`); :func:`derived_metrics`
computes, from a run's ``rollout.npz`` and ``summary.json``, the quantities the claims and
the report need beyond the summary's own fields (units: m, N, energy units, s).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from decm_mj.fileio import atomic_write, json_default
from decm_mj.params import DEFAULT_TIME_STEPS

#: Seconds after t0 from which the "steady" part of a run starts (the 2 m start offsets make
#: the first seconds a deliberate transient).
TRANSIENT_S = 3.0
#: Run statuses recorded in the index ("interrupted": Ctrl-C stopped or prevented the
#: flight; a rerun of the suite flies it again).
STATUSES = ("ok", "failed", "skipped", "error", "interrupted")
#: Statuses of a run that flew (it has a summary and, normally, a rollout).
FLOWN = ("ok", "failed")


def record_status(summary: dict | None) -> str:
    """The one mapping of a flight's status (its summary's) to the record's status: "error"
    without a summary (the flight could not run), "ok" and "interrupted" as they are, every
    other status (crashed, flipped, diverged, controller_failed, error, ...) "failed"."""
    if summary is None:
        return "error"
    status = summary.get("status")
    return status if status in ("ok", "interrupted") else "failed"


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one experiment as stored in ``index.json``.

    status: "ok" / "failed" (the flight's verdict, ``summary["status"]``, was ok / another
    verdict: crashed, flipped, ...; docs/run-contract.md), "skipped" (a required artifact is
    missing; ``reason`` names the command that makes it), "error" (an exception without a
    summary) or "interrupted" (Ctrl-C; flown again by the next run of the suite).
    ``settings`` is RunSettings.to_dict(); ``summary`` the run's summary.json (or None);
    ``derived`` the metrics of :func:`derived_metrics`; ``directory`` relative to the
    results directory; wall_time_s measured around the whole run (plan load, flight, files).
    """

    name: str
    groups: tuple[str, ...]
    directory: str
    settings: dict
    status: str
    summary: dict | None = None
    derived: dict = field(default_factory=dict)
    reason: str | None = None
    wall_time_s: float = 0.0

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"unknown run status {self.status!r}; valid: {STATUSES}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["groups"] = list(self.groups)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> RunRecord:
        kw = dict(data)
        kw["groups"] = tuple(kw["groups"])
        return cls(**kw)

    def value(self, key: str, default=None):
        """A field from derived, else from summary, else ``default``; a dotted key
        (``certificate.held``) reads a nested block of the summary."""
        if key in self.derived and self.derived[key] is not None:
            return self.derived[key]
        node = self.summary
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        return default if node is None else node


def _finite(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return values[np.isfinite(values)]


def _max_or_none(values: np.ndarray) -> float | None:
    v = _finite(values)
    return float(v.max()) if v.size else None


def _mean_or_none(values: np.ndarray) -> float | None:
    v = _finite(values)
    return float(v.mean()) if v.size else None


def energy_decay_rate(t: np.ndarray, energy: np.ndarray) -> float | None:
    """The exponential rate r of a least-squares fit E ~ c e^{-2 r t} (1/s, comparable to
    lambda), over the samples with finite positive energy; None with fewer than 2."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(energy, dtype=float)
    use = np.isfinite(e) & (e > 0)
    if np.count_nonzero(use) < 2 or np.ptp(t[use]) <= 0:
        return None
    slope = np.polyfit(t[use], np.log(e[use]), 1)[0]
    return float(-slope / 2.0)


def derived_metrics(rollout, summary: dict | None = None, transient_s: float = TRANSIENT_S
                    ) -> dict:
    """Metrics computed from a rollout's arrays (units: m, N, energy units, s).

    position_error_after_transient_max_m: max ||p - p*|| for t - t0 >= transient_s (None if
    the run is shorter); energy_after_transient_mean/peak; energy_final; energy_decay_rate
    (:func:`energy_decay_rate` over the whole run); d_est_error_max_N: max over components
    of |d_est - d_true| for t - t0 >= T_s (the estimator's first sample period, from the
    summary's estimator_dt, default ``DEFAULT_TIME_STEPS.estimator_dt``);
    u_diff_std_after_transient_N: standard deviation of the commanded differential thrust
    u1 - u2 after the transient (N; at the log rate, so chatter faster than log_dt / 2 is
    aliased but keeps its amplitude); d_true_norm_max_N / d_true_norm_mean_N; simulated_s;
    transient_s.
    """
    n = len(rollout)
    out: dict = {"transient_s": float(transient_s), "samples": int(n)}
    if n == 0:
        return out
    t_rel = rollout.t - rollout.t[0]
    err = np.linalg.norm(rollout.x[:, :2] - rollout.x_ref[:, :2], axis=1)
    late = t_rel >= transient_s - 1e-9
    out["simulated_s"] = float(t_rel[-1])
    out["position_error_after_transient_max_m"] = _max_or_none(err[late]) if late.any() else None
    out["energy_after_transient_mean"] = _mean_or_none(rollout.energy[late]) if late.any() \
        else None
    out["energy_after_transient_peak"] = _max_or_none(rollout.energy[late]) if late.any() \
        else None
    out["energy_final"] = float(rollout.energy[-1]) if math.isfinite(rollout.energy[-1]) \
        else None
    out["energy_decay_rate"] = energy_decay_rate(t_rel, rollout.energy)
    t_s = (summary or {}).get("settings", {}).get("estimator_dt") or \
        DEFAULT_TIME_STEPS.estimator_dt
    after_first = t_rel >= float(t_s) - 1e-9
    d_err = np.abs(rollout.d_est - rollout.d_true).max(axis=1)
    out["d_est_error_max_N"] = _max_or_none(d_err[after_first]) if after_first.any() else None
    u_diff = rollout.u_cmd[:, 0] - rollout.u_cmd[:, 1]
    late_diff = _finite(u_diff[late])
    out["u_diff_std_after_transient_N"] = float(np.std(late_diff)) if late_diff.size else None
    d_norm = np.linalg.norm(rollout.d_true, axis=1)
    out["d_true_norm_max_N"] = _max_or_none(d_norm)
    out["d_true_norm_mean_N"] = _mean_or_none(d_norm)
    return out


def save_index(records: Sequence[RunRecord], path: str | os.PathLike, meta: dict) -> Path:
    """Write ``index.json``: {meta, runs: [record, ...]}."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"meta": meta, "runs": [r.to_dict() for r in records]}
    atomic_write(path, json.dumps(data, indent=1, default=json_default))
    return path


def load_index(path: str | os.PathLike) -> tuple[dict, list[RunRecord]]:
    """(meta, records) of an ``index.json`` written by :func:`save_index`."""
    data = json.loads(Path(path).read_text())
    return data["meta"], [RunRecord.from_dict(r) for r in data["runs"]]


__all__ = ["FLOWN", "STATUSES", "TRANSIENT_S", "RunRecord", "derived_metrics",
           "energy_decay_rate", "load_index", "save_index"]
