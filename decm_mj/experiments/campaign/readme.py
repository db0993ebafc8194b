"""The report of a campaign: ``DIR/README.md`` with PNG figures under ``DIR/figures/``.

Figures (matplotlib, Agg): verdict counts per value of each axis, success rate (status
"ok") against each numeric axis (binned when it has many values), the distributions of the
cost J and of the final position error, the CDF of the energy-bound ratio, a histogram of
the minimum clearance; then a table of statistics per verdict group and the five worst
flights (not "ok" first, then the largest final error) with links to their recordings.

Columns are found by name in the results table; a column the summary does not have
(yet) is skipped with a note, never an error. :func:`group_stats` is the statistics block
the reliability documents use (flights, verdict counts, median and p95 final error,
energy-ratio percentiles, the share with the certificate held, contacts).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from decm_mj.experiments.store.table import finite
from decm_mj.fileio import atomic_write

#: Candidate column names, first present wins.
COST = ("cost_J",)
FINAL_ERROR = ("final_position_error_m", "final_error_m")
ENERGY_RATIO = ("energy_bound_ratio_max", "certificate.energy_bound_ratio_max")
CLEARANCE = ("min_clearance_m", "clearance_min_m")
HELD = ("certificate.held", "certificate_held")
UNEXPLAINED = "certificate.conclusion.unexplained_episodes"
MAX_CATEGORIES = 12
#: How many of the worst flights the report lists (and the engine records).
WORST_FLIGHTS = 5


def pick(columns: Sequence[str], candidates: Sequence[str]) -> str | None:
    return next((c for c in candidates if c in columns), None)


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
    helds = [r.get(held) for r in rows if held and isinstance(r.get(held), bool)]
    unexplained = [r.get(UNEXPLAINED) for r in rows if isinstance(r.get(UNEXPLAINED), int)]
    collided = [r.get("collided") for r in rows if isinstance(r.get("collided"), bool)]
    return {
        "flights": len(rows),
        "verdicts": dict(Counter(str(r.get("status")) for r in rows).most_common()),
        "final_error_median_m": _pct(errors, 50), "final_error_p95_m": _pct(errors, 95),
        "energy_ratio_p50": _pct(ratios, 50), "energy_ratio_p95": _pct(ratios, 95),
        "energy_ratio_max": max(ratios) if ratios else None,
        "certificate_held_share": (sum(helds) / len(helds)) if helds else None,
        "certificate_counts": ({"held": sum(helds), "violated": len(helds) - sum(helds),
                                "not_applicable": len(rows) - len(helds)} if held else None),
        "unexplained_episodes": sum(unexplained) if unexplained else None,
        "collided": sum(collided) if collided else None,
    }


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}" if abs(value) < 1e4 else f"{value:.3e}"
    return str(value)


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


def _numeric(values) -> bool:
    present = [v for v in values if v is not None]
    return bool(present) and all(isinstance(v, int | float) and not isinstance(v, bool)
                                 for v in present)


def _axis_bins(values: list, numeric: bool) -> tuple[list, list[str]]:
    """(a label per row, the ordered labels): distinct values, or 8 bins of a numeric axis
    with more than MAX_CATEGORIES values."""
    distinct = sorted({v for v in values if v is not None}, key=lambda v: (str(type(v)), v))
    if not numeric or len(distinct) <= MAX_CATEGORIES:
        labels = [_fmt(v) for v in distinct]
        return [_fmt(v) for v in values], labels
    edges = np.linspace(min(distinct), max(distinct), 9)
    labels = [f"{_fmt(edges[i])}-{_fmt(edges[i + 1])}" for i in range(8)]
    idx = [None if v is None else min(int(np.searchsorted(edges, v, side="right")) - 1, 7)
           for v in values]
    return [None if i is None else labels[i] for i in idx], labels


def _figures(rows: list[Mapping], axes: Sequence[str], fig_dir: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    made: dict[str, str] = {}

    def save(fig, key: str, filename: str) -> None:
        fig.tight_layout()
        fig.savefig(fig_dir / filename, dpi=110)
        plt.close(fig)
        made[key] = f"figures/{filename}"
    cols = set().union(*(r.keys() for r in rows)) if rows else set()
    _axis_figures(rows, axes, plt, save)
    _value_figures(rows, cols, plt, save)
    return made


def _axis_figures(rows: list[Mapping], axes: Sequence[str], plt, save) -> None:
    """The status counts per value of each axis and the success rate against each numeric
    axis."""
    statuses = [s for s, _ in Counter(str(r.get("status")) for r in rows).most_common()]
    if axes:
        fig, grid = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.4), squeeze=False)
        for ax, name in zip(grid[0], axes, strict=True):
            values = [r.get(name) for r in rows]
            labels_per_row, labels = _axis_bins(values, _numeric(values))
            bottom = np.zeros(len(labels))
            for status in statuses:
                counts = np.array([sum(1 for lab, r in zip(labels_per_row, rows, strict=True)
                                       if lab == label and str(r.get("status")) == status)
                                   for label in labels], dtype=float)
                ax.bar(labels, counts, bottom=bottom, label=status)
                bottom += counts
            ax.set_title(name)
            ax.set_ylabel("flights")
            ax.tick_params(axis="x", rotation=45, labelsize=7)
        grid[0][0].legend(fontsize=7)
        save(fig, "verdicts", "verdicts_per_axis.png")
        numeric_axes = [a for a in axes if _numeric([r.get(a) for r in rows])]
        if numeric_axes:
            fig, grid = plt.subplots(1, len(numeric_axes), figsize=(4.2 * len(numeric_axes), 3.2),
                                     squeeze=False)
            for ax, name in zip(grid[0], numeric_axes, strict=True):
                values = [r.get(name) for r in rows]
                labels_per_row, labels = _axis_bins(values, True)
                pairs = list(zip(labels_per_row, rows, strict=True))
                rate = [np.mean([r.get("status") == "ok" for lab, r in pairs if lab == label]
                                or [np.nan]) for label in labels]
                ax.plot(labels, rate, "o-")
                ax.set_ylim(-0.05, 1.05)
                ax.set_title(name)
                ax.set_ylabel("success rate (ok)")
                ax.tick_params(axis="x", rotation=45, labelsize=7)
            save(fig, "success", "success_rate.png")


def _value_figures(rows: list[Mapping], cols: set, plt, save) -> None:
    """The distributions of J and of the final error, the energy-ratio CDF and the
    clearance histogram (each when its column is in the table)."""
    cost, err = pick(cols, COST), pick(cols, FINAL_ERROR)
    dists = [(c, label) for c, label in ((cost, "cost J"), (err, "final position error (m)")) if c]
    if dists:
        fig, grid = plt.subplots(1, len(dists), figsize=(4.5 * len(dists), 3.2), squeeze=False)
        for ax, (c, label) in zip(grid[0], dists, strict=True):
            values = finite(r.get(c) for r in rows)
            bins = min(40, max(5, len(values) // 3))
            if values and min(values) > 0 and max(values) > 100 * min(values):
                # errors spanning decades (mm tracking beside a crash): log bins
                ax.hist(values, bins=np.geomspace(min(values), max(values), bins + 1))
                ax.set_xscale("log")
            elif values:
                ax.hist(values, bins=bins)
            ax.set_xlabel(label)
            ax.set_ylabel("flights")
        save(fig, "distributions", "distributions.png")
    ratio = pick(cols, ENERGY_RATIO)
    if ratio:
        values = np.sort(finite(r.get(ratio) for r in rows))
        fig, ax = plt.subplots(figsize=(5, 3.2))
        if values.size:
            ax.step(values, np.arange(1, values.size + 1) / values.size, where="post")
            if values.min() > 0:
                ax.set_xscale("log")
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel(f"{ratio} (1 = the bound)")
        ax.set_ylabel("fraction of flights")
        save(fig, "energy", "energy_ratio_cdf.png")
    clearance = pick(cols, CLEARANCE)
    if clearance:
        values = finite(r.get(clearance) for r in rows)
        fig, ax = plt.subplots(figsize=(5, 3.2))
        if values:
            ax.hist(values, bins=min(40, max(5, len(values) // 3)))
        ax.axvline(0.0, color="r", lw=0.8)
        ax.set_xlabel("minimum clearance (m; < 0 = contact)")
        ax.set_ylabel("flights")
        save(fig, "clearance", "clearance.png")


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


def write_report(out_dir: str | os.PathLike, table, axes: Sequence[str], *,
                 title: str = "campaign", description: str = "") -> Path:
    """Write ``DIR/README.md`` and its figures from the results table; returns the path."""
    out = Path(out_dir)
    rows = table.to_pylist()
    cols = list(table.column_names)
    axes = axis_columns(axes, rows, cols)
    # a seed is an identifier, not a physical axis: its values are not plotted
    made = _figures(rows, [a for a in axes if a != "seed"], out / "figures")
    lines = [f"# Campaign: {title}", ""]
    if description:
        lines += [description, ""]
    verdicts = Counter(str(r.get("status")) for r in rows)
    not_run = sum(1 for r in rows if not r.get("flown"))
    lines += [f"{len(rows)} flights ({not_run} could not be run); axes: "
              f"{', '.join(axes) or '-'}. Verdicts: "
              + ", ".join(f"{k} {v}" for k, v in verdicts.most_common()) + ".", "",
              "The table: `results.parquet` / `results.csv` (one row per flight); each "
              "flight's files: `runs/<address>/`.", "", "## Statistics", ""]
    groups = {"all": rows}
    for status in verdicts:
        groups[f"status {status}"] = [r for r in rows if str(r.get("status")) == status]
    lines += [*stats_table(groups), ""]
    captions = {"verdicts": "Verdict counts per axis value",
                "success": "Success rate (status ok) against each numeric axis",
                "distributions": "Distributions of the cost J and the final position error",
                "energy": "CDF of the energy-bound ratio (max over the flight)",
                "clearance": "Minimum clearance to the obstacles"}
    lines += ["## Figures", ""]
    for key, caption in captions.items():
        if key in made:
            lines += [f"{caption}:", "", f"![{caption}]({made[key]})", ""]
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


__all__ = ["WORST_FLIGHTS", "group_stats", "pick", "stats_table", "worst_flights", "write_report"]
