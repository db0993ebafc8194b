"""The `decm-mj run` pipeline: the outputs of docs/run-contract.md, failures, bad input."""

import json
import math

import numpy as np
import pytest

from decm_mj import cli
from decm_mj.dynamics import catalog
from decm_mj.experiments import flight as runner
from decm_mj.experiments.resolve import resolve
from decm_mj.recording.rrd import list_entities, read_scalar_series
from decm_mj.simulation.rollout import Rollout

REQUIRED_SUMMARY = {
    "task", "controller", "learning", "delay_ms", "filter_kf", "seed", "sim_dt", "control_dt",
    "duration_s", "cost_J", "arrival_time_s", "final_position_error_m",
    "max_position_error_after_1s_m", "min_clearance_m", "collided", "energy_initial",
    "energy_peak",
    "energy_mean", "energy_bound_ratio_max", "saturated_samples", "rre_violations",
    "eeb_violations", "geodesic_median_us", "geodesic_p99_us", "geodesic_failures",
    "wall_time_s", "realtime_factor", "status", "provenance", "recording",
}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    code = cli.main(["run", "--task", "task1", "--duration", "1.0", "--out", str(out),
                     "--quiet"])
    return code, out


def test_run_writes_the_contract_files(short_run):
    code, out = short_run
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert REQUIRED_SUMMARY <= set(summary)
    assert summary["status"] == "ok" and summary["duration_s"] == pytest.approx(1.0)
    assert summary["provenance"]["metric_sha256"]
    ro = Rollout.load(out / "rollout.npz")
    assert len(ro) == 501 and ro.t[-1] == pytest.approx(1.0)
    # the recording's energy series is the rollout's
    _, e = read_scalar_series(out / "recording.rrd", "energy/E")
    np.testing.assert_allclose(e, ro.energy, rtol=1e-12)
    assert {"geodesic", "disturbance/estimated/1", "world/tube"} <= list_entities(
        out / "recording.rrd")


def test_cost_is_the_integral_of_the_applied_input_plus_time(short_run):
    _, out = short_run
    summary = json.loads((out / "summary.json").read_text())
    ro = Rollout.load(out / "rollout.npz")
    # log samples are every 2 ms: the 0.2 ms sum is close to the logged trapezoid
    approx = np.trapezoid((ro.u ** 2).sum(axis=1), ro.t) + 5.0 * 1.0
    assert summary["cost_J"] == pytest.approx(approx, rel=2e-2)


def test_a_failing_run_writes_its_partial_results_and_exits_1(tmp_path, monkeypatch):
    # a 40 N upward push on both rotors throws the vehicle far outside X (v_z about 22 m/s
    # at 0.3 s), where the metric W is no longer positive definite: the controller fails
    code = cli.main(["run", "--task", "task1", "--duration", "3.0", "--out", str(tmp_path),
                     "--disturbance", "constant", "--disturbance-option", "value=[20.0, 20.0]",
                     "--quiet", "--no-recording"])
    assert code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "controller_failed"
    assert "not positive definite" in summary["reason"] and summary["crash"] is None
    ro = Rollout.load(tmp_path / "rollout.npz")
    assert 0 < ro.t[-1] < 3.0
    assert summary["end_time_s"] == pytest.approx(ro.t[-1], abs=2e-3)


class _FieldThatBreaks:
    """A disturbance field that raises a ValueError (as user code might) after 0.2 s."""

    def __call__(self, t, x):
        if t > 0.2:
            raise ValueError("field out of its table")
        return np.zeros(2)


def test_a_flight_that_raises_is_status_error_and_exit_1_not_bad_input(tmp_path, monkeypatch,
                                                                       capsys):
    # (resolve builds the run's disturbance field)
    monkeypatch.setattr(catalog, "make_disturbance",
                        lambda *args, **kwargs: (_FieldThatBreaks(), None))
    code = cli.main(["run", "--task", "task1", "--duration", "1.0", "--out", str(tmp_path),
                     "--quiet", "--no-recording"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "field out of its table" in err and "Traceback" not in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "error" and "field out of its table" in summary["reason"]
    assert 0.19 <= Rollout.load(tmp_path / "rollout.npz").t[-1] <= 0.2  # up to the raise


@pytest.mark.parametrize("argv, fragment", [
    (["run", "--task", "task7", "--out", "x"], "task7"),
    (["run", "--controller", "mpc", "--out", "x"], "mpc"),
    (["run", "--filter-kf", "-3", "--out", "x"], "-3"),
    (["run", "--eeb", "-0.1", "--out", "x"], "-0.1"),
    (["run", "--delay-ms", "-10", "--out", "x"], "-10"),
    (["run", "--margin", "wide", "--out", "x"], "wide"),
    (["run", "--adaptation-gain", "0", "--out", "x"], "--adaptation-gain"),
    (["run", "--failure-phidot", "3", "--out", "x"], "--failure-phidot"),  # withdrawn
])
def test_bad_command_line_values_are_named(argv, fragment, capsys):
    # a flag's own value: the parser's error; a name a registry resolves (a task, a
    # controller): the resolved flight's; both one line and exit 2, before anything flies
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert fragment in err and err.splitlines()[-1].count(fragment), err


@pytest.mark.parametrize("flag, value", [("--control-dt", "0.0003"),
                                         ("--estimator-dt", "0.0023")])
def test_inconsistent_timing_is_a_clear_error(flag, value, tmp_path, capsys):
    code = cli.main(["run", flag, value, "--out", str(tmp_path), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert value in err and "multiple" in err


def test_resolving_validates_names():
    with pytest.raises(ValueError, match="valid tasks"):
        resolve(runner.RunSettings(task="task0"))
    with pytest.raises(ValueError, match="'pid'"):
        resolve(runner.RunSettings(controller="pid"))


def test_adaptation_gain_reaches_the_ad_ccm_controller(monkeypatch):
    import decm_mj.controllers.contraction as contraction
    real, built = contraction.make_controller, []

    def spy(*args, **kwargs):
        built.append(real(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(contraction, "make_controller", spy)
    r = runner.run_flight(runner.RunSettings(controller="ad-ccm", adaptation_gain=3.0,
                                             duration=0.01))
    # (the first flight of a process also builds a throwaway controller for the warm-up)
    assert built and {c.settings.adaptation_gain for c in built} == {3.0}
    assert r.rollout.summary["status"] == "ok"
    with pytest.raises(ValueError, match="adaptation gain"):
        runner.RunSettings(adaptation_gain=-1.0)


def test_a_roll_rate_beyond_the_withdrawn_rule_does_not_end_a_flight():
    # task 1 with the poor model crosses |phidot| = 2 pi/3 at about 0.09 s; that ended the
    # flight under the withdrawn failure rule
    r = runner.run_flight(runner.RunSettings(learning="poor", duration=0.2))
    assert r.summary["status"] == "ok"
    assert np.max(np.abs(r.rollout.x[:, 5])) > 2 * math.pi / 3
    assert "failure_phidot" not in runner.RunSettings().to_dict()
