"""The report of a campaign: ``DIR/README.md`` with its figures under ``DIR/figures/`` (each
as PNG and SVG, listed with their groups' styles in ``figures/figures.json``).

Sections: the statistics of all flights and per verdict (:func:`stats_table`); per value
of every axis (the seed excepted: it identifies a flight) and per pair of grid axes
(:mod:`~decm_mj.experiments.campaign.axis_stats`: success rate with its 95 % Wilson
interval, final and settled errors, cost, clearance, certificate with reason codes); head
to head on every grid axis of 2 to 8 values (paired flights: the same on every other axis);
the figures (matplotlib, Agg): the position error against time, median and interquartile
band per value of each such axis (from every flight's ``error_series.json``), verdict
counts per value of each axis, success rate against each numeric axis (binned when it has
many values), the distributions of the cost J and of the final position error, the CDF of
the energy-bound ratio, a histogram of the minimum clearance; then the five worst flights
(not "ok" first, then the largest final error) with links to their recordings. Colours and
markers: :mod:`decm_mj.recording.styles` (one colour per name in every figure).

Columns are found by name in the results table; a column the summary does not have
(yet) is skipped with a note, never an error. :func:`group_stats` is the statistics block
the reliability documents use (flights, verdict counts, median and p95 final error,
energy-ratio percentiles, the share with the certificate held, contacts).
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from decm_mj.experiments.campaign.axis_stats import (
    CLEARANCE,
    COST,
    FINAL_ERROR,
    HELD,
    MAX_CATEGORIES,
    axis_bins,
    axis_labels,
    certificate_counts,
    head_to_head_lines,
    numeric,
    pick,
    stats_lines,
)
from decm_mj.experiments.campaign.axis_stats import fmt as _fmt
from decm_mj.experiments.campaign.error_bands import error_bands, flight_series
from decm_mj.experiments.store.table import finite
from decm_mj.fileio import atomic_write
from decm_mj.recording.styles import HATCHES, STATUS_COLORS, figure_styles

#: Candidate column names, first present wins (the others: axis_stats).
ENERGY_RATIO = ("energy_bound_ratio_max", "certificate.energy_bound_ratio_max")
UNEXPLAINED = "certificate.conclusion.unexplained_episodes"
#: Axes with at most this many values get an error band and a head-to-head table.
MAX_COMPARED = 8
#: A pair of axes with more groups than this gets no table of its own.
MAX_PAIR_GROUPS = 64
#: The manifest of the report's figures (below figures/).
FIGURES_INDEX = "figures.json"
#: How many of the worst flights the report lists (and the engine records).
WORST_FLIGHTS = 5


def _pct(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def group_stats(rows: Sequence[Mapping]) -> dict:
    """Statistics of a set of rows: flights, verdict counts, final error median / p95,
    energy ratio p50 / p95 / max, the certificate's held / violated / not-applicable counts
    (``held`` true / false / null) and the share held among those with a verdict, the
    violation episodes no diagnostic explains, flights with a contact (``collided``; None when
    the column is absent)."""
    cols = set().union(*(r.keys() for r in rows)) if rows else set()
    err, ratio, held = pick(cols, FINAL_ERROR), pick(cols, ENERGY_RATIO), pick(cols, HELD)
    errors = finite(r.get(err) for r in rows) if err else []
    ratios = finite(r.get(ratio) for r in rows) if ratio else []
    all_helds = [r.get(held) for r in rows] if held else []
    helds = [h for h in all_helds if isinstance(h, bool)]
    unexplained = [r.get(UNEXPLAINED) for r in rows if isinstance(r.get(UNEXPLAINED), int)]
    collided = [r.get("collided") for r in rows if isinstance(r.get("collided"), bool)]
    return {
        "flights": len(rows),
        "verdicts": dict(Counter(str(r.get("status")) for r in rows).most_common()),
        "final_error_median_m": _pct(errors, 50), "final_error_p95_m": _pct(errors, 95),
        "energy_ratio_p50": _pct(ratios, 50), "energy_ratio_p95": _pct(ratios, 95),
        "energy_ratio_max": max(ratios) if ratios else None,
        "certificate_held_share": (sum(helds) / len(helds)) if helds else None,
        "certificate_counts": certificate_counts(all_helds) if held else None,
        "unexplained_episodes": sum(unexplained) if unexplained else None,
        "collided": sum(collided) if collided else None,
    }


def stats_table(groups: Mapping[str, Sequence[Mapping]]) -> list[str]:
    """Markdown lines: one row of :func:`group_stats` per named group."""
    lines = ["| group | flights | verdicts | collided | final error median / p95 (m) | "
             "energy ratio p50 / p95 / max | certificate held / violated / n/a | "
             "unexplained violations |",
             "|---|---|---|---|---|---|---|---|"]
    for name, rows in groups.items():
        s = group_stats(rows)
        verdicts = ", ".join(f"{k} {v}" for k, v in s["verdicts"].items())
        counts = s["certificate_counts"]
        held = ("-" if counts is None else
                f"{counts['held']} / {counts['violated']} / {counts['not_applicable']}")
        lines.append(
            f"| {name} | {s['flights']} | {verdicts} | {_fmt(s['collided'])} | "
            f"{_fmt(s['final_error_median_m'])} / "
            f"{_fmt(s['final_error_p95_m'])} | {_fmt(s['energy_ratio_p50'])} / "
            f"{_fmt(s['energy_ratio_p95'])} / {_fmt(s['energy_ratio_max'])} | "
            f"{held} | {_fmt(s['unexplained_episodes'])} |")
    return lines


def worst_flights(rows: Sequence[Mapping], n: int = 5) -> list[Mapping]:
    """The n worst flights: not "ok" first, then by final error (largest first)."""
    cols = set().union(*(r.keys() for r in rows)) if rows else set()
    err = pick(cols, FINAL_ERROR)

    def key(r):
        e = r.get(err) if err else None
        e = e if isinstance(e, int | float) and math.isfinite(e) else math.inf
        return (r.get("status") == "ok", -e)
    return sorted(rows, key=key)[:n]



def _unit(axis: str) -> str:
    """`` (unit)`` of a run setting's axis, or nothing (a variant, a unitless setting)."""
    from decm_mj.experiments.settings import declaration, setting_names

    if axis.split(".")[0] not in setting_names():
        return ""
    unit = declaration(axis.split(".")[0]).unit
    return f" ({unit})" if unit and unit != "-" else ""


