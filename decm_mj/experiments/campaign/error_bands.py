"""The position error against time of a campaign's groups: median and interquartile band.

Each flight's downsampled series is its ``error_series.json``
(:mod:`decm_mj.experiments.error_series`, kept in every flight's folder of the store).
:func:`error_bands` puts a group's series on one time grid (multiples of the series'
spacing, linearly interpolated between a flight's kept samples, never past its last one)
and takes at each time the median and the quartiles over the flights still flying then.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decm_mj.experiments.error_series import ERROR_SERIES, SERIES_DT_S, read_series


@dataclass(frozen=True)
class ErrorBand:
    """A group's error against time: ``t`` (K,) s since the flights' start, ``median``,
    ``q25``, ``q75`` (K,) m over the ``count`` (K,) flights still flying at each time;
    ``flights``: the group's flights with a series."""

    t: np.ndarray
    median: np.ndarray
    q25: np.ndarray
    q75: np.ndarray
    count: np.ndarray
    flights: int


def flight_series(out_dir: str | os.PathLike, rows: Sequence[Mapping]
                  ) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Each row's (t_s, position_error_m) from its folder, None when it has none (a flight
    that could not be run, or a store written before the series was kept)."""
    out = Path(out_dir)
    return [read_series(out / str(r.get("directory")) / ERROR_SERIES)
            if r.get("directory") else None for r in rows]


def error_bands(series: Sequence[tuple[np.ndarray, np.ndarray] | None],
                dt: float = SERIES_DT_S) -> ErrorBand | None:
    """The band of a group's series (module docstring); None when no flight has a series
    with a finite sample."""
    present = [(t, e) for t, e in (s for s in series if s is not None)
               if t.size and np.isfinite(e).any()]
    if not present:
        return None
    end = max(float(t[-1]) for t, _ in present)
    grid = np.arange(0.0, end + 1e-9, dt)
    values = np.full((len(present), grid.size), np.nan)
    for k, (t, e) in enumerate(present):
        inside = grid <= t[-1] + 1e-9
        keep = np.isfinite(e)
        if keep.sum() == 0:
            continue
        values[k, inside] = np.interp(grid[inside], t[keep], e[keep])
    count = np.isfinite(values).sum(axis=0)
    with np.errstate(all="ignore"):
        q25, median, q75 = (np.full(grid.size, np.nan) for _ in range(3))
        some = count > 0
        if some.any():
            q25[some], median[some], q75[some] = np.nanpercentile(values[:, some],
                                                                  [25, 50, 75], axis=0)
    return ErrorBand(grid, median, q25, q75, count, len(present))


__all__ = ["ErrorBand", "error_bands", "flight_series"]
