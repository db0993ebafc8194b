"""PNG figures from rollouts and summaries (matplotlib, headless: Agg canvas, no pyplot).

Three generic figure kinds, built from plain data so they can be tested with synthetic
inputs:

* :func:`paths_figure`: (p_x, p_z) paths among the obstacles, over the disturbance
  intensity rho(p_x, p_z) (paper fig:results-diff-learning, fig:safe_explore);
* :func:`time_series_figure`: panels of time series, optionally log-scaled, with the end of
  failed runs marked by a cross (fig:disturbance, fig:energy, fig:delays, fig:filters);
* :func:`bar_chart`: grouped bars (fig:cost_diff_learning).

Arrays: paths (T, 2) in m, time (T,) in s, values (T,). Each function writes one PNG, the
same figure as SVG beside it (``name.svg``), and returns the PNG's path. Colours: a series
without its own colour takes the next of Okabe-Ito's (:mod:`decm_mj.recording.styles`);
a bar chart's groups their names' colours (:func:`decm_mj.recording.styles.figure_styles`:
the same colour for a controller or law in every figure, a hatch for a repeated one).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from decm_mj.dynamics.disturbance import disturbance_intensity
from decm_mj.params import OBSTACLES, Obstacle
from decm_mj.recording.styles import HATCHES, PALETTE, figure_styles

_DPI = 110


@dataclass(frozen=True)
class Series:
    """A time series: t (T,) s, y (T,); ``style`` matplotlib line keywords; ``failed_at``
    (s) marks the run's failure with a cross at its last sample."""

    label: str
    t: np.ndarray
    y: np.ndarray
    style: dict = field(default_factory=dict)
    failed_at: float | None = None

    def __post_init__(self) -> None:
        t, y = np.asarray(self.t, float), np.asarray(self.y, float)
        if t.ndim != 1 or y.shape != t.shape:
            raise ValueError(f"series {self.label!r}: t {t.shape} and y {y.shape} must be "
                             "equal 1-D shapes")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "y", y)


@dataclass(frozen=True)
class Panel:
    """One axes of a time-series figure; xlim/ylim (lo, hi) or None."""

    title: str
    ylabel: str
    series: tuple[Series, ...]
    logy: bool = False
    xlim: tuple[float, float] | None = None
    ylim: tuple[float, float] | None = None
    xlabel: str = "t [s]"


@dataclass(frozen=True)
class PathSeries:
    """A path (T, 2) in m; planned paths are drawn dashed; failed ones end with a cross."""

    label: str
    xy: np.ndarray
    planned: bool = False
    color: str | None = None
    failed: bool = False

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy, float)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"path {self.label!r} must have shape (T, 2), got {xy.shape}")
        object.__setattr__(self, "xy", xy)


@dataclass(frozen=True)
class PathPanel:
    title: str
    paths: tuple[PathSeries, ...]


def _figure(nrows: int, ncols: int, width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), dpi=_DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat:
        ax.set_prop_cycle(color=list(PALETTE))
    return fig, axes


def _save(fig, path: str | os.PathLike) -> Path:
    """Write the figure as PNG at ``path`` and as SVG beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, format="png")
    fig.savefig(path.with_suffix(".svg"), format="svg")
    return path


def _title(fig, title: str | None, ncols: int) -> None:
    """A figure title wrapped to the figure's width (about 45 characters per column)."""
    if title:
        import textwrap

        fig.suptitle(textwrap.fill(title, 45 * ncols), fontsize=10)


def _grid(n: int, ncols: int | None) -> tuple[int, int]:
    if n < 1:
        raise ValueError("a figure needs at least one panel")
    cols = min(n, ncols or n)
    return math.ceil(n / cols), cols


def _scene(ax, obstacles: Sequence[Obstacle], extent: tuple[float, float, float, float]):
    from matplotlib.patches import Circle

    x0, x1, z0, z1 = extent
    gx, gz = np.meshgrid(np.linspace(x0, x1, 160), np.linspace(z0, z1, 160))
    ax.imshow(disturbance_intensity(gx, gz), origin="lower", extent=extent, cmap="Greens",
              alpha=0.55, vmin=0.0, vmax=1.0, zorder=0, aspect="equal")
    for o in obstacles:
        ax.add_patch(Circle((o.center_x, o.center_z), o.radius, color="0.35", zorder=1))
    ax.set_xlim(x0, x1)
    ax.set_ylim(z0, z1)
    ax.set_xlabel("p_x [m]")
    ax.set_ylabel("p_z [m]")


