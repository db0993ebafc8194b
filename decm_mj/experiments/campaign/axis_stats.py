"""A campaign's statistics per axis value, per pair of axes, and head to head.

* :func:`axis_labels`: each row's label on an axis (its value; 8 bins of a numeric axis
  with more than :data:`MAX_CATEGORIES` values);
* :func:`axis_stats`: one set of statistics per group (:func:`group_summary`): flights,
  verdicts, the success rate (status "ok") with its 95 % Wilson score interval
  (:func:`wilson_interval`), the final error and the maximum error after 4 s (median and
  p95), the cost J (median), the minimum clearance (median and minimum), the certificate's
  held / violated / not-applicable counts with their reason codes;
* :func:`head_to_head`: paired flights, the same on every axis but one (the same task,
  seed and drawn values), compared on their final error per pair of that axis's values:
  wins, losses, ties, the median paired difference.

Rows are the results table's rows (dicts); a column the table does not have is shown as
"-", never an error.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from itertools import combinations

import numpy as np

from decm_mj.experiments.store.table import finite

#: Candidate column names, first present wins.
COST = ("cost_J",)
FINAL_ERROR = ("final_position_error_m", "final_error_m")
SETTLED_ERROR = ("max_position_error_after_4s_m",)
CLEARANCE = ("min_clearance_m", "clearance_min_m")
HELD = ("certificate.held", "certificate_held")
REASON = ("certificate.reason_code",)
#: An axis with more numeric values than this is binned (8 bins).
MAX_CATEGORIES = 12
#: The two-sided 95 % quantile of the standard normal distribution.
Z95 = 1.959963984540054


def pick(columns, candidates: Sequence[str]) -> str | None:
    return next((c for c in candidates if c in columns), None)


def fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}" if abs(value) < 1e4 else f"{value:.3e}"
    return str(value)


def numeric(values) -> bool:
    present = [v for v in values if v is not None]
    return bool(present) and all(isinstance(v, int | float) and not isinstance(v, bool)
                                 for v in present)


def axis_bins(values: list, is_numeric: bool) -> tuple[list, list[str]]:
    """(a label per row, the ordered labels): distinct values, or 8 bins of a numeric axis
    with more than MAX_CATEGORIES values."""
    distinct = sorted({v for v in values if v is not None}, key=lambda v: (str(type(v)), v))
    if not is_numeric or len(distinct) <= MAX_CATEGORIES:
        return [fmt(v) for v in values], [fmt(v) for v in distinct]
    edges = np.linspace(min(distinct), max(distinct), 9)
    labels = [f"{fmt(edges[i])}-{fmt(edges[i + 1])}" for i in range(8)]
    idx = [None if v is None else min(int(np.searchsorted(edges, v, side="right")) - 1, 7)
           for v in values]
    return [None if i is None else labels[i] for i in idx], labels


def axis_labels(rows: Sequence[Mapping], axis: str) -> tuple[list, list[str]]:
    """Each row's label on ``axis`` and the axis's labels in order (for a string axis the
    order the rows first show them, sorted for a numeric one; a null value is "none")."""
    values = [r.get(axis) for r in rows]
    if numeric(values):
        per_row, labels = axis_bins(values, True)
    else:
        per_row = [fmt(v) for v in values]
        labels = list(dict.fromkeys(v for v, raw in zip(per_row, values, strict=True)
                                    if raw is not None))
    if any(v is None for v in values):  # a setting given as "none": a group of its own
        per_row = ["none" if raw is None else lab
                   for lab, raw in zip(per_row, values, strict=True)]
        labels = [*labels, "none"]
    return per_row, labels


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion, (lo, hi) in [0, 1]; (0, 1) for
    n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..{n}, got {successes}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # exact at the ends (the rounding of centre -/+ half would leave 1e-16 off)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def _pct(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def certificate_counts(helds: Sequence) -> dict[str, int]:
    """{held, violated, not_applicable}: the flights whose ``certificate.held`` is true,
    false, or anything else (null, or no certificate: a flight that did not fly)."""
    return {"held": sum(h is True for h in helds), "violated": sum(h is False for h in helds),
            "not_applicable": sum(not isinstance(h, bool) for h in helds)}


def group_summary(rows: Sequence[Mapping]) -> dict:
    """The statistics of a group of rows (module docstring); None where no row has the
    value."""
    cols = set().union(*(r.keys() for r in rows)) if rows else set()

    def values(candidates):
        col = pick(cols, candidates)
        return finite(r.get(col) for r in rows) if col else []

    ok = sum(1 for r in rows if r.get("status") == "ok")
    err, settled, cost, clearance = (values(FINAL_ERROR), values(SETTLED_ERROR), values(COST),
                                     values(CLEARANCE))
    held_col, reason_col = pick(cols, HELD), pick(cols, REASON)
    certificate = None
    if held_col:
        helds = [r.get(held_col) for r in rows]
        reasons = Counter(str(r.get(reason_col)) for r, h in zip(rows, helds, strict=True)
                          if h is not True and reason_col and r.get(reason_col) is not None)
        certificate = {**certificate_counts(helds), "reasons": dict(reasons.most_common())}
    return {"flights": len(rows),
            "verdicts": dict(Counter(str(r.get("status")) for r in rows).most_common()),
            "ok": ok, "success_rate": ok / len(rows) if rows else None,
            "success_ci95": wilson_interval(ok, len(rows)) if rows else None,
            "final_error_median_m": _pct(err, 50), "final_error_p95_m": _pct(err, 95),
            "settled_error_median_m": _pct(settled, 50),
            "settled_error_p95_m": _pct(settled, 95),
            "cost_median": _pct(cost, 50),
            "clearance_median_m": _pct(clearance, 50),
            "clearance_min_m": min(clearance) if clearance else None,
            "certificate": certificate}


STATS_HEADER = ("| {head} | flights | verdicts | success (ok) [95 % CI] | final error median / "
                "p95 (m) | max error after 4 s median / p95 (m) | cost J median | min "
                "clearance median / min (m) | certificate held / violated / n/a (reason "
                "codes) |")


def stats_line(label: str, s: Mapping) -> str:
    """One Markdown row of :func:`group_summary`."""
    verdicts = ", ".join(f"{k} {v}" for k, v in s["verdicts"].items())
    success = "-"
    if s["success_rate"] is not None:
        lo, hi = s["success_ci95"]
        success = f"{s['ok']}/{s['flights']} = {s['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]"
    c = s["certificate"]
    cert = "-"
    if c is not None:
        cert = f"{c['held']} / {c['violated']} / {c['not_applicable']}"
        if c["reasons"]:
            cert += " (" + ", ".join(f"{k} {v}" for k, v in c["reasons"].items()) + ")"
    return (f"| {label} | {s['flights']} | {verdicts} | {success} | "
            f"{fmt(s['final_error_median_m'])} / {fmt(s['final_error_p95_m'])} | "
            f"{fmt(s['settled_error_median_m'])} / {fmt(s['settled_error_p95_m'])} | "
            f"{fmt(s['cost_median'])} | {fmt(s['clearance_median_m'])} / "
            f"{fmt(s['clearance_min_m'])} | {cert} |")


def axis_groups(rows: Sequence[Mapping], axes: Sequence[str]) -> dict[tuple, list[Mapping]]:
    """{(label on each axis, ...): rows} in the axes' label order (empty groups left out)."""
    per_axis = [axis_labels(rows, a) for a in axes]
    keys = [tuple(labels[0][i] for labels in per_axis) for i in range(len(rows))]
    groups: dict[tuple, list[Mapping]] = {}
    for combo in _product([labels[1] for labels in per_axis]):
        members = [r for r, k in zip(rows, keys, strict=True) if k == combo]
        if members:
            groups[combo] = members
    return groups


