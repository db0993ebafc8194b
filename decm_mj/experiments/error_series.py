"""A flight's position-error series, downsampled: ``error_series.json`` in the store.

Every flight of a store (``runs/<address>/``) keeps it, whatever ``--record`` says: the
tracking error ||p - p*|| (m, the position against the flown reference, as
``final_position_error_m``) of the logged samples nearest below each multiple of
:data:`SERIES_DT_S` after the flight's first sample, plus its last sample. A 10 s flight
is 102 points, about 3 KB of JSON. The campaign report draws the error against time per
group from these files (:mod:`decm_mj.experiments.campaign.error_bands`).

The file: ``{"dt_s": 0.1, "t_s": [...], "position_error_m": [...]}``, ``t_s`` the time
since the flight's first logged sample (s), both lists of equal length; a non-finite error
(a state that blew up) is written as null.
"""

from __future__ import annotations

import json
import math

import numpy as np

#: The file's name in a flight's folder.
ERROR_SERIES = "error_series.json"
#: Spacing of the kept samples (s).
SERIES_DT_S = 0.1


def position_error(rollout) -> tuple[np.ndarray, np.ndarray]:
    """(t since the first logged sample (T,) s, ||p - p*|| (T,) m) of a rollout."""
    t = np.asarray(rollout.t, dtype=float)
    x, ref = np.asarray(rollout.x, dtype=float), np.asarray(rollout.x_ref, dtype=float)
    if t.size == 0:
        return t, t
    return t - t[0], np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])


def downsample(t: np.ndarray, values: np.ndarray, dt: float = SERIES_DT_S
               ) -> tuple[np.ndarray, np.ndarray]:
    """The samples of (t (T,) s ascending, values (T,)) at the last t <= k dt for k = 0, 1,
    ... (each sample once), and the last sample."""
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"series spacing must be a finite number > 0 s, got {dt!r}")
    if t.size == 0:
        return t, values
    marks = np.arange(0.0, t[-1] + 1e-9, dt)
    idx = np.searchsorted(t, marks + 1e-9, side="right") - 1
    idx = np.unique(np.append(idx[idx >= 0], t.size - 1))
    return t[idx], values[idx]


def series_dict(rollout, dt: float = SERIES_DT_S) -> dict:
    """The file's content (module docstring) of a rollout."""
    t, err = downsample(*position_error(rollout), dt)
    return {"dt_s": dt, "t_s": [float(v) for v in t],
            "position_error_m": [float(v) if math.isfinite(v) else None for v in err]}


def series_bytes(rollout, dt: float = SERIES_DT_S) -> bytes:
    """``error_series.json`` of a rollout (compact JSON)."""
    return json.dumps(series_dict(rollout, dt), separators=(",", ":")).encode()


def read_series(path) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_s, position_error_m with nan for null) of an ``error_series.json``, or None when
    the file is missing or unreadable."""
    try:
        data = json.loads(open(path, encoding="utf-8").read())
        t = np.asarray(data["t_s"], dtype=float)
        err = np.asarray([np.nan if v is None else v for v in data["position_error_m"]],
                         dtype=float)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return (t, err) if t.shape == err.shape and t.ndim == 1 else None


__all__ = ["ERROR_SERIES", "SERIES_DT_S", "downsample", "position_error", "read_series",
           "series_bytes", "series_dict"]
