"""The campaign report's pieces on synthetic rows (no flight): the Wilson interval, the
statistics per axis and per pair of axes, head to head, the downsampled error series and
its bands, the figures' colours and markers, and the whole report: every figure it lists
exists as PNG and SVG, and no two groups of a figure share colour and marker."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from decm_mj.experiments.campaign.axis_stats import (
    Z95,
    axis_groups,
    group_summary,
    head_to_head,
    stats_lines,
    wilson_interval,
)
from decm_mj.experiments.campaign.error_bands import error_bands
from decm_mj.experiments.campaign.readme import report_figures, write_report
from decm_mj.experiments.error_series import (
    ERROR_SERIES,
    SERIES_DT_S,
    downsample,
    read_series,
    series_bytes,
)
from decm_mj.experiments.store.table import build_table
from decm_mj.recording.styles import (
    NAMED_COLORS,
    OKABE_ITO,
    PALETTE,
    color_of,
    figure_styles,
)


# ------------------------------------------------------------------ Wilson interval
@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (1, 3), (47, 50), (500, 1000)])
def test_wilson_bounds_solve_the_score_equation(k, n):
    """Each bound p solves (p_hat - p)^2 = z^2 p (1 - p) / n (the score test at 95 %), or is
    0 / 1 at the ends; the interval holds p_hat."""
    lo, hi = wilson_interval(k, n)
    p_hat = k / n
    assert 0.0 <= lo <= p_hat <= hi <= 1.0
    for p in (lo, hi):
        residual = (p_hat - p) ** 2 - Z95 ** 2 * p * (1 - p) / n
        assert abs(residual) < 1e-12
    assert (lo == 0.0) == (k == 0) and (hi == 1.0) == (k == n)


def test_wilson_interval_narrows_with_n_and_rejects_bad_counts():
    widths = [np.subtract(*wilson_interval(n // 2, n)[::-1]) for n in (10, 100, 1000)]
    assert widths[0] > widths[1] > widths[2]
    # at p_hat = 1/2 the half width is the normal approximation's z sqrt(1 / (4 n)) times
    # (1 + z^2 / n)^(-1/2): it tends to it as n grows
    for n, width in zip((10, 100, 1000), widths, strict=True):
        normal = Z95 * math.sqrt(0.25 / n)
        assert width / 2 == pytest.approx(normal / math.sqrt(1 + Z95 ** 2 / n), rel=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match=r"successes must be in 0\.\.4, got 5"):
        wilson_interval(5, 4)


# ------------------------------------------------------------------ synthetic campaign
CONTROLLERS = ("de-ccm-cancel", "tracker")
TASKS = ("task1", "task2")
SEEDS = (0, 1, 2)


def _final_error(variant: str, task: str, seed: int) -> float:
    """The tracker's error is 10x the cancel law's, except on task2 seed 2 (a loss)."""
    base = 0.001 * (1 + seed) * (2 if task == "task2" else 1)
    if variant == "tracker":
        return base * (0.5 if (task, seed) == ("task2", 2) else 10.0)
    return base


def _rows() -> list[dict]:
    rows = []
    for i, (v, task, seed) in enumerate((v, t, s) for v in CONTROLLERS for t in TASKS
                                        for s in SEEDS):
        crashed = v == "tracker" and task == "task1" and seed == 0
        rows.append({
            "index": i, "name": None, "variant": v, "flight": f"{i:064x}",
            "status": "crashed" if crashed else "ok", "flown": True, "error": None,
            "directory": f"runs/{i:016x}", "task": task, "seed": seed,
            "controller": "de-ccm" if v == "de-ccm-cancel" else "fixture:make",
            "final_position_error_m": _final_error(v, task, seed),
            "max_position_error_after_4s_m": None, "cost_J": 10.0 + i,
            "min_clearance_m": 0.5 - 0.01 * i,
            "certificate.held": (seed != 1) if v == "de-ccm-cancel" else None,
            "certificate.reason_code": ("held" if seed != 1 else "conclusion_violated")
            if v == "de-ccm-cancel" else "no_rate",
        })
    return rows


def test_group_summary_counts_and_quantiles():
    rows = _rows()
    tracker = [r for r in rows if r["variant"] == "tracker"]
    s = group_summary(tracker)
    assert s["flights"] == 6 and s["verdicts"] == {"ok": 5, "crashed": 1}
    assert s["ok"] == 5 and s["success_ci95"] == wilson_interval(5, 6)
    errors = [r["final_position_error_m"] for r in tracker]
    assert s["final_error_median_m"] == pytest.approx(float(np.median(errors)))
    assert s["final_error_p95_m"] == pytest.approx(float(np.percentile(errors, 95)))
    assert s["settled_error_median_m"] is None  # the flights are shorter than 4 s
    assert s["clearance_min_m"] == pytest.approx(min(r["min_clearance_m"] for r in tracker))
    assert s["certificate"] == {"held": 0, "violated": 0, "not_applicable": 6,
                                "reasons": {"no_rate": 6}}
    cancel = group_summary([r for r in rows if r["variant"] == "de-ccm-cancel"])
    assert cancel["certificate"] == {"held": 4, "violated": 2, "not_applicable": 0,
                                     "reasons": {"conclusion_violated": 2}}


def test_groups_per_axis_and_pair_of_axes():
    rows = _rows()
    groups = axis_groups(rows, ["variant", "task"])
    assert list(groups) == [(v, t) for v in CONTROLLERS for t in TASKS]
    assert all(len(g) == len(SEEDS) for g in groups.values())
    lines = stats_lines(rows, ["variant"])
    assert len(lines) == 2 + len(CONTROLLERS)
    assert lines[3].startswith("| tracker | 6 | ok 5, crashed 1 | 5/6 = 0.83 [")
    assert "0 / 0 / 6 (no_rate 6)" in lines[3]
    pair = stats_lines(rows, ["variant", "task"])
    assert len(pair) == 2 + 4 and pair[2].startswith("| de-ccm-cancel x task1 | 3 |")


def test_head_to_head_pairs_same_task_and_seed():
    rows = _rows()
    (h,) = head_to_head(rows, "variant", ["task", "seed"])
    assert (h["a"], h["b"], h["pairs"]) == ("de-ccm-cancel", "tracker", 6)
    assert (h["wins"], h["losses"], h["ties"]) == (5, 1, 0)
    diffs = [_final_error("de-ccm-cancel", t, s) - _final_error("tracker", t, s)
             for t in TASKS for s in SEEDS]
    assert h["median_difference_m"] == pytest.approx(float(np.median(diffs)))
    # flights that differ in another axis are not paired
    rows[0]["seed"] = 99
    (h,) = head_to_head(rows, "variant", ["task", "seed"])
    assert h["pairs"] == 5


# ------------------------------------------------------------------ error series and bands
def _rollout(t, err_x):
    x = np.zeros((t.size, 6))
    x[:, 0] = err_x
    return SimpleNamespace(t=t, x=x, x_ref=np.zeros_like(x))


def test_downsample_keeps_the_samples_at_each_multiple_and_the_last():
    t = 3.0 + np.arange(0, 516) * 0.002  # logged every 2 ms from t0 = 3 s, to 1.03 s
    err = np.linspace(0.0, 1.0, t.size)
    data = json.loads(series_bytes(_rollout(t, err)))
    kept_t = np.asarray(data["t_s"])
    assert data["dt_s"] == SERIES_DT_S
    expected = np.append(np.arange(0, 11) * 0.1, 1.03)
    assert np.allclose(kept_t, expected, atol=1e-9)
    # each kept value is the logged error at that sample, not an interpolation
    idx = np.rint(expected / 0.002).astype(int)
    assert np.array_equal(np.asarray(data["position_error_m"]), err[idx])
    assert len(series_bytes(_rollout(t, err))) < 2000  # a few hundred bytes per second
    with pytest.raises(ValueError, match="spacing must be a finite number > 0 s, got 0"):
        downsample(t, err, 0)


def test_series_file_round_trip_writes_a_blown_up_error_as_null(tmp_path):
    t = np.arange(0, 26) * 0.02
    err = t.copy()
    err[-1] = np.inf  # the last state blew up
    blob = series_bytes(_rollout(t, err))
    assert json.loads(blob)["position_error_m"][-1] is None
    (tmp_path / ERROR_SERIES).write_bytes(blob)
    kept_t, kept = read_series(tmp_path / ERROR_SERIES)
    assert np.allclose(kept_t, [0, 0.1, 0.2, 0.3, 0.4, 0.5]) and np.isnan(kept[-1])
    assert np.array_equal(kept[:-1], err[[0, 5, 10, 15, 20]])
    assert read_series(tmp_path / "missing.json") is None
    (tmp_path / "bad.json").write_text('{"t_s": [0, 1], "position_error_m": [0]}')
    assert read_series(tmp_path / "bad.json") is None


def test_error_bands_are_the_quartiles_over_the_flights_still_flying():
    grid = np.arange(0, 11) * 0.1
    series = [(grid, 0.1 * k + grid) for k in range(4)]  # 4 flights, offsets 0..0.3 m
    series.append((grid[:6], np.full(6, 5.0)))  # a fifth that ends at 0.5 s
    series.append(None)  # a flight without a series
    band = error_bands(series)
    assert band.flights == 5 and np.allclose(band.t, grid)
    assert list(band.count) == [5] * 6 + [4] * 5
    late = np.vstack([s[1] for s in series[:4]])
    assert np.allclose(band.median[6:], np.percentile(late, 50, axis=0)[6:])
    assert np.allclose(band.q25[6:], np.percentile(late, 25, axis=0)[6:])
    early = np.vstack([*late[:, :6], np.full(6, 5.0)])
    assert np.allclose(band.q75[:6], np.percentile(early, 75, axis=0))
    assert error_bands([None]) is None


# ------------------------------------------------------------------ styles
def test_styles_are_okabe_ito_stable_by_name_and_distinct_per_figure():
    assert set(PALETTE) == set(OKABE_ITO.values()) and len(PALETTE) == 8
    assert color_of("de-ccm") == NAMED_COLORS["de-ccm"] == OKABE_ITO["blue"]
    assert color_of("my_pkg:make") == color_of("my_pkg:make") in PALETTE
    names = [f"plugin-{i}" for i in range(30)] + list(NAMED_COLORS)
    styles = figure_styles(names)
    assert styles == figure_styles(names)  # deterministic
    pairs = [(s.color, s.marker) for s in styles.values()]
    assert len(set(pairs)) == len(names)
    # the fixed colours hold in any figure, however many other names it has
    assert all(styles[n].color == c for n, c in NAMED_COLORS.items())
    # up to eight groups: eight distinct colours, each drawn with the first marker
    for k in range(1, 9):
        few = figure_styles(names[:k])
        assert len({s.color for s in few.values()}) == k
        assert {s.marker for s in few.values()} == {"o"}
    # a name keeps its own colour in a figure where no other group has it
    lone = next(n for n in names[:30] if color_of(n) != NAMED_COLORS["de-ccm"])
    assert figure_styles(["de-ccm", lone])[lone].color == color_of(lone)
    # a group drawn in another name's colour: a variant in its controller's
    mapped = figure_styles(["fast", "slow"], {"fast": "de-ccm", "slow": "de-ccm"})
    assert mapped["fast"].color == OKABE_ITO["blue"] != mapped["slow"].color


# ------------------------------------------------------------------ the whole report
def _write_series(out: Path, rows: list[dict]) -> None:
    grid = np.arange(0, 6) * 0.1
    for r in rows:
        folder = out / r["directory"]
        folder.mkdir(parents=True)
        scale = r["final_position_error_m"]
        (folder / ERROR_SERIES).write_bytes(series_bytes(_rollout(
            3.0 + grid, scale * (1 + np.exp(-grid)))))


def figure_files_check(out: Path, readme: str) -> dict:
    """Every figure the README shows or links exists as PNG and SVG, the index lists the same
    ones, and no two groups of one figure share colour and marker; returns the index."""
    shown = set(re.findall(r"\]\((figures/[^)]+)\)", readme))
    index = report_figures(out)
    assert index, "the report lists no figures"
    listed = {f[k] for f in index.values() for k in ("png", "svg")}
    assert shown == listed
    for fig in index.values():
        assert (out / fig["png"]).read_bytes()[:4] == b"\x89PNG"
        assert b"<svg" in (out / fig["svg"]).read_bytes()[:2000]
        styles = [(g["color"], g["marker"]) for g in fig["groups"].values()]
        assert len(set(styles)) == len(styles), fig
    return index


def test_report_has_axes_pairs_head_to_head_and_error_bands(tmp_path):
    rows = _rows()
    _write_series(tmp_path, rows)
    write_report(tmp_path, build_table(rows), ["variant", "task", "seed"], title="synthetic")
    readme = (tmp_path / "README.md").read_text()
    for heading in ("## Per axis", "### variant", "### task", "## Per pair of axes",
                    "### variant x task", "## Head to head"):
        assert f"\n{heading}\n" in readme
    assert "\n### seed\n" not in readme  # a seed identifies a flight; it is no group
    assert "| de-ccm-cancel x task2 | 3 |" in readme
    assert "| de-ccm-cancel vs tracker | 6 | 5 / 1 / 0 |" in readme
    index = figure_files_check(tmp_path, readme)
    band = index["error_variant"]
    assert set(band["groups"]) == set(CONTROLLERS)
    # each variant in its controller's colour: de-ccm's blue, the plugin's own
    assert band["groups"]["de-ccm-cancel"]["color"] == NAMED_COLORS["de-ccm"]
    assert band["groups"]["tracker"]["color"] == color_of("fixture:make")
    assert set(index["error_task"]["groups"]) == set(TASKS)
    assert set(index["verdicts"]["groups"]) == {"ok", "crashed"}


def test_pairs_of_axes_with_too_many_groups_are_named_not_tabled(tmp_path):
    rows = [{"index": i, "status": "ok", "a": i % 9, "b": i // 9, "seed": 0,
             "final_position_error_m": 0.01, "directory": None} for i in range(81)]
    write_report(tmp_path, build_table(rows), ["a", "b"], title="wide")
    readme = (tmp_path / "README.md").read_text()
    assert "### a x b\n\nNot shown: 81 groups, more than 64" in readme
    assert readme.count("| 9 | ok 9 |") == 18  # each axis alone: 9 groups of 9 flights


def test_the_shared_figures_write_svg_beside_png_in_the_names_colours(tmp_path):
    from decm_mj.experiments.paper.figures import CONTROLLER_COLORS
    from decm_mj.recording.figures import Panel, Series, bar_chart, time_series_figure

    assert all(CONTROLLER_COLORS[c] == color_of(c) for c in CONTROLLER_COLORS)
    t = np.linspace(0, 1, 5)
    png = time_series_figure(tmp_path / "ts.png", [Panel("p", "y (m)", (Series("a", t, t),))])
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "ts.svg").read_bytes()[:2000]
    bar_chart(tmp_path / "bars.png", ["task1", "task2"], {"de-ccm": [1.0, 2.0],
                                                           "ccm": [2.0, None]}, ylabel="J")
    svg = (tmp_path / "bars.svg").read_text().lower()
    assert NAMED_COLORS["de-ccm"].lower() in svg and NAMED_COLORS["ccm"].lower() in svg
