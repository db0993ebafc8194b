"""A user's controller through the whole testbed: ``decm-mj run --controller module:attr``
with ``--controller-option``, the same controller by an entry point's name, ``decm-mj
sweep`` on the local pool (and, slow, on Ray local), the one-line exit-2 errors of bad
plugins before any flight, and a plugin raising mid-flight (status error, the campaign goes
on). The controller is tests/plugin_fixtures/fixture_controller.py, not imported by decm_mj."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from decm_mj.cli import main
from decm_mj.controllers.registry import CONTROLLER_PLUGINS, controller_spec

FIXTURES = Path(__file__).parent / "plugin_fixtures"
ROOT = Path(__file__).resolve().parents[1]
TRACKER = "fixture_controller:make_tracker"


def _code(argv: list[str]) -> int:
    """decm-mj's exit status in this process (argparse's errors exit with 2)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(FIXTURES))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(FIXTURES), str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _env(*extra: Path) -> dict:
    return {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": os.pathsep.join(
        [*(str(p) for p in extra), str(FIXTURES), str(ROOT)])}


def test_run_flies_an_outside_controller_with_its_options(tmp_path, on_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "--controller", TRACKER, "--controller-option", "gain_scale=1.5",
                 "--duration", "1.5", "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["controller"] == TRACKER
    assert summary["controller_options"] == {"gain_scale": 1.5}
    # its own declared fields: the option reached the factory, command ran every sample
    assert summary["fixture_gain_scale"] == 1.5
    assert summary["fixture_commands"] == pytest.approx(1.5 / summary_control_dt(summary), abs=2)
    assert summary["collided"] is False and "certificate" in summary
    assert summary["rre_violations"] is None  # no metric declared: null, not zero
    source = summary["provenance"]["plugins"]["controller"]
    assert source["origin"] == "import" and len(source["source_sha256"]) == 64
    assert (out / "recording.rrd").stat().st_size > 0


def summary_control_dt(summary) -> float:
    from decm_mj.experiments.settings import RunSettings

    return RunSettings().control_dt


BAD = [
    ("nosuch_module_x:make", "no module named 'nosuch_module_x'"),
    ("fixture_controller:missing", "has no attribute 'missing'"),
    ("fixture_controller:raising_factory", "this factory always fails"),
    ("fixture_controller:no_command_factory", "no command(t, x) method"),
    ("fixture_controller:NOT_A_FACTORY", "neither a ControllerSpec nor a factory"),
]


@pytest.mark.parametrize(("value", "message"), BAD)
def test_bad_plugins_are_one_line_exit_2_before_flying(tmp_path, on_path, capsys, value,
                                                       message):
    out = tmp_path / "bad"
    assert _code(["run", "--controller", value, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (out / "summary.json").exists()


def test_a_rejected_option_is_one_line_exit_2(tmp_path, on_path, capsys):
    assert _code(["run", "--controller", TRACKER, "--controller-option", "bogus=1",
                 "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown option 'bogus'" in err and len(err.splitlines()) == 1


def test_options_for_a_built_in_controller_are_refused(tmp_path, capsys):
    assert _code(["run", "--controller-option", "a=1", "--out", str(tmp_path / "o")]) == 2
    assert "apply to a plugin controller" in capsys.readouterr().err


def test_a_plugin_raising_mid_flight_ends_with_status_error(tmp_path, on_path, capsys):
    out = tmp_path / "mid"
    code = main(["run", "--controller", TRACKER, "--controller-option", "fail_at=0.5",
                 "--duration", "1.0", "--out", str(out), "--quiet"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and "fixture failure at t = 0.500" in summary["reason"]


SWEEP = """name = "plugin-sweep"
[base]
task = "task1"
controller = "fixture_controller:make_tracker"
duration = 0.8
[grid]
controller_options = [{gain_scale = 1.0}, {gain_scale = 2.0}, {fail_at = 0.3}]
"""


def _sweep(tmp_path, text, *args, env=None):
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    out = tmp_path / "campaign"
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "sweep", str(spec), "--out",
                           str(out), "--quiet", "--record", "all", *args],
                          capture_output=True, text=True, timeout=600, env=env or _env())
    return proc, out


def _rows(out: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(out / "results.parquet").to_pylist()


def _check_sweep_rows(out: Path) -> None:
    rows = _rows(out)
    assert [r["status"] for r in rows] == ["ok", "ok", "error"]
    summaries = [json.loads((out / r["directory"] / "summary.json").read_text()) for r in rows]
    assert [s["fixture_gain_scale"] for s in summaries[:2]] == [1.0, 2.0]
    assert "fixture failure" in summaries[2]["reason"]
    assert all((out / r["directory"] / "recording.rrd").exists() for r in rows)


def test_sweep_on_the_local_pool(tmp_path):
    proc, out = _sweep(tmp_path, SWEEP, "--jobs", "2")
    assert proc.returncode == 0, proc.stderr
    _check_sweep_rows(out)


@pytest.mark.slow
def test_sweep_on_ray_local(tmp_path):
    proc, out = _sweep(tmp_path, SWEEP, "--ray", "local", "--jobs", "2")
    assert proc.returncode == 0, proc.stderr
    _check_sweep_rows(out)


@pytest.mark.parametrize(("options", "message"), [
    ('{bogus = 1}', "unknown option 'bogus'"),
    ('{gain_scale = -1.0}', "gain_scale must be > 0"),
])
def test_sweep_checks_each_factory_once_before_flying(tmp_path, options, message):
    text = SWEEP.replace("{fail_at = 0.3}", options)
    proc, out = _sweep(tmp_path, text, "--jobs", "1")
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not list(out.glob("runs/*/row.json"))


def test_sweep_with_an_unimportable_plugin_is_exit_2(tmp_path):
    proc, _out = _sweep(tmp_path, SWEEP.replace("fixture_controller:", "nosuch_mod_y:"))
    assert proc.returncode == 2 and "no module named 'nosuch_mod_y'" in proc.stderr


def _write_dist_info(site: Path) -> None:
    """The distribution metadata of an installed package registering the fixture's
    controller under an entry point (what pip writes on install)."""
    info = site / "fixture_plugins-0.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fixture-plugins\n"
                                   "Version: 0.3\n")
    (info / "entry_points.txt").write_text(
        f"[decm_mj.controllers]\nfixture-tracker = {TRACKER}\n")
    (info / "top_level.txt").write_text("fixture_controller\n")
    (info / "RECORD").write_text("fixture_controller.py,,\n")


def test_the_same_controller_by_entry_point_name(tmp_path, capsys):
    site = tmp_path / "site"
    _write_dist_info(site)
    env = _env(site)
    listed = subprocess.run([sys.executable, "-m", "decm_mj.cli", "plugins", "--kind",
                             "controller"], capture_output=True, text=True, env=env,
                            timeout=120)
    assert listed.returncode == 0, listed.stderr
    assert "fixture-tracker" in listed.stdout and "fixture-plugins 0.3" in listed.stdout
    out = tmp_path / "ep"
    run = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", "--controller",
                          "fixture-tracker", "--controller-option", "gain_scale=1.2",
                          "--duration", "0.5", "--out", str(out), "--quiet",
                          "--no-recording"], capture_output=True, text=True, env=env,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fixture_gain_scale"] == 1.2
    assert summary["provenance"]["plugins"]["controller"]["origin"] == "entry point"


def test_built_ins_are_registered_through_the_plugin_rule():
    for row in CONTROLLER_PLUGINS.listing():
        obj, source = CONTROLLER_PLUGINS.resolve(row.name)
        assert obj is controller_spec(row.name) and source.origin == "built-in"


def test_the_plugin_source_is_part_of_the_flight_address(tmp_path, on_path, monkeypatch):
    """An edit of the plugin's source changes its hash and so the flight's address."""
    from decm_mj.controllers import registry
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings
    from decm_mj.experiments.store.address import flight_address

    module = tmp_path / "edited_plugin.py"
    module.write_text(FIXTURES.joinpath("fixture_controller.py").read_text())
    monkeypatch.syspath_prepend(str(tmp_path))
    first = flight_address(resolve(RunSettings(controller="edited_plugin:make_tracker")))
    module.write_text(module.read_text() + "\n# edited\n")
    registry._resolve.cache_clear()
    second = flight_address(resolve(RunSettings(controller="edited_plugin:make_tracker")))
    registry._resolve.cache_clear()
    assert first != second


def test_the_example_package_installs_offline_and_registers_its_three_plugins(tmp_path):
    """pip installs examples/plugin_package without network or build isolation into a
    temporary target; its controller, disturbance and task are listed by name and flown."""
    import shutil

    source = tmp_path / "src"
    shutil.copytree(ROOT / "examples" / "plugin_package", source)  # pip builds in place
    site = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                          "--no-build-isolation", "--no-index", "--target", str(site),
                          str(source)], capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stderr
    env = _env(site)
    listed = subprocess.run([sys.executable, "-m", "decm_mj.cli", "plugins"],
                            capture_output=True, text=True, env=env, timeout=120)
    assert listed.returncode == 0, listed.stderr
    for name in ("pd-tracker", "sine-wind", "four-posts"):
        line = next(ln for ln in listed.stdout.splitlines() if f" {name} " in ln)
        assert "entry point" in line and "decm-mj-example 0.1.0" in line
    out = tmp_path / "pd"
    run = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", "--controller",
                          "pd-tracker", "--controller-option", "kp=6", "--disturbance",
                          "sine-wind", "--duration", "0.5", "--out", str(out), "--quiet",
                          "--no-recording"], capture_output=True, text=True, env=env,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    # sine-wind is a body force: outside the theorem's model, and the certificate says so
    static = summary["certificate"]["static_hypotheses"]
    assert static["disturbance_matched"] is False and static["hold"] is False
    assert summary["pd_max_position_error_m"] > 0
    plugins = summary["provenance"]["plugins"]
    assert {plugins[k]["distribution"] for k in ("controller", "disturbance")} == {
        "decm-mj-example"}


def test_option_values_read_as_toml_and_stay_read_only():
    from decm_mj.experiments.setting_kinds import Options

    kind = Options()
    assert kind.parse("kp=6", "--x") == ("kp", 6)
    assert kind.parse("value=[20.0, 20.0]", "--x") == ("value", [20.0, 20.0])
    assert kind.parse("channel=matched", "--x") == ("channel", "matched")  # not TOML: text
    assert kind.parse("flag=true", "--x") == ("flag", True)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        kind.parse("novalue", "--x")
    options = kind.check([("a", 1), ("b", "x")], "options")
    assert options == {"a": 1, "b": "x"} and hash(options) == hash(kind.check({"b": "x",
                                                                                "a": 1}, "o"))
    with pytest.raises(TypeError, match="read-only"):
        options["a"] = 2


def test_a_spec_s_base_table_sets_the_options(on_path):
    from decm_mj.experiments.campaign import expand

    campaign = expand({"base": {"controller": TRACKER, "controller_options": {"gain_scale": 2},
                                "disturbance": "gust",
                                "disturbance_options": {"sigma": 0.4}},
                       "grid": {"seed": [0, 1]}})
    assert [dict(f.controller_options) for f in campaign.flights] == [{"gain_scale": 2}] * 2
    assert campaign.resolved[1].disturbance.sigma == 0.4


@pytest.mark.parametrize(("name", "options", "scale", "matched", "timed"), [
    ("paper", {}, 1.0, True, False),
    ("none", {}, 1.0, True, False),
    ("constant", {"value": [0.1, 0.1]}, 2.0, True, False),
    ("push", {"channel": "matched"}, 1.5, True, False),
    ("push", {}, 1.0, False, True),  # a body push says when it acts: checked outside it
    ("gust", {"sigma": 0.2}, 2.0, False, False),
])
def test_the_certificate_states_whether_the_disturbance_is_matched(name, options, scale,
                                                                  matched, timed):
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings
    from decm_mj.simulation.certificate import static_hypotheses

    flight = resolve(RunSettings(disturbance=name, disturbance_options=options,
                                 disturbance_scale=scale))
    config, sim = flight.simulation(1.0)
    static = static_hypotheses(config, None, None, sim.disturbance)
    assert static.disturbance_matched is matched and static.unmatched_timed is timed
    assert static.hold is (matched or timed)


# ---- every plugin failure before the first sample: its own message, one line, exit 2 ----

@pytest.mark.parametrize(("options", "message"), [
    (["fail_in_reset=true"], "reset(t0, x0, control_dt) raised RuntimeError: fixture reset "
                             "failure (fixture_controller.py:"),
    (["fail_at=0"], "its first command(t, x) at t = 0 s raised RuntimeError: fixture failure "
                    "at t = 0.000 s (fixture_controller.py:"),
    (["u_offset=nan"], "with options {'u_offset': nan}: command(t, x) at t = 0 s returned a "
                       "non-finite u [nan, nan]"),
])
def test_a_plugin_failing_before_its_first_sample_is_named_in_one_line(
        tmp_path, on_path, capsys, options, message):
    """With the recording on (the default): the plugin's message, not the recorder's."""
    out = tmp_path / "first"
    argv = ["run", "--controller", TRACKER, "--out", str(out), "--quiet"]
    for option in options:
        argv += ["--controller-option", option]
    assert _code(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"controller '{TRACKER}'" in err and message in err and "nothing was flown" in err
    assert "empty rollout" not in err and not out.exists()


def test_a_plugin_field_with_a_nan_option_is_named_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "plugin_package"))
    out = tmp_path / "wind"
    assert _code(["run", "--disturbance", "decm_mj_example.wind:make_sine_wind",
                  "--disturbance-option", "amplitude=nan", "--out", str(out),
                  "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "disturbance 'decm_mj_example.wind:make_sine_wind' with options {'amplitude': " \
           "nan}: body(t, x) at t = 0 s" in err and "non-finite body wrench" in err
    assert not out.exists()


def test_a_flight_that_raises_before_its_first_sample_keeps_the_message(tmp_path, on_path,
                                                                         capsys):
    """A controller that passes the check and fails in the flight's own reset: status
    error with its message, files written, no recording of nothing hiding the message."""
    import fixture_controller

    fixture_controller._BUILT.clear()
    out = tmp_path / "late"
    code = _code(["run", "--controller", "fixture_controller:fails_when_flown", "--out",
                  str(out), "--quiet"])
    assert code == 1
    err = capsys.readouterr().err
    assert "fixture reset failure" in err and "empty rollout" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and "fixture reset failure" in summary["reason"]
    assert summary["recording"] is None and not (out / "recording.rrd").exists()


def test_sweep_checks_each_plugin_s_first_sample_before_flying(tmp_path):
    proc, out = _sweep(tmp_path, SWEEP.replace("{fail_at = 0.3}", "{fail_in_reset = true}"),
                       "--jobs", "1")
    assert proc.returncode == 2, proc.stderr
    assert "fixture reset failure" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not list(out.glob("runs/*/row.json"))


def test_the_documented_control_output_is_the_dataclass():
    """docs/plugins.md's ControlOutput table: every field, required exactly when it has no
    default, with the default the dataclass gives."""
    import dataclasses
    import math
    import re

    from decm_mj.types import ControlOutput

    text = (ROOT / "docs" / "plugins.md").read_text()
    section = text[text.index("What `command` returns"):text.index("**Summary fields.**")]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \| [^|]+ \| (yes|no \(([^)]*)\)) \|", line)
        if m:
            rows[m.group(1)] = m.group(3)  # None: required, else the documented default
    fields = {f.name: f for f in dataclasses.fields(ControlOutput)}
    assert list(rows) == list(fields)
    for name, documented in rows.items():
        default = fields[name].default
        if documented is None:
            assert default is dataclasses.MISSING, name
        else:
            shown = documented.strip("`")
            assert (shown == "nan" and math.isnan(default)) or shown == str(default), name
