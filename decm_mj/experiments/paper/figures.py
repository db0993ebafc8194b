"""What the paper's figures share: a study's :class:`FigureSpec` (each study module holds its
own figures: one counterpart per figure of the paper's section V and appendix, plus its
own), the rollouts of the records (:class:`RolloutStore`), the colours and panel helpers,
and :func:`draw_figures`, which draws the studies' figures into ``figures/``. A figure whose
runs are all missing is skipped; nothing here raises for a missing or failed run.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.paper.evidence import TASK_NAMES
from decm_mj.experiments.paper.records import TRANSIENT_S, RunRecord
from decm_mj.learning import LEARNING_CASES
from decm_mj.recording.figures import Panel, PathSeries, Series
from decm_mj.simulation.rollout import Rollout

LEARNING_COLORS = dict(zip(LEARNING_CASES, ("tab:red", "tab:orange", "tab:blue", "tab:green"),
                            strict=True))



CONTROLLER_COLORS = dict(zip(CONTRACTION_CONTROLLERS,
                              ("tab:blue", "tab:red", "tab:purple", "tab:orange"), strict=True))



TASK_COLORS = dict(zip(TASK_NAMES, ("tab:blue", "tab:orange", "tab:purple"), strict=True))



class RolloutStore:
    """Loads (and caches) the rollouts of usable records below ``results_dir``."""

    def __init__(self, results_dir: str | os.PathLike) -> None:
        self.root = Path(results_dir)
        self._cache: dict[str, object] = {}

    def get(self, record: RunRecord | None):
        """The record's Rollout, or None if it has none (skipped, error, file absent)."""
        if record is None or record.status not in ("ok", "failed"):
            return None
        if record.name not in self._cache:
            path = self.root / record.directory / "rollout.npz"
            self._cache[record.name] = Rollout.load(path) if path.exists() else None
        return self._cache[record.name]



def elapsed(ro) -> np.ndarray:
    return ro.t - ro.t[0]



def failed_at(r: RunRecord) -> float | None:
    return r.value("end_time_s") if r.status == "failed" else None



def zoom_ylim(series: Sequence[Series], t_from: float) -> tuple[float, float] | None:
    vals = np.concatenate([s.y[(s.t >= t_from) & np.isfinite(s.y)] for s in series]
                          or [np.array([])])
    if vals.size == 0:
        return None
    lo, hi = float(np.min(vals)), float(np.max(vals))
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1e-6) * 0.05
    return lo - pad, hi + pad



def zoom_panel(title: str, ylabel: str, series: list[Series], t_end: float) -> Panel:
    """The part t >= TRANSIENT_S of the series, y-limits fitted to it (a note in the title
    when no run got that far)."""
    zoom = zoom_ylim(series, TRANSIENT_S)
    if zoom is None:
        return Panel(f"{title}: no run reached t = {TRANSIENT_S:g} s", ylabel, ())
    return Panel(f"{title}, zoom t >= {TRANSIENT_S:g} s", ylabel, tuple(series),
                 xlim=(TRANSIENT_S, max(t_end, TRANSIENT_S + 1e-3)), ylim=zoom)



def energy_panels(title: str, series: list[Series], t_end: float) -> list[Panel]:
    return [Panel(title, "E", tuple(series)), zoom_panel(title, "E", series, t_end)]



def colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(i / max(1, n - 1) * 0.9) for i in range(n)]



def legend_once(p: PathSeries, i: int) -> PathSeries:
    """The path labelled "starts" if it is the first (i = 0), else hidden from the legend."""
    return PathSeries("starts" if i == 0 else "_nolegend_", p.xy, p.planned, p.color, p.failed)



@dataclass(frozen=True)
class FigureSpec:
    """A figure of a study: its file below ``figures/``, caption, the paper's figure it
    counts for, and ``make(out_path, records, store, rate) -> path | None``."""

    file: str
    caption: str
    paper: str
    make: Callable



def draw_figures(results_dir: str | os.PathLike, records: Sequence[RunRecord], rate: float,
                 figures: Sequence[FigureSpec]) -> dict[str, str | None]:
    """Draw ``figures`` (the studies' FigureSpecs) into ``results_dir/figures``; {file:
    path relative to results_dir, or None when its runs are missing, or "error: ..."}."""
    root = Path(results_dir)
    store = RolloutStore(root)
    out: dict[str, str | None] = {}
    for spec in figures:
        try:
            path = spec.make(root / "figures" / spec.file, records, store, rate)
            out[spec.file] = None if path is None else str(Path(path).relative_to(root))
        except Exception as exc:  # a figure bug must not lose the tables and claims
            out[spec.file] = f"error: {type(exc).__name__}: {exc}"
    return out


__all__ = [
    "CONTROLLER_COLORS",
    "LEARNING_COLORS",
    "TASK_COLORS",
    "FigureSpec",
    "RolloutStore",
    "colors",
    "draw_figures",
    "elapsed",
    "energy_panels",
    "failed_at",
    "legend_once",
    "zoom_panel",
    "zoom_ylim",
]