def _product(lists: Sequence[Sequence]) -> list[tuple]:
    out: list[tuple] = [()]
    for values in lists:
        out = [(*o, v) for o in out for v in values]
    return out


def stats_lines(rows: Sequence[Mapping], axes: Sequence[str]) -> list[str]:
    """The Markdown table of :func:`group_summary` per group of ``axes`` (one axis, or a
    pair: the label "a x b")."""
    lines = [STATS_HEADER.format(head=" x ".join(axes)), "|---" * 9 + "|"]
    for key, members in axis_groups(rows, axes).items():
        lines.append(stats_line(" x ".join(key), group_summary(members)))
    return lines


def head_to_head(rows: Sequence[Mapping], axis: str, pair_on: Sequence[str]) -> list[dict]:
    """Per pair (a, b) of ``axis``'s values: the flights paired (equal on every column of
    ``pair_on``, both with a finite final error), a's wins (a smaller final error), losses,
    ties and the median of (a's - b's final error) in m (None without pairs)."""
    cols = set().union(*(r.keys() for r in rows)) if rows else set()
    err = pick(cols, FINAL_ERROR)
    per_row, labels = axis_labels(rows, axis)
    by_key: dict[tuple, dict[str, float]] = {}
    for r, label in zip(rows, per_row, strict=True):
        e = r.get(err) if err else None
        if label is None or not (isinstance(e, int | float) and not isinstance(e, bool)
                                 and math.isfinite(e)):
            continue
        key = tuple(repr(r.get(c)) for c in pair_on)
        by_key.setdefault(key, {})[label] = float(e)
    out = []
    for a, b in combinations(labels, 2):
        diffs = [v[a] - v[b] for v in by_key.values() if a in v and b in v]
        out.append({"a": a, "b": b, "pairs": len(diffs),
                    "wins": sum(d < 0 for d in diffs), "losses": sum(d > 0 for d in diffs),
                    "ties": sum(d == 0 for d in diffs),
                    "median_difference_m": float(np.median(diffs)) if diffs else None})
    return out


def head_to_head_lines(rows: Sequence[Mapping], axis: str, pair_on: Sequence[str]
                       ) -> list[str]:
    """The Markdown table of :func:`head_to_head`."""
    lines = [f"| {axis}: a vs b | paired flights | a wins / losses / ties (final error) | "
             "median of a - b (m) |", "|---|---|---|---|"]
    for h in head_to_head(rows, axis, pair_on):
        lines.append(f"| {h['a']} vs {h['b']} | {h['pairs']} | {h['wins']} / {h['losses']} "
                     f"/ {h['ties']} | {fmt(h['median_difference_m'])} |")
    return lines


__all__ = ["MAX_CATEGORIES", "Z95", "axis_bins", "axis_groups", "axis_labels",
           "certificate_counts", "fmt",
           "group_summary", "head_to_head", "head_to_head_lines", "numeric", "pick",
           "stats_line", "stats_lines", "wilson_interval"]