def paths_figure(path: str | os.PathLike, panels: Sequence[PathPanel], *,
                 ncols: int | None = None, title: str | None = None,
                 obstacles: Sequence[Obstacle] = OBSTACLES,
                 extent: tuple[float, float, float, float] = (-1.0, 11.0, -1.0, 11.0)
                 ) -> Path:
    """Paths among the obstacles (grey discs) over rho(p_x, p_z) (green), one axes per
    panel; extent (x0, x1, z0, z1) in m."""
    nrows, cols = _grid(len(panels), ncols)
    fig, axes = _figure(nrows, cols, 4.2, 4.2)
    for ax, panel in zip(axes.flat, panels, strict=False):
        _scene(ax, obstacles, extent)
        for p in panel.paths:
            style = {"ls": "--", "lw": 1.0} if p.planned else {"ls": "-", "lw": 1.5}
            line, = ax.plot(p.xy[:, 0], p.xy[:, 1], color=p.color, label=p.label, zorder=3,
                            **style)
            if not p.planned and len(p.xy):
                ax.plot(*p.xy[0], "o", color=line.get_color(), ms=3, zorder=4)
            if p.failed and len(p.xy):
                ax.plot(*p.xy[-1], "x", color="red", ms=9, mew=2, zorder=5)
        ax.set_title(panel.title, fontsize=10)
        if panel.paths:
            ax.legend(fontsize=6, loc="upper left")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    _title(fig, title, cols)
    return _save(fig, path)


def time_series_figure(path: str | os.PathLike, panels: Sequence[Panel], *,
                       ncols: int | None = None, title: str | None = None) -> Path:
    """One axes per panel; crosses mark failed runs' last samples."""
    nrows, cols = _grid(len(panels), ncols)
    fig, axes = _figure(nrows, cols, 5.2, 3.2)
    for ax, panel in zip(axes.flat, panels, strict=False):
        for s in panel.series:
            y = s.y
            if panel.logy:
                y = np.where(y > 0, y, np.nan)
            line, = ax.plot(s.t, y, label=s.label, **{"lw": 1.1, **s.style})
            finite = np.flatnonzero(np.isfinite(y))
            if s.failed_at is not None and finite.size:  # at the last finite sample
                k = finite[-1]
                ax.plot(s.t[k], y[k], "x", color=line.get_color(), ms=9, mew=2)
        if panel.logy:
            ax.set_yscale("log")
        if panel.xlim:
            ax.set_xlim(*panel.xlim)
        if panel.ylim:
            ax.set_ylim(*panel.ylim)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(alpha=0.3)
        if panel.series:
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    _title(fig, title, cols)
    return _save(fig, path)




def bar_chart(path: str | os.PathLike, categories: Sequence[str],
              groups: dict[str, Sequence[float | None]], *, ylabel: str, title: str = ""
              ) -> Path:
    """Grouped bars: one group of bars per category, one bar per key of ``groups`` (values
    in category order; None draws no bar and writes "n/a")."""
    n = len(categories)
    if n == 0 or not groups:
        raise ValueError("a bar chart needs categories and groups")
    for name, values in groups.items():
        if len(values) != n:
            raise ValueError(f"group {name!r} has {len(values)} values for {n} categories")
    fig, axes = _figure(1, 1, 7.0, 4.0)
    ax = axes[0, 0]
    width = 0.8 / len(groups)
    x = np.arange(n)
    styles = figure_styles(groups)
    for k, (name, values) in enumerate(groups.items()):
        pos = x - 0.4 + width * (k + 0.5)
        vals = np.array([np.nan if v is None else float(v) for v in values])
        st = styles[str(name)]
        bars = ax.bar(pos, np.nan_to_num(vals), width, label=name, color=st.color,
                      hatch=HATCHES[st.marker], edgecolor="white")
        for b, v in zip(bars, vals, strict=True):
            ax.annotate("n/a" if np.isnan(v) else f"{v:.1f}", (b.get_x() + b.get_width() / 2,
                        0 if np.isnan(v) else v), ha="center", va="bottom", fontsize=6)
    ax.set_xticks(x, list(categories))
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


__all__ = ["Panel", "PathPanel", "PathSeries", "Series", "bar_chart", "paths_figure",
           "time_series_figure"]