class FigureSaver:
    """Saves the report's figures as PNG and SVG side by side below ``fig_dir`` and keeps
    their manifest: {key: {png, svg, caption, groups {label: style}}}."""

    def __init__(self, fig_dir: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt, self.fig_dir = plt, fig_dir
        self.made: dict[str, dict] = {}
        fig_dir.mkdir(parents=True, exist_ok=True)

    def save(self, fig, key: str, stem: str, caption: str, styles: Mapping | None = None
             ) -> None:
        fig.tight_layout()
        for ext in ("png", "svg"):
            fig.savefig(self.fig_dir / f"{stem}.{ext}", dpi=110)
        self.plt.close(fig)
        self.made[key] = {"png": f"figures/{stem}.png", "svg": f"figures/{stem}.svg",
                          "caption": caption,
                          "groups": {k: v.as_dict() for k, v in (styles or {}).items()}}

    def write_index(self) -> None:
        atomic_write(self.fig_dir / FIGURES_INDEX, json.dumps(self.made, indent=2))


def compared_axes(rows: Sequence[Mapping], axes: Sequence[str]) -> list[str]:
    """The axes with 2 to MAX_COMPARED labels (error bands, head to head)."""
    return [a for a in axes if 2 <= len(axis_labels(rows, a)[1]) <= MAX_COMPARED]


def _controller_of(rows: Sequence[Mapping], per_row: Sequence, labels: Sequence[str]
                   ) -> dict[str, str]:
    """{label: its flights' controller} when every group flies one controller (a variant
    is drawn in its controller's colour), else {}."""
    found: dict[str, set] = {lab: set() for lab in labels}
    for r, lab in zip(rows, per_row, strict=True):
        if lab in found:
            found[lab].add(r.get("controller"))
    if all(len(c) == 1 and None not in c for c in found.values()):
        return {lab: str(next(iter(c))) for lab, c in found.items()}
    return {}


def _error_figures(rows: list[Mapping], axes: Sequence[str], out: Path, saver) -> None:
    """The position error against time, median and interquartile band per value of each
    compared axis (one figure per axis)."""
    plt = saver.plt
    series = flight_series(out, rows)
    for axis in compared_axes(rows, axes):
        per_row, labels = axis_labels(rows, axis)
        styles = figure_styles(labels, _controller_of(rows, per_row, labels))
        bands = {lab: error_bands([s for s, r in zip(series, per_row, strict=True)
                                   if r == lab]) for lab in labels}
        drawn = {lab: b for lab, b in bands.items() if b is not None}
        if not drawn:
            continue
        fig, ax = plt.subplots(figsize=(6.0, 3.6))
        lows = np.concatenate([b.q25[np.isfinite(b.q25)] for b in drawn.values()])
        highs = np.concatenate([b.q75[np.isfinite(b.q75)] for b in drawn.values()])
        # log scale for errors over more than a decade (mm tracking beside a drift)
        positive = bool(lows.size and lows.min() > 0 and highs.max() > 10 * lows.min())
        for lab, band in drawn.items():
            st = styles[lab]
            ax.fill_between(band.t, band.q25, band.q75, color=st.color, alpha=0.2, lw=0)
            ax.plot(band.t, band.median, color=st.color, linestyle=st.linestyle,
                    marker=st.marker, markevery=max(1, band.t.size // 8), ms=4,
                    label=f"{lab} ({band.flights} flights)")
        if positive:
            ax.set_yscale("log")
        ax.set_xlabel("time since start (s)")
        ax.set_ylabel("position error ||p - p*|| (m)")
        ax.set_title(f"per {axis}: median, band 25-75 %", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        saver.save(fig, f"error_{axis}", f"error_vs_time_{axis.replace('.', '_')}",
                   f"Position error against time per {axis} (median and interquartile "
                   "band over the flights still flying)", {k: styles[k] for k in drawn})


def _figures(rows: list[Mapping], axes: Sequence[str], out: Path, compare: Sequence[str]
             ) -> dict[str, dict]:
    saver = FigureSaver(out / "figures")
    cols = set().union(*(r.keys() for r in rows)) if rows else set()
    _error_figures(rows, compare, out, saver)
    _axis_figures(rows, axes, saver)
    _value_figures(rows, cols, saver)
    saver.write_index()
    return saver.made


def _status_styles(statuses: Sequence[str]) -> dict:
    from decm_mj.recording.styles import Style

    styles = figure_styles([s for s in statuses if s not in STATUS_COLORS])
    fixed = {s: Style(STATUS_COLORS[s], "o", "-") for s in statuses if s in STATUS_COLORS}
    # an unnamed status whose colour a named one has: the next marker (a hatch for bars)
    taken = {st.color for st in fixed.values()}
    out = {}
    for s in statuses:
        if s in fixed:
            out[s] = fixed[s]
        else:
            st = styles[s]
            out[s] = st if st.color not in taken else Style(st.color, "s", "--")
    return out




def _axis_figures(rows: list[Mapping], axes: Sequence[str], saver) -> None:
    """The status counts per value of each axis and the success rate against each numeric
    axis."""
    plt = saver.plt
    statuses = [s for s, _ in Counter(str(r.get("status")) for r in rows).most_common()]
    styles = _status_styles(statuses)
    if axes:
        fig, grid = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.4), squeeze=False)
        for ax, name in zip(grid[0], axes, strict=True):
            labels_per_row, labels = axis_labels(rows, name)
            bottom = np.zeros(len(labels))
            for status in statuses:
                counts = np.array([sum(1 for lab, r in zip(labels_per_row, rows, strict=True)
                                       if lab == label and str(r.get("status")) == status)
                                   for label in labels], dtype=float)
                st = styles[status]
                ax.bar(labels, counts, bottom=bottom, label=status, color=st.color,
                       hatch=HATCHES.get(st.marker, ""), edgecolor="white")
                bottom += counts
            ax.set_xlabel(name + _unit(name))
            ax.set_ylabel("flights")
            ax.tick_params(axis="x", rotation=45, labelsize=7)
        grid[0][0].legend(fontsize=7)
        saver.save(fig, "verdicts", "verdicts_per_axis", "Verdict counts per axis value",
                   styles)
        numeric_axes = [a for a in axes if numeric([r.get(a) for r in rows])]
        if numeric_axes:
            fig, grid = plt.subplots(1, len(numeric_axes), figsize=(4.2 * len(numeric_axes), 3.2),
                                     squeeze=False)
            for ax, name in zip(grid[0], numeric_axes, strict=True):
                labels_per_row, labels = axis_bins([r.get(name) for r in rows], True)
                pairs = list(zip(labels_per_row, rows, strict=True))
                rate = [np.mean([r.get("status") == "ok" for lab, r in pairs if lab == label]
                                or [np.nan]) for label in labels]
                ax.plot(labels, rate, "o-", color="#000000")
                ax.set_ylim(-0.05, 1.05)
                ax.set_xlabel(name + _unit(name))
                ax.set_ylabel("success rate (status ok)")
                ax.tick_params(axis="x", rotation=45, labelsize=7)
            saver.save(fig, "success", "success_rate",
                       "Success rate (status ok) against each numeric axis")


def _value_figures(rows: list[Mapping], cols: set, saver) -> None:
    """The distributions of J and of the final error, the energy-ratio CDF and the
    clearance histogram (each when its column is in the table)."""
    plt = saver.plt
    cost, err = pick(cols, COST), pick(cols, FINAL_ERROR)
    dists = [(c, label) for c, label in ((cost, "cost J (N^2 s + s)"),
                                         (err, "final position error (m)")) if c]
    if dists:
        fig, grid = plt.subplots(1, len(dists), figsize=(4.5 * len(dists), 3.2), squeeze=False)
        for ax, (c, label) in zip(grid[0], dists, strict=True):
            values = finite(r.get(c) for r in rows)
            bins = min(40, max(5, len(values) // 3))
            if values and min(values) > 0 and max(values) > 100 * min(values):
                # errors spanning decades (mm tracking beside a crash): log bins
                ax.hist(values, bins=np.geomspace(min(values), max(values), bins + 1),
                        color="#0072B2")
                ax.set_xscale("log")
            elif values:
                ax.hist(values, bins=bins, color="#0072B2")
            ax.set_xlabel(label)
            ax.set_ylabel("flights")
        saver.save(fig, "distributions", "distributions",
                   "Distributions of the cost J and the final position error")
    ratio = pick(cols, ENERGY_RATIO)
    if ratio:
        values = np.sort(finite(r.get(ratio) for r in rows))
        fig, ax = plt.subplots(figsize=(5, 3.2))
        if values.size:
            ax.step(values, np.arange(1, values.size + 1) / values.size, where="post",
                    color="#0072B2")
            if values.min() > 0:
                ax.set_xscale("log")
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel(f"{ratio} (-, 1 = the bound)")
        ax.set_ylabel("fraction of flights (-)")
        saver.save(fig, "energy", "energy_ratio_cdf",
                   "CDF of the energy-bound ratio (max over the flight)")
    clearance = pick(cols, CLEARANCE)
    if clearance:
        values = finite(r.get(clearance) for r in rows)
        fig, ax = plt.subplots(figsize=(5, 3.2))
        if values:
            ax.hist(values, bins=min(40, max(5, len(values) // 3)), color="#0072B2")
        ax.axvline(0.0, color="#D55E00", lw=0.8)
        ax.set_xlabel("minimum clearance (m; < 0 = contact)")
        ax.set_ylabel("flights")
        saver.save(fig, "clearance", "clearance", "Minimum clearance to the obstacles")


def axis_columns(axes: Sequence[str], rows: Sequence[Mapping], cols: Sequence[str]) -> list[str]:
    """The table columns of the axes: the axis itself, or its flattened fields that vary
    (a dataclass-valued axis such as ``mismatch`` becomes ``mismatch.mass`` ...)."""
    found = []
    for a in axes:
        if a in cols:
            found.append(a)
            continue
        for c in cols:
            if c.startswith(a + ".") and len({repr(r.get(c)) for r in rows}) > 1:
                found.append(c)
    return found


def _axis_sections(rows: list[Mapping], axes: Sequence[str], grid_axes: Sequence[str]
                   ) -> list[str]:
    """The statistics per axis value, per pair of grid axes and the head-to-head tables."""
    shown = [a for a in axes if a != "seed"]
    lines = ["## Per axis", ""]
    if not shown:
        lines += ["No axis but the seed: the statistics above are the campaign's.", ""]
    for a in shown:
        lines += [f"### {a}", "", *stats_lines(rows, [a]), ""]
    crossed = [a for a in grid_axes if a != "seed"]
    pairs = [(a, b) for i, a in enumerate(crossed) for b in crossed[i + 1:]]
    if pairs:
        lines += ["## Per pair of axes", ""]
        for a, b in pairs:
            cells = len(axis_labels(rows, a)[1]) * len(axis_labels(rows, b)[1])
            if cells > MAX_PAIR_GROUPS:
                lines += [f"### {a} x {b}", "", f"Not shown: {cells} groups, more than "
                          f"{MAX_PAIR_GROUPS} (the table `results.parquet` has every flight).",
                          ""]
                continue
            lines += [f"### {a} x {b}", "", *stats_lines(rows, [a, b]), ""]
    compared = compared_axes(rows, crossed)
    lines += ["## Head to head", ""]
    if not compared:
        lines += ["No grid axis of 2 to 8 values: no paired comparison.", ""]
    for a in compared:
        others = [c for c in axes if c != a]
        lines += [f"### {a}", "",
                  f"Flights paired when equal on {', '.join(others) or 'every setting'}; a "
                  "win is the smaller final position error.", "",
                  *head_to_head_lines(rows, a, others), ""]
    return lines


def write_report(out_dir: str | os.PathLike, table, axes: Sequence[str], *,
                 title: str = "campaign", description: str = "",
                 grid_axes: Sequence[str] | None = None) -> Path:
    """Write ``DIR/README.md`` and its figures from the results table; ``axes``: the
    campaign's axes, ``grid_axes``: those the grid crosses (default: all); returns the
    path."""
    out = Path(out_dir)
    rows = table.to_pylist()
    cols = list(table.column_names)
    grid_axes = axis_columns(axes if grid_axes is None else grid_axes, rows, cols)
    axes = axis_columns(axes, rows, cols)
    # a seed is an identifier, not a physical axis: its values are not plotted
    plotted = [a for a in axes if a != "seed"]
    made = _figures(rows, plotted, out, [a for a in grid_axes if a != "seed"])
    lines = [f"# Campaign: {title}", ""]
    if description:
        lines += [description, ""]
    verdicts = Counter(str(r.get("status")) for r in rows)
    not_run = sum(1 for r in rows if not r.get("flown"))
    lines += [f"{len(rows)} flights ({not_run} could not be run); axes: "
              f"{', '.join(axes) or '-'}. Verdicts: "
              + ", ".join(f"{k} {v}" for k, v in verdicts.most_common()) + ".", "",
              "The table: `results.parquet` / `results.csv` (one row per flight); each "
              "flight's files: `runs/<address>/` (its position-error series: "
              "`error_series.json`).", "", "## Statistics", ""]
    groups = {"all": rows}
    for status in verdicts:
        groups[f"status {status}"] = [r for r in rows if str(r.get("status")) == status]
    lines += [*stats_table(groups), ""]
    lines += _axis_sections(rows, axes, grid_axes)
    lines += ["## Figures", "", "Each figure as PNG (shown) and SVG (linked); their groups' "
              f"colours and markers: `figures/{FIGURES_INDEX}`.", ""]
    fixed = {"verdicts": "Verdict counts per axis value",
             "success": "Success rate (status ok) against each numeric axis",
             "distributions": "Distributions of the cost J and the final position error",
             "energy": "CDF of the energy-bound ratio (max over the flight)",
             "clearance": "Minimum clearance to the obstacles"}
    for key, fig in made.items():
        if key.startswith("error_"):
            lines += _figure_lines(fig)
    if not any(k.startswith("error_") for k in made):
        lines += ["Position error against time: not drawn (no grid axis of 2 to "
                  f"{MAX_COMPARED} values, or no flight with an error series).", ""]
    for key, caption in fixed.items():
        if key in made:
            lines += _figure_lines(made[key])
        else:
            lines += [f"{caption}: not drawn (no such column or axis in this campaign).", ""]
    err = pick(cols, FINAL_ERROR)
    lines += ["## The five worst flights", "",
              "| # | status | " + " | ".join(axes) + f" | {err or 'final error'} | files |",
              "|---|---|" + "---|" * len(axes) + "---|---|"]
    for r in worst_flights(rows, WORST_FLIGHTS):
        rec = r.get("recording")
        link = (f"[recording]({rec})" if rec else f"[{r.get('directory')}]({r.get('directory')})"
                " (not recorded)")
        if r.get("error"):
            link += " error: " + str(r["error"]).splitlines()[0][:80].replace("|", "/")
        lines.append(f"| {r.get('index')} | {r.get('status')} | "
                     + " | ".join(_fmt(r.get(a)) for a in axes)
                     + f" | {_fmt(r.get(err)) if err else '-'} | {link} |")
    path = out / "README.md"
    atomic_write(path, "\n".join(lines) + "\n")
    return path


def _figure_lines(fig: Mapping) -> list[str]:
    return [f"{fig['caption']} ([SVG]({fig['svg']})):", "",
            f"![{fig['caption']}]({fig['png']})", ""]


def report_figures(out_dir: str | os.PathLike) -> dict[str, dict]:
    """The figures a report lists (``figures/figures.json``: {key: {png, svg, caption,
    groups}}); {} when it has none."""
    try:
        return json.loads((Path(out_dir) / "figures" / FIGURES_INDEX).read_text())
    except (OSError, ValueError):
        return {}


__all__ = ["FIGURES_INDEX", "MAX_CATEGORIES", "WORST_FLIGHTS", "FigureSaver", "compared_axes",
           "group_stats", "pick", "report_figures", "stats_table", "worst_flights",
           "write_report"]
