"""The certificate as Theorem 1 states it, on constructed traces (exact decay holds, a rise
beyond the tolerance breaks it at its sample, a hypothesis failure restarts the span,
saturation without a rise leaves it held) and on flights, against a plain recomputation
from rollout.npz written apart from decm_mj.simulation.certificate."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from decm_mj.params import STATE_NAMES, STATE_SET
from decm_mj.recording import rrd
from decm_mj.simulation.certificate import (
    HOVER_ENERGY_PER_M2,
    CertificateSettings,
    StaticHypotheses,
    certificate,
    certificate_events,
    certificate_trace,
    rollout_per_sample,
)
from decm_mj.simulation.rollout import Rollout

DT = 0.01
T0 = 0.5
N = 400  # 4 s
RATE = 0.8


def trace(energy=None, saturated=None, rre=None, err=None, eeb=0.1, v_z=0.5):
    """Per-sample arrays of a constructed flight inside X: by default E decays exactly at
    the certified rate from E(0) = 30."""
    t = DT * np.arange(N)
    x = np.tile([5.0, 5.0, 0.1, 0.5, 0.0, 0.2], (N, 1))
    x[:, 4] = v_z
    return {"t_rel": t,
            "energy": 30.0 * np.exp(-2 * RATE * t) if energy is None else energy,
            "saturated": np.zeros(N, bool) if saturated is None else saturated,
            "rre_ok": np.ones(N, bool) if rre is None else rre,
            "geodesic_ok": np.ones(N, bool),
            "estimation_error": np.full(N, 0.05) if err is None else err,
            "eeb": np.full(N, eeb), "x": x}


def block(**kw):
    return certificate(trace(**kw), T0, DT, RATE)


def test_exact_exponential_decay_holds():
    c = block()
    assert c["held"] is True and c["applicable_fraction"] == 1.0
    k = c["conclusion"]
    assert k["spans"] == 1 and k["checked_samples"] == N - 1  # the first has no earlier one
    assert k["ratio_max"] == pytest.approx(1.0, abs=1e-12)
    assert k["within_tolerance_share"] == 1.0 and k["first_violation_s"] is None
    assert k["energy_floor"] == pytest.approx(HOVER_ENERGY_PER_M2 * 1e-6)
    for name in ("H_U", "H_RRE", "H_EEB", "H_geo", "H_X"):
        assert c["hypotheses"][name]["share"] == 1.0
        assert c["hypotheses"][name]["first_failure_s"] is None
    assert c["static_hypotheses"]["hold"] is True


def test_a_slower_decay_than_certified_breaks_it():
    # E decays at 1.2 /s against the certified 2 lambda = 1.6 /s: the ratio grows like
    # exp(0.4 t) and crosses 1.05 (floor aside) after ln(1.05) / 0.4 = 0.122 s
    t = DT * np.arange(N)
    c = block(energy=30.0 * np.exp(-1.2 * t))
    assert c["held"] is False
    first = c["conclusion"]["first_violation_s"] - T0
    assert first == pytest.approx(math.ceil(math.log(1.05) / 0.4 / DT) * DT, abs=1e-9)


def test_one_rise_beyond_the_tolerance_breaks_it_at_its_sample():
    t = DT * np.arange(N)
    e = 30.0 * np.exp(-2 * RATE * t)
    e[250] *= 1.2  # one sample 20 % above the certified decay
    c = block(energy=e)
    k = c["conclusion"]
    assert c["held"] is False
    assert k["first_violation_s"] == pytest.approx(T0 + 250 * DT)
    assert k["first_violation_ratio"] == pytest.approx(1.2, rel=1e-3)  # floor: 8e-6 / E
    assert k["violation_samples"] == 1 and k["ratio_max"] == pytest.approx(1.2, rel=1e-3)
    assert k["violation_episodes"] == [[pytest.approx(T0 + 2.5), pytest.approx(T0 + 2.5),
                                        pytest.approx(1.2, rel=1e-3)]]
    assert k["within_tolerance_share"] == pytest.approx(1 - 1 / (N - 1))
    # within the tolerance it holds
    e[250] = 30.0 * np.exp(-2 * RATE * t[250]) * 1.04
    assert block(energy=e)["held"] is True


def test_a_span_interrupted_by_a_hypothesis_failure_restarts():
    # the energy jumps up by 10x while the EEB fails (samples 100-119), then decays at the
    # certified rate again: the new span starts from the jumped energy and holds
    t = DT * np.arange(N)
    e = 30.0 * np.exp(-2 * RATE * t)
    e[100:] *= 10.0
    err = np.full(N, 0.05)
    err[100:120] = 0.3
    c = block(energy=e, err=err)
    assert c["held"] is True
    assert c["conclusion"]["spans"] == 2
    assert c["conclusion"]["checked_samples"] == (100 - 1) + (N - 120 - 1)
    assert c["hypotheses"]["H_EEB"]["share"] == pytest.approx(1 - 20 / N)
    assert c["hypotheses"]["H_EEB"]["first_failure_s"] == pytest.approx(T0 + 1.0)
    assert c["applicable_fraction"] == pytest.approx(1 - 20 / N)
    # without the failure the jump breaks the (single) span at its first sample
    broken = block(energy=e)
    assert broken["held"] is False and broken["conclusion"]["spans"] == 1
    assert broken["conclusion"]["first_violation_s"] == pytest.approx(T0 + 1.0)


def test_saturation_without_a_rise_keeps_it_held_with_a_lower_applicable_fraction():
    sat = np.zeros(N, bool)
    sat[:80] = True  # the start transient saturates
    sat[300] = True
    rre = ~sat
    c = block(saturated=sat, rre=rre)
    assert c["held"] is True
    assert c["applicable_fraction"] == pytest.approx(1 - 81 / N)
    assert c["hypotheses"]["H_U"]["share"] == pytest.approx(1 - 81 / N)
    assert c["hypotheses"]["H_U"]["first_failure_s"] == pytest.approx(T0)
    assert c["conclusion"]["spans"] == 2
    # below the documented share of checkable samples held is null
    sat[:] = True
    sat[::3] = False
    assert block(saturated=sat)["held"] is None


def test_the_state_set_is_reported_exactly_and_does_not_cut_the_check():
    v_z = np.where((DT * np.arange(N) >= 2.0) & (DT * np.arange(N) < 2.5), 1.3, 0.5)
    c = block(v_z=v_z)
    x = c["hypotheses"]["H_X"]
    assert c["held"] is True and c["conclusion"]["spans"] == 1
    assert x["share"] == pytest.approx(1 - 50 / N) and x["first_failure_s"] == T0 + 2.0
    assert x["time_outside_s"] == pytest.approx(0.5)
    assert x["share_after_s"] == pytest.approx(1 - 50 / (N - 200))
    assert x["max_excursion"]["v_z"] == pytest.approx(0.3) and x["max_excursion"]["p_x"] == 0
    assert set(x["max_excursion"]) == set(STATE_NAMES)
    # exactly X: a millimetre per second beyond v_z = 1 is outside
    assert block(v_z=1.001)["hypotheses"]["H_X"]["share"] == 0.0


def test_without_a_rate_held_is_null_and_the_eeb_without_a_bound_is_not_applicable():
    p = trace(eeb=math.nan, err=np.full(N, math.nan))
    c = certificate(p, T0, DT, math.nan)
    assert c["held"] is None and c["conclusion"]["ratio_max"] is None
    assert c["hypotheses"]["H_EEB"]["share"] == 1.0
    # CCM's law assumes d = d_hat: its bound is 0, so any model error fails H_EEB
    ccm = block(eeb=0.0)
    assert ccm["hypotheses"]["H_EEB"]["share"] == 0.0 and ccm["held"] is None
    assert block(eeb=0.0, err=np.zeros(N))["held"] is True


def test_the_floor_is_stated_in_metres_and_settings_are_validated():
    s = CertificateSettings(floor_m=0.01)
    assert s.energy_floor == pytest.approx(HOVER_ENERGY_PER_M2 * 1e-4)
    # a rise of 1e-5 above a decayed energy is invisible under a 1 cm floor
    t = DT * np.arange(N)
    e = 30.0 * np.exp(-2 * RATE * t)
    e[-1] += 1e-5
    assert block(energy=e)["held"] is True
    for bad in (dict(tolerance=-0.1), dict(floor_m=math.nan), dict(min_applicable_fraction=2)):
        with pytest.raises(ValueError, match="certificate"):
            CertificateSettings(**bad)
    with pytest.raises(ValueError, match="disagree in length"):
        certificate({**trace(), "energy": np.ones(3)}, T0, DT, RATE)


def test_the_hover_energy_constant_is_the_metrics():
    from decm_mj.ccm.metric import load_metric

    m = load_metric().M(np.array([7.0, 7.0, 0.0, 0.0, 0.0, 0.0]))  # M depends on phi, v_x
    for dp in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.6, 0.8])):
        assert dp @ m[:2, :2] @ dp == pytest.approx(HOVER_ENERGY_PER_M2, rel=0.005)


def test_static_hypotheses_are_reported():
    s = StaticHypotheses(unmodelled_delay_s=0.01, state_exact=False)
    c = certificate(trace(), T0, DT, RATE, static=s)
    assert c["static_hypotheses"] == {"hold": False, "unmodelled_delay_s": 0.01,
                                      "unmodelled_motor_tau_s": 0.0,
                                      "disturbance_matched": True,
                                      "plant_matches_model": True, "state_exact": False}


def test_events_are_sorted_and_name_the_crash():
    summary = {"status": "crashed", "end_time_s": 6.8,
               "crash": {"time_s": 6.8, "obstacle": "obstacle2", "impact_speed_m_s": 1.3},
               "certificate": {"hypotheses": {"H_X": {"first_failure_s": 0.2},
                                              "H_U": {"first_failure_s": None}},
                               "conclusion": {"first_violation_s": 1.4,
                                              "first_violation_ratio": 1.31}}}
    assert certificate_events(summary) == [
        (0.2, "first exit from X"), (1.4, "certificate broken (ratio 1.31)"),
        (6.8, "crash into obstacle2 at 1.3 m/s")]
    flipped = {"status": "flipped", "end_time_s": 0.35, "reason": "the vehicle flipped",
               "crash": None, "certificate": {}}
    assert certificate_events(flipped) == [(0.35, "flipped: the vehicle flipped")]


def test_the_trace_gives_the_ratio_and_the_failed_spans():
    sat = np.zeros(N, bool)
    sat[10:20] = True
    tr = certificate_trace(trace(saturated=sat), T0, RATE)
    assert tr["failed_spans"] == [(pytest.approx(T0 + 0.1), pytest.approx(T0 + 0.19), "H_U")]
    assert np.isnan(tr["ratio"][[0, 10, 20]]).all()
    np.testing.assert_allclose(tr["ratio"][21:], 1.0, atol=1e-12)


def test_events_are_on_the_recording_timeline(tmp_path):
    ro = Rollout.empty(50)
    ro.t[:] = 0.01 * np.arange(50)
    ro.energy[:] = np.linspace(2.0, 1.0, 50)
    events = [(0.1, "first exit from X"), (0.3, "crash into obstacle2 at 1.3 m/s")]
    path = rrd.write_recording(tmp_path / "r.rrd", ro, rate=0.8, alpha1=None, events=events)
    assert {"events", "energy/events"} <= rrd.list_entities(path)
    t, e = rrd.read_scalar_series(path, "energy/events")
    np.testing.assert_allclose(t, [0.1, 0.3])
    np.testing.assert_allclose(e.ravel(), ro.energy[[10, 30]])
    _, text = rrd.read_component(path, "events", "TextLog:text")
    assert [row[0] if isinstance(row, list) else row for row in text] == [s for _, s in events]


# --- the independent recomputation from a flight logged at every control sample ----------

def recompute(z, rate: float, floor: float, tol: float):
    """Theorem 1's conclusion by a plain loop over rollout.npz (no production code): a
    sample is checked when it and its predecessor are unsaturated, satisfy the RRE
    condition, have ||d_est - d_true|| <= eeb and a converged geodesic; m tracks
    min over the span's earlier samples of E(s) exp(-2 rate (t - s))."""
    t, e = z["t"], z["energy"]
    ok = []
    for k in range(len(t)):
        err = math.hypot(z["d_est"][k][0] - z["d_true"][k][0],
                         z["d_est"][k][1] - z["d_true"][k][1])
        good = (not z["saturated"][k]) and bool(z["rre_satisfied"][k]) \
            and bool(z["geodesic_converged"][k]) and math.isfinite(e[k])
        if not math.isnan(z["eeb"][k]):
            good = good and err <= z["eeb"][k]
        ok.append(good)
    worst, first, m = -math.inf, None, None
    for k in range(len(t)):
        if not ok[k]:
            m = None
            continue
        if m is not None:
            m = min(m, e[k - 1]) * math.exp(-2 * rate * (t[k] - t[k - 1]))
            r = (e[k] + floor) / (m + floor)
            worst = max(worst, r)
            if r > 1 + tol and first is None:
                first = t[k]
        else:
            m = math.inf
    return first is None, first, worst


