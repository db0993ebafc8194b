"""A run's logged arrays (``rollout.npz``, docs/run-contract.md) and their file format.

Arrays are sampled every ``log_dt``; T is the number of logged samples:
t (T,) s; x, x_ref (T, 6); u (applied to the plant), u_cmd (commanded), u_ref (T, 2) N;
energy (T,); d_true, d_learned, d_est (T, 2) N; eeb (T,) N; clearance (T,) m;
saturated, geodesic_converged, rre_satisfied, guard_clipped (T,) bool; reference_defect
(T,) the M-weighted unmatched defect of the law's reference (nan: not reported).
``geodesic`` optionally holds the geodesic samples at each logged time, (T, S, 6). A file
written before an array was logged loads with its value for a controller without it
(``rre_satisfied`` true, ``guard_clipped`` false, ``reference_defect`` nan).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from decm_mj.fileio import atomic_savez

ROLLOUT_FIELDS: dict[str, tuple[int, ...]] = {
    "t": (),
    "x": (6,),
    "x_ref": (6,),
    "u": (2,),
    "u_cmd": (2,),
    "u_ref": (2,),
    "energy": (),
    "d_true": (2,),
    "d_learned": (2,),
    "d_est": (2,),
    "eeb": (),
    "clearance": (),
    "saturated": (),
    "geodesic_converged": (),
    "rre_satisfied": (),
    "guard_clipped": (),
    "reference_defect": (),
}
#: The boolean arrays (stored one byte each).
BOOL_FIELDS = {"saturated", "geodesic_converged", "rre_satisfied", "guard_clipped"}
#: arrays added after the first files were written: (value when a file lacks them)
_ADDED_LATER = {"rre_satisfied": True, "guard_clipped": False, "reference_defect": np.nan}


@dataclass
class Rollout:
    """Logged arrays of one run plus its summary (a JSON-able dict)."""

    t: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    u: np.ndarray
    u_cmd: np.ndarray
    u_ref: np.ndarray
    energy: np.ndarray
    d_true: np.ndarray
    d_learned: np.ndarray
    d_est: np.ndarray
    eeb: np.ndarray
    clearance: np.ndarray
    saturated: np.ndarray
    geodesic_converged: np.ndarray
    rre_satisfied: np.ndarray
    guard_clipped: np.ndarray
    reference_defect: np.ndarray
    geodesic: np.ndarray | None = None
    summary: dict = field(default_factory=dict)
    #: the certificate's trace at every control sample (t, ratio, applicable, failed_spans;
    #: :func:`decm_mj.simulation.certificate.certificate_trace`) of a flight just flown; not
    #: saved (None for a loaded rollout)
    certificate_trace: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        n = np.shape(self.t)[0] if np.ndim(self.t) else 0
        for name, tail in ROLLOUT_FIELDS.items():
            arr = np.asarray(getattr(self, name), dtype=bool if name in BOOL_FIELDS else float)
            if arr.shape != (n, *tail):
                raise ValueError(
                    f"rollout field {name} has shape {arr.shape}, expected {(n, *tail)}")
            setattr(self, name, arr)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, n: int = 0, geodesic_samples: int = 0) -> Rollout:
        """Preallocated zeros for n samples (geodesic (n, S, 6) if S > 0)."""
        kw = {name: np.zeros((n, *tail), dtype=bool if name in BOOL_FIELDS else float)
              for name, tail in ROLLOUT_FIELDS.items()}
        geo = np.zeros((n, geodesic_samples, 6)) if geodesic_samples else None
        return cls(**kw, geodesic=geo)

    def truncated(self, n: int) -> Rollout:
        """The first n samples (a copy)."""
        kw = {name: getattr(self, name)[:n].copy() for name in ROLLOUT_FIELDS}
        geo = None if self.geodesic is None else self.geodesic[:n].copy()
        return Rollout(**kw, geodesic=geo, summary=dict(self.summary))

    def arrays(self) -> dict[str, np.ndarray]:
        out = {name: getattr(self, name) for name in ROLLOUT_FIELDS}
        if self.geodesic is not None:
            out["geodesic"] = self.geodesic
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``rollout.npz`` atomically."""
        return atomic_savez(path, **self.arrays())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Rollout:
        with np.load(path, allow_pickle=False) as z:
            kw = {name: z[name] for name in ROLLOUT_FIELDS if name in z.files}
            for name, value in _ADDED_LATER.items():
                if name not in kw:
                    kw[name] = np.full(kw["t"].shape[:1], value)
            missing = sorted(set(ROLLOUT_FIELDS) - set(kw))
            if missing:
                raise ValueError(f"{path} is not a rollout file: it lacks the arrays {missing}")
            geo = z["geodesic"] if "geodesic" in z.files else None
        return cls(**kw, geodesic=geo)


class RolloutLog:
    """Preallocated log arrays of the simulation loop (rows written in place; ``result``
    returns the first ``n`` rows as a :class:`Rollout` with its summary)."""

    def __init__(self, n: int) -> None:
        self.rollout = Rollout.empty(n)
        r = self.rollout
        for name in ("energy", "eeb", "clearance", "reference_defect"):
            getattr(r, name)[:] = np.nan
        self.geodesic: np.ndarray | None = None
        self.n = 0
        self.capacity = n

    def row(self, t, x, x_ref, u, u_cmd, u_ref, energy, d_true, d_learned, d_est, eeb,
            clearance, saturated, converged, geodesic, rre_satisfied=True) -> None:
        i, r = self.n, self.rollout
        r.t[i] = t
        r.x[i] = x
        r.x_ref[i] = x_ref
        r.u[i] = u
        r.u_cmd[i] = u_cmd
        r.u_ref[i] = u_ref
        r.energy[i] = energy
        r.d_true[i] = d_true
        r.d_learned[i] = d_learned
        r.d_est[i] = d_est
        r.eeb[i] = eeb
        r.clearance[i] = clearance
        r.saturated[i] = saturated
        r.geodesic_converged[i] = converged
        r.rre_satisfied[i] = rre_satisfied
        if geodesic is not None:
            g = np.asarray(geodesic, dtype=float)
            if self.geodesic is None and i == 0 and g.ndim == 2 and g.shape[1] == 6:
                self.geodesic = np.full((self.capacity, *g.shape), np.nan)
            if self.geodesic is not None and g.shape == self.geodesic.shape[1:]:
                self.geodesic[i] = g
        self.n = i + 1

    def result(self, summary: dict) -> Rollout:
        r = self.rollout.truncated(self.n)
        if self.geodesic is not None:
            r.geodesic = self.geodesic[: self.n].copy()
        r.summary = summary
        return r


assert {f.name for f in fields(Rollout)} >= set(ROLLOUT_FIELDS)
