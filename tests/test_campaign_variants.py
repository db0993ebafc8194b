"""A SPEC's variants ([variants.NAME]: a grid value with its own settings) and the acceptance
run of the campaign report: DE-CCM with the cancel law beside a plugin controller, crossed
with two tasks and three seeds, gives per-variant and per-variant x task statistics, the
error-against-time figure with one band per variant and the head-to-head table (in this
process; slow: the same on the local pool through ``decm-mj sweep``)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_campaign_report import figure_files_check

from decm_mj.experiments.campaign import SpecError, expand, run_campaign
from decm_mj.experiments.campaign.sweep import check_distinct
from decm_mj.experiments.store.address import flight_address
from decm_mj.recording.styles import NAMED_COLORS

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = Path(__file__).parent / "plugin_fixtures"
TRACKER = "fixture_controller:make_tracker"
VARIANTS = {"de-ccm-cancel": {"controller": "de-ccm", "law": "cancel"},
            "tracker": {"controller": TRACKER}}


@pytest.fixture
def plugin_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(FIXTURES))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(FIXTURES), str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _spec(**extra) -> dict:
    return {"base": {"duration": 0.5, "start_noise": 0.3},
            "grid": {"task": ["task1", "task2"], "seed": [0, 1, 2]},
            "variants": VARIANTS, **extra}


# ------------------------------------------------------------------ the SPEC
def test_variants_are_an_axis_whose_settings_enter_each_flight(plugin_on_path):
    c = expand(_spec())
    assert c.axes == ("variant", "task", "seed") and c.grid_axes == c.axes
    assert len(c) == 12 and c.variants == ("de-ccm-cancel",) * 6 + ("tracker",) * 6
    assert {(f.controller, f.law) for f in c.flights[:6]} == {("de-ccm", "cancel")}
    assert {f.controller for f in c.flights[6:]} == {TRACKER}
    assert c.flights[6].law == "min-norm"  # the plugin has no law: the default
    # the same flights as the SPEC written out without variants, at the same addresses
    plain = [expand({"base": {"duration": 0.5, "start_noise": 0.3, **v},
                     "grid": {"task": ["task1", "task2"], "seed": [0, 1, 2]}})
             for v in VARIANTS.values()]
    assert [f.settings for f in c.resolved] == [f for p in plain for f in p.flights]
    # a variant's name is a label, not a setting: renamed, every address stays
    renamed = expand(_spec(variants={"a": VARIANTS["de-ccm-cancel"], "b": VARIANTS["tracker"]}))
    assert [flight_address(f) for f in renamed.resolved] == [flight_address(f)
                                                             for f in c.resolved]


def test_the_grid_may_list_the_variants_in_its_own_place_and_order(plugin_on_path):
    c = expand(_spec(grid={"task": ["task1"], "variant": ["tracker", "de-ccm-cancel"],
                           "seed": [0]}))
    assert c.axes == ("task", "variant", "seed")
    assert c.variants == ("tracker", "de-ccm-cancel")
    assert c.axis_value(0, "variant") == "tracker" and c.axis_value(1, "task") == "task1"
    sub = expand(_spec(grid={"variant": ["tracker"], "seed": [0, 1]}))
    assert set(sub.variants) == {"tracker"} and len(sub) == 2


def test_variants_share_random_draws_across_them(plugin_on_path):
    c = expand({"base": {"duration": 0.5}, "variants": VARIANTS,
                "random": {"samples": 3, "sampling_seed": 7, "start_noise": [0.1, 0.5],
                           "shared_across": ["variant"]}})
    assert c.axes == ("variant", "start_noise") and c.grid_axes == ("variant",)
    noise = [f.start_noise for f in c.flights]
    assert noise[:3] == noise[3:] and len(set(noise[:3])) == 3


@pytest.mark.parametrize(("spec", "needle"), [
    ({"base": {"law": "cancel"}, "variants": {"a": {"law": "min-norm"}}},
     "setting 'law' is given in both [base] and [variants.a]"),
    ({"grid": {"law": ["cancel"]}, "variants": {"a": {"law": "min-norm"}}},
     "setting 'law' is given in both [grid] and [variants.a]"),
    ({"grid": {"variant": ["x"]}, "variants": {"a": {}}},
     "[grid] variant[0]: no variant 'x'; defined: a"),
    ({"grid": {"variant": ["a", "a"]}, "variants": {"a": {}}},
     "[grid] variant: the value 'a' is given twice"),
    ({"grid": {"variant": []}, "variants": {"a": {}}}, "[grid] variant: empty axis"),
    ({"grid": {"variant": ["a"]}}, "[grid] variant: names variants, but the SPEC has no"),
    ({"variants": {"a": 3}}, "[variants] a: a variant is a table of settings"),
    ({"variants": {"a": {"lw": 1}}}, "[variants.a] unknown setting 'lw'"),
    ({"variants": {"a": {"delay_ms": -1}}}, "[variants.a] delay_ms"),
    ({"variants": {"a": {"controller": "de-ccm"}, "b": {"controller": TRACKER,
                                                        "law": "cancel"}}},
     f"flight 1 (variant='b'): law 'cancel' applies to de-ccm, ccm, rccm, ad-ccm only, not "
     f"to {TRACKER}"),
])
def test_bad_variants_are_one_line_naming_them(spec, needle, plugin_on_path):
    with pytest.raises(SpecError) as info:
        expand({"base": {"duration": 0.5, **spec.get("base", {})},
                **{k: v for k, v in spec.items() if k != "base"}})
    message = str(info.value)
    assert needle in message and "\n" not in message


def test_two_variants_of_the_same_settings_are_the_same_flight(plugin_on_path):
    c = expand({"base": {"duration": 0.5}, "variants": {
        "a": {"controller": "de-ccm", "law": "cancel"},
        "b": {"law": "cancel", "controller": "de-ccm"}}})
    same = r"flights 0 and 1 are the same flight \(variant='a' and 'b';"
    with pytest.raises(SpecError, match=same):
        check_distinct(c, [flight_address(f) for f in c.resolved])


# ------------------------------------------------------------------ acceptance
def _check_report(out: Path) -> None:
    """The acceptance report: per-variant and per-variant x task rows, the head-to-head
    table, the error-against-time figure with one band per variant."""
    readme = (out / "README.md").read_text()
    per_variant = readme.split("\n### variant\n", 1)[1].split("\n### ", 1)[0]
    for name in VARIANTS:
        assert re.search(rf"\| {name} \| 6 \| ok 6 \| 6/6 = 1.00 \[0.61, 1.00\] \|", per_variant)
    pairs = readme.split("\n### variant x task\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in pairs.splitlines() if re.match(r"\| \S+ x task\d \| 3 \|", line)]
    assert len(rows) == 4
    # the plugin reports no contraction rate: its certificate is n/a, reason no_rate
    assert "| 0 / 0 / 6 (no_rate 6) |" in per_variant
    h2h = readme.split("\n## Head to head\n", 1)[1].split("\n### variant\n", 1)[1]
    line = next(x for x in h2h.splitlines() if x.startswith("| de-ccm-cancel vs tracker |"))
    pairs_n, record = line.split(" | ")[1:3]
    wins, losses, ties = (int(v) for v in record.split(" / "))
    assert pairs_n == "6" and wins + losses + ties == 6
    index = figure_files_check(out, readme)
    band = index["error_variant"]
    assert set(band["groups"]) == set(VARIANTS)
    assert band["groups"]["de-ccm-cancel"]["color"] == NAMED_COLORS["de-ccm"]
    # every flight kept its error series under --record none, 0.1 s apart over 0.5 s
    table_rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*/row.json"))]
    assert len(table_rows) == 12
    for row in table_rows:
        series = json.loads((out / row["directory"] / "error_series.json").read_text())
        assert series["t_s"] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5], abs=1e-9)
        # the last kept sample is the flight's final error
        assert series["position_error_m"][-1] == pytest.approx(
            row["final_position_error_m"], rel=1e-12)
        assert not (out / row["directory"] / "rollout.npz").exists()


def test_acceptance_variants_report_in_this_process(tmp_path, plugin_on_path):
    table = run_campaign(_spec(name="acceptance"), tmp_path, inline=True, jobs=1,
                         record="none", progress=False, log=lambda *_: None)
    assert table.column("variant").to_pylist() == ["de-ccm-cancel"] * 6 + ["tracker"] * 6
    assert json.loads((tmp_path / "campaign.json").read_text())["variants"][6] == "tracker"
    _check_report(tmp_path)


@pytest.mark.slow
def test_acceptance_variants_report_on_the_local_pool(tmp_path, plugin_on_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "acceptance"\n[base]\nduration = 0.5\nstart_noise = 0.3\n'
                    '[grid]\ntask = ["task1", "task2"]\nseed = [0, 1, 2]\n'
                    '[variants.de-ccm-cancel]\ncontroller = "de-ccm"\nlaw = "cancel"\n'
                    f'[variants.tracker]\ncontroller = "{TRACKER}"\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "sweep", str(spec), "--out",
                           str(out), "--jobs", "2", "--record", "none", "--quiet"],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    _check_report(out)