@pytest.mark.slow
@pytest.mark.parametrize("law", ["min-norm", "cancel"])
def test_the_block_agrees_with_a_plain_recomputation_from_the_rollout(tmp_path, law):
    from decm_mj import cli

    out = tmp_path / law
    code = cli.main(["run", "--task", "task1", "--law", law, "--log-dt", "0.0002",
                     "--no-recording", "--quiet", "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    c = summary["certificate"]
    with np.load(out / "rollout.npz") as z:
        arrays = {k: z[k] for k in z.files}
    k = c["conclusion"]
    held, first, worst = recompute(arrays, k["rate"], k["energy_floor"], k["tolerance"])
    assert c["held"] is held
    if first is None:
        assert k["first_violation_s"] is None
    else:
        assert abs(k["first_violation_s"] - first) <= 0.0002 + 1e-9  # one control sample
    assert k["ratio_max"] == pytest.approx(worst, rel=0.01)
    # the rollout's per-sample arrays give the same block as the run's statistics
    ro = Rollout.load(out / "rollout.npz")
    again = certificate(rollout_per_sample(ro), 0.0, 0.0002,
                        k["rate"])
    assert again["conclusion"]["ratio_max"] == pytest.approx(k["ratio_max"], rel=0.01)


def test_state_set_is_the_params_one():
    assert CertificateSettings().state_set == STATE_SET


def test_the_recording_has_the_ratio_and_the_failed_spans(tmp_path):
    ro = Rollout.empty(50)
    ro.t[:] = 0.01 * np.arange(50)
    ro.energy[:] = 2.0 * np.exp(-2 * RATE * ro.t)
    ro.rre_satisfied[:] = True
    ro.geodesic_converged[:] = True
    ro.eeb[:] = 0.1
    ro.saturated[20:25] = True
    tr = certificate_trace(rollout_per_sample(ro), 0.0, RATE)
    path = rrd.write_recording(tmp_path / "r.rrd", ro, rate=RATE, alpha1=None, certificate=tr)
    t, r = rrd.read_scalar_series(path, "certificate/ratio")
    assert len(t) == 50 - 2 - 5  # the first sample of each of the two spans is not checked
    np.testing.assert_allclose(r.ravel(), 1.0, atol=1e-12)
    t, f = rrd.read_scalar_series(path, "certificate/hypotheses_failed")
    np.testing.assert_array_equal(np.flatnonzero(f.ravel()), np.arange(20, 25))


def test_violations_close_together_are_one_episode():
    t = DT * np.arange(N)
    e = 30.0 * np.exp(-2 * RATE * t)
    e[200:210:2] *= 1.2  # every other sample for 0.1 s: one episode (gaps 0.02 s)
    e[350] *= 1.3  # a second one 1.4 s later
    k = block(energy=e)["conclusion"]
    assert [[round(a - T0, 6), round(b - T0, 6)] for a, b, _ in k["violation_episodes"]] == [
        [2.0, 2.08], [3.5, 3.5]]
    assert k["violation_episodes"][1][2] == pytest.approx(1.3, rel=1e-3)


@pytest.mark.slow
def test_a_state_margin_keeps_the_cancel_flight_inside_x(tmp_path):
    """--state-margin 0.1 --law cancel on task 1: the plan keeps 10 % of each interval of X
    free, and the flight stays inside X on at least 90 % of the control samples after 2 s
    (the summary's H_X share after 2 s); the plan's cost is in the summary and exceeds the
    margin-0 plan's 167.4 (docs/planner.md)."""
    from decm_mj import cli

    out = tmp_path / "margin"
    code = cli.main(["run", "--task", "task1", "--law", "cancel", "--state-margin", "0.1",
                     "--out", str(out), "--quiet", "--no-recording"])
    s = json.loads((out / "summary.json").read_text())
    assert code == 0 and s["status"] == "ok" and not s["collided"]
    assert s["state_margin"] == 0.1 and s["plan_cost_J"] > 170.0
    h_x = s["certificate"]["hypotheses"]["H_X"]
    assert h_x["after_s"] == 2.0 and h_x["share_after_s"] >= 0.9
