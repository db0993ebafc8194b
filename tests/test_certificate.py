"""The certificate as Theorem 1 states it (docs/run-contract.md, *The certificate block*).

On constructed traces: exact decay holds, a rise beyond the tolerance breaks it at its
sample, a hypothesis failure restarts the span, a level at the floor passes and one at twice
the floor fails, the static hypotheses make it not applicable with their reason, an episode
no diagnostic explains is ``unexplained``; the diagnostics' thresholds against the scalar
energy dynamics they are derived from; and on flights, against a plain recomputation from
rollout.npz written apart from decm_mj.simulation.certificate."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from decm_mj.params import STATE_NAMES, STATE_SET
from decm_mj.recording import rrd
from decm_mj.simulation.certificate import (
    HOVER_ENERGY_PER_M2,
    REASON_CODES,
    CertificateSettings,
    StaticHypotheses,
    certificate,
    certificate_events,
    certificate_trace,
    rollout_per_sample,
)
from decm_mj.simulation.certificate_diagnostics import DiagnosticThresholds
from decm_mj.simulation.rollout import Rollout

DT = 0.01
T0 = 0.5
N = 400  # 4 s
RATE = 0.8
FLOOR = CertificateSettings().energy_floor
TOL = CertificateSettings().tolerance


def trace(energy=None, saturated=None, rre=None, err=None, eeb=0.1, v_z=0.5, defect=0.0,
          guard=None, **extra):
    """Per-sample arrays of a constructed flight inside X, its reference a trajectory of the
    model (defect 0): by default E decays exactly at the certified rate from E(0) = 30."""
    t = DT * np.arange(N)
    x = np.tile([5.0, 5.0, 0.1, 0.5, 0.0, 0.2], (N, 1))
    x[:, 4] = v_z
    out = {"t_rel": t,
           "energy": 30.0 * np.exp(-2 * RATE * t) if energy is None else energy,
           "saturated": np.zeros(N, bool) if saturated is None else saturated,
           "rre_ok": np.ones(N, bool) if rre is None else rre,
           "geodesic_ok": np.ones(N, bool),
           "estimation_error": np.full(N, 0.05) if err is None else err,
           "eeb": np.full(N, eeb), "x": x,
           "reference_defect": np.broadcast_to(defect, (N,)).astype(float)}
    if guard is not None:
        out["guard_clipped"] = guard
    out.update(extra)
    return out


def block(static=None, delay_samples=0, **kw):
    return certificate(trace(**kw), T0, DT, RATE, static=static, delay_samples=delay_samples)


def decayed(t, e0=30.0):
    return e0 * np.exp(-2 * RATE * t)


def test_exact_exponential_decay_holds():
    c = block()
    assert c["held"] is True and c["reason_code"] == "held" and c["reason"].startswith("held")
    assert c["applicable_fraction"] == 1.0
    k = c["conclusion"]
    assert k["spans"] == 1 and k["checked_samples"] == N - 1  # the first has no earlier one
    # ratio = E / ((1 + tol) E + E_f) for an exact decay: just below 1 / (1 + tol)
    assert k["ratio_max"] == pytest.approx(1 / (1 + TOL), rel=1e-3) and k["ratio_max"] < 1
    assert k["within_bound_share"] == 1.0 and k["first_violation_s"] is None
    assert k["energy_floor"] == pytest.approx(HOVER_ENERGY_PER_M2 * 1e-6)
    for name in ("H_U", "H_RRE", "H_EEB", "H_geo", "H_ref", "H_X"):
        assert c["hypotheses"][name]["share"] == 1.0
        assert c["hypotheses"][name]["first_failure_s"] is None
    assert c["static_hypotheses"]["hold"] is True
    assert c["reason_code"] in REASON_CODES


def test_a_slower_decay_than_certified_breaks_it():
    # E decays at 1.2 /s against the certified 2 lambda = 1.6 /s: the ratio grows like
    # exp(0.4 t) / 1.05 and crosses 1 (floor aside) after ln(1.05) / 0.4 = 0.122 s
    t = DT * np.arange(N)
    c = block(energy=30.0 * np.exp(-1.2 * t))
    assert c["held"] is False
    first = c["conclusion"]["first_violation_s"] - T0
    assert first == pytest.approx(math.ceil(math.log(1.05) / 0.4 / DT) * DT, abs=1e-9)


def test_one_rise_beyond_the_tolerance_breaks_it_at_its_sample():
    t = DT * np.arange(N)
    e = decayed(t)
    e[250] *= 1.2  # one sample 20 % above the certified decay
    c = block(energy=e)
    k = c["conclusion"]
    assert c["held"] is False
    assert k["first_violation_s"] == pytest.approx(T0 + 250 * DT)
    assert k["first_violation_ratio"] == pytest.approx(1.2 / 1.05, rel=1e-3)
    assert k["violation_samples"] == 1 and k["ratio_max"] == pytest.approx(1.2 / 1.05, rel=1e-3)
    [episode] = k["violation_episodes"]
    assert episode["start_s"] == pytest.approx(T0 + 2.5) == episode["end_s"]
    assert k["within_bound_share"] == pytest.approx(1 - 1 / (N - 1))
    # within the tolerance it holds
    e[250] = decayed(t[250]) * 1.04
    assert block(energy=e)["held"] is True


def test_a_span_interrupted_by_a_hypothesis_failure_restarts():
    # the energy jumps up by 10x while the EEB fails (samples 100-119), then decays at the
    # certified rate again: the new span starts from the jumped energy and holds
    t = DT * np.arange(N)
    e = decayed(t)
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
    # a reference defect above H_ref's threshold cuts the span the same way
    defect = np.zeros(N)
    defect[100:120] = 1.0
    cut = block(energy=e, defect=defect)
    assert cut["held"] is True and cut["conclusion"]["spans"] == 2
    assert cut["hypotheses"]["H_ref"]["first_failure_s"] == pytest.approx(T0 + 1.0)


def test_a_level_at_the_floor_passes_and_one_at_twice_the_floor_fails():
    # from 1e-3 the energy reaches the floor after about 3 s, then levels off
    t = DT * np.arange(N)
    at_floor = block(energy=np.maximum(decayed(t, 1e-3), FLOOR))
    assert at_floor["held"] is True and at_floor["conclusion"]["ratio_max"] <= 1.0
    twice = block(energy=np.maximum(decayed(t, 1e-3), 2 * FLOOR))
    assert twice["held"] is False
    # it breaks once the level has been held long enough: 2 E_f > 1.05 m + E_f
    k = twice["conclusion"]
    level_from = np.flatnonzero(decayed(t, 1e-3) <= 2 * FLOOR)[0]
    held_for = math.log(1.05 * 2) / (2 * RATE)  # m = 2 E_f exp(-2 lambda dt) = E_f / 1.05
    assert k["first_violation_s"] - T0 == pytest.approx(t[level_from] + held_for, abs=2 * DT)
    # the level at exactly the floor approaches 1 from below: E_f / (1.05 m + E_f)
    assert at_floor["conclusion"]["ratio_max"] > 0.9


def test_the_applied_input_decides_h_u_controller_and_guard_apart():
    sat = np.zeros(N, bool)
    sat[:80] = True  # the start transient saturates
    guard = np.zeros(N, bool)
    guard[300:310] = True  # the motors' guard clips an input the controller did not clip
    c = block(saturated=sat, rre=~sat, guard=guard)
    assert c["held"] is True
    h = c["hypotheses"]["H_U"]
    assert h["share"] == pytest.approx(1 - 90 / N) and h["first_failure_s"] == pytest.approx(T0)
    assert h["controller_clipped_samples"] == 80 and h["guard_clipped_samples"] == 10
    assert c["applicable_fraction"] == pytest.approx(1 - 90 / N)
    assert c["conclusion"]["spans"] == 2
    # below the documented share of checkable samples held is null
    sat[:] = True
    sat[::3] = False
    low = block(saturated=sat)
    assert low["held"] is None and low["reason_code"] == "too_little_checked"
    assert "H_U" in low["reason"]


def test_the_state_set_is_reported_exactly_and_does_not_cut_the_check():
    v_z = np.where((DT * np.arange(N) >= 2.0) & (DT * np.arange(N) < 2.5), 1.3, 0.5)
    c = block(v_z=v_z)
    x = c["hypotheses"]["H_X"]
    assert c["held"] is True and c["conclusion"]["spans"] == 1
    assert "left X" in c["reason"]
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
    assert c["held"] is None and c["reason_code"] == "no_rate"
    assert c["conclusion"]["ratio_max"] is None
    assert c["hypotheses"]["H_EEB"]["share"] == 1.0
    # CCM's law assumes d = d_hat: its bound is 0, so any model error fails H_EEB
    ccm = block(eeb=0.0)
    assert ccm["hypotheses"]["H_EEB"]["share"] == 0.0 and ccm["held"] is None
    assert block(eeb=0.0, err=np.zeros(N))["held"] is True


def test_a_reference_whose_defect_is_not_reported_is_not_certified():
    p = trace()
    del p["reference_defect"]
    c = certificate(p, T0, DT, RATE)
    assert c["held"] is None and c["reason_code"] == "too_little_checked"
    assert c["hypotheses"]["H_ref"]["evaluated"] is False and "H_ref" in c["reason"]


def test_the_floor_is_stated_in_metres_and_settings_are_validated():
    s = CertificateSettings(floor_m=0.01)
    assert s.energy_floor == pytest.approx(HOVER_ENERGY_PER_M2 * 1e-4)
    # a rise of 1e-5 above a decayed energy is invisible under a 1 cm floor, not under 1 mm
    t = DT * np.arange(N)
    e = decayed(t)
    e[-1] += 1e-5
    assert certificate(trace(energy=e), T0, DT, RATE, settings=s)["held"] is True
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


# --- static hypotheses -----------------------------------------------------------------

@pytest.mark.parametrize("kw,code,words", [
    (dict(delay_s=0.01), "unmodelled_delay", "10 ms"),
    (dict(delay_s=0.03, modelled_delay_s=0.04), "delay_model_error", "40 ms"),
    (dict(delay_s=0.04, modelled_delay_s=0.03), "delay_model_error", "30 ms"),
    (dict(motor_tau_s=0.02), "unmodelled_motor_lag", "20 ms"),
    (dict(motor_tau_s=0.02, modelled_motor_tau_s=0.05), "motor_lag_model_error", "50 ms"),
    (dict(disturbance_matched=False), "unmatched_disturbance", "matched channel"),
    (dict(plant_matches_model=False), "plant_mismatch", "model"),
    (dict(state_exact=False), "measurement_noise", "noise"),
])
def test_a_failed_static_hypothesis_makes_it_not_applicable_with_its_reason(kw, code, words):
    static = StaticHypotheses(control_dt=DT, **kw)
    c = block(static=static)
    assert c["held"] is None and c["reason_code"] == code and words in c["reason"]
    assert c["static_hypotheses"]["hold"] is False and c["static_hypotheses"]["failed"][0] == code
    # the conclusion is still reported
    assert c["conclusion"]["ratio_max"] is not None


def test_delays_are_compared_in_whole_control_steps_with_a_sign():
    dt = 0.0002
    exact = StaticHypotheses(delay_s=0.03, modelled_delay_s=150 * dt, control_dt=dt)
    assert 0.03 - 150 * dt != 0.0  # floating point: the reason for whole steps
    assert exact.hold and exact.to_dict()["unmodelled_delay_s"] == 0.0
    over = StaticHypotheses(delay_s=0.03, modelled_delay_s=0.04, control_dt=dt).to_dict()
    under = StaticHypotheses(delay_s=0.04, modelled_delay_s=0.03, control_dt=dt).to_dict()
    assert over["unmodelled_delay_steps"] == -50 and under["unmodelled_delay_steps"] == 50
    assert over["unmodelled_delay_s"] == pytest.approx(-0.01)
    assert under["unmodelled_delay_s"] == pytest.approx(0.01)


def test_static_hypotheses_are_reported():
    s = StaticHypotheses(delay_s=0.01, state_exact=False, control_dt=DT)
    c = certificate(trace(), T0, DT, RATE, static=s)
    st = c["static_hypotheses"]
    assert st["hold"] is False and st["failed"] == ["unmodelled_delay", "measurement_noise"]
    assert st["unmodelled_delay_s"] == pytest.approx(0.01) and st["state_exact"] is False
    assert c["reason_code"] == "unmodelled_delay" and "noise" in c["reason"]


# --- diagnostics ---------------------------------------------------------------------

def test_an_episode_no_diagnostic_explains_is_unexplained():
    t = DT * np.arange(N)
    e = decayed(t)
    e[250:260] *= 1.5  # a rise with no residual reported anywhere: a missing hypothesis
    c = block(energy=e, end_of_hold_excess=np.zeros(N))
    assert c["held"] is False and c["reason_code"] == "unexplained"
    [episode] = c["conclusion"]["violation_episodes"]
    assert episode["explained_by"] == [] and c["conclusion"]["unexplained_episodes"] == 1
    assert "no diagnostic" in c["reason"]



def test_outside_the_hypotheses_an_episode_is_explained_by_the_failed_hypothesis():
    """The same unexplained rise on a flight with an unmodelled delay: not applicable, and
    its episode names the delay (the conclusion is telemetry there, not a finding)."""
    t = DT * np.arange(N)
    e = decayed(t)
    e[250:260] *= 1.5
    static = StaticHypotheses(control_dt=DT, delay_s=0.01)
    c = block(energy=e, end_of_hold_excess=np.zeros(N), static=static)
    assert c["held"] is None and c["reason_code"] == "unmodelled_delay"
    [episode] = c["conclusion"]["violation_episodes"]
    assert episode["explained_by"] == ["unmodelled_delay"]
    assert c["conclusion"]["unexplained_episodes"] == 0

def _slower_from(k0: int, rate_factor: float = 0.99) -> np.ndarray:
    """Exact decay until sample k0, then a decay at rate_factor of the certified one (the
    running minimum of the decay-weighted energy stays at k0)."""
    t = DT * np.arange(N)
    e = decayed(t)
    e[k0:] = e[k0] * np.exp(-2 * RATE * rate_factor * (t[k0:] - t[k0]))
    return e


def test_an_episode_with_end_of_hold_failures_is_explained_by_them():
    e = _slower_from(230)
    e[250:260] *= 1.5
    excess = np.zeros(N)
    # the end-of-hold excess that, summed over (230, 250], gives the violation at 250
    violation = e[250] - 1.05 * decayed(DT * 250) * np.exp(0) - FLOOR
    excess[240] = 2.0 * violation / DT
    c = block(energy=e, end_of_hold_excess=excess)
    assert c["held"] is False and c["reason_code"] == "conclusion_violated"
    assert c["conclusion"]["violation_episodes"][0]["explained_by"] == ["end_of_hold"]
    assert "end of the hold" in c["reason"]
    d = c["diagnostics"]["end_of_hold"]
    thr = DiagnosticThresholds.derive(RATE, FLOOR, TOL, DT).threshold("end_of_hold")
    assert d["max_over_threshold"] == pytest.approx(excess[240] / thr)
    assert d["held_share"] == pytest.approx(1 - 1 / N)
    # an excess after the episode, before the decay slowed, or too small does not explain it
    for k, size in ((300, excess[240]), (100, excess[240]), (240, 0.01 * excess[240])):
        other = np.zeros(N)
        other[k] = size
        assert block(energy=e, end_of_hold_excess=other)["reason_code"] == "unexplained"


def test_a_reference_defect_below_h_ref_can_explain_a_violation_near_the_floor():
    """A level 15 % above the floor breaks the conclusion by about 0.15 E_f; a defect just
    under H_ref's threshold all along contributes about 2 sqrt(E) delta / (2 lambda), more
    than that: it explains the episode, and without it nothing does."""
    t = DT * np.arange(1000)  # 10 s: the level is held long enough to break the bound
    e = np.maximum(decayed(t, 1e-3), 1.15 * FLOOR)
    delta = 0.99 * DiagnosticThresholds.derive(RATE, FLOOR, TOL, DT).reference
    p = trace_of(t, e)
    c = certificate({**p, "reference_defect": np.full(len(t), delta)}, T0, DT, RATE)
    assert c["hypotheses"]["H_ref"]["share"] == 1.0 and c["held"] is False
    assert all(ep["explained_by"] == ["reference"]
               for ep in c["conclusion"]["violation_episodes"])
    assert certificate(p, T0, DT, RATE)["reason_code"] == "unexplained"


def test_the_sampled_data_excess_is_read_from_the_energy_and_explains_nothing():
    t = DT * np.arange(N)
    e = decayed(t)
    e[250:260] *= 1.5
    c = block(energy=e)
    d = c["diagnostics"]["sampled_data"]
    # one estimator period (here a control step) into the rise: 0.5 E(2.5 s) / E_f
    assert d["max"] == pytest.approx(0.5 * decayed(2.5) / FLOOR, rel=1e-3)
    assert c["conclusion"]["violation_episodes"][0]["explained_by"] == []
    # an exact decay has none
    assert block()["diagnostics"]["sampled_data"]["max"] == pytest.approx(0.0, abs=1e-6)


def _integrate(rate, energy0, drift, dt=1e-4, steps=200_000):
    """E on [0, steps dt] from dE/dt = -2 rate E + drift(E) (explicit Euler, fine step)."""
    e = np.empty(steps)
    e[0] = energy0
    for k in range(1, steps):
        e[k] = e[k - 1] + dt * (-2 * rate * e[k - 1] + drift(e[k - 1]))
    return dt * np.arange(steps), e


@pytest.mark.parametrize("energy0", [30.0, 1e-3, 2e-5])
def test_the_end_of_hold_threshold_is_what_the_floor_covers(energy0):
    """dE/dt = -2 lambda E + 2 e: a persistent RRE excess just below its threshold,
    e = lambda E_f (at it, E tends to the bound itself and rounding decides), keeps the
    conclusion from any energy; three times it breaks the conclusion."""
    thr = DiagnosticThresholds.derive(RATE, FLOOR, TOL, DT).threshold("end_of_hold")
    t, e = _integrate(RATE, energy0, lambda E: 2 * 0.99 * thr)
    assert certificate(trace_of(t, e), 0.0, t[1] - t[0], RATE)["held"] is True
    t, e = _integrate(RATE, energy0, lambda E: 2 * 3 * thr)
    assert certificate(trace_of(t, e), 0.0, t[1] - t[0], RATE)["held"] is False
    # an excess proportional to E compounds: 10 % of lambda E leaves the 5 % band (far
    # enough above the floor, which absorbs it)
    t, e = _integrate(RATE, energy0, lambda E: 2 * 0.1 * RATE * E)
    if energy0 >= 1e-3:
        assert certificate(trace_of(t, e), 0.0, t[1] - t[0], RATE)["held"] is False


#: The energy from which a reference defect delta bites the most: sqrt(m) = delta /
#: (lambda tol), at H_ref's threshold m = E_f / (tol (1 + tol)).
WORST_START = FLOOR / (TOL * (1 + TOL))


@pytest.mark.parametrize("energy0", [30.0, 1e-2, WORST_START])
def test_the_reference_threshold_is_what_the_floor_covers(energy0):
    """sqrt(E) obeying dy/dt = -lambda y + delta (the unmatched defect's worst case): at
    H_ref's threshold the conclusion holds from any energy; at twice the threshold it breaks
    from the energy where the cross term bites the most."""
    thr = DiagnosticThresholds.derive(RATE, FLOOR, TOL, DT).reference

    def run(delta, e0):
        t, y = _integrate(RATE / 2, math.sqrt(e0), lambda y: delta, steps=100_000,
                          dt=2e-4)  # y' = -lambda y + delta, Euler on y
        return certificate(trace_of(t, y * y), 0.0, t[1] - t[0], RATE)

    assert run(0.99 * thr, energy0)["held"] is True
    assert run(2 * thr, 4 * WORST_START)["held"] is False


def trace_of(t, e):
    n = len(t)
    return {"t_rel": t, "energy": e, "saturated": np.zeros(n, bool), "rre_ok": np.ones(n, bool),
            "geodesic_ok": np.ones(n, bool), "estimation_error": np.zeros(n),
            "eeb": np.full(n, 0.1), "x": np.tile([5.0, 5.0, 0.1, 0.5, 0.0, 0.2], (n, 1)),
            "reference_defect": np.zeros(n)}


# --- a predictor: the input acts D samples later --------------------------------------

def test_with_a_predictor_the_true_energy_and_the_acting_time_decide():
    D = 5
    t = DT * np.arange(N)
    law = decayed(t)  # the predicted state's energy decays exactly
    true = decayed(t)
    true[200:210] *= 1.5  # the true state's does not
    d_true = np.zeros((N, 2))
    d_check = np.zeros((N, 2))
    d_check[100] = 0.3  # the estimate at sample 100 is wrong where its input acts, 105
    p = trace(energy=law, energy_true=true, d_true=d_true, d_check=d_check)
    del p["estimation_error"]
    c = certificate(p, T0, DT, RATE, delay_samples=D)
    assert c["conclusion"]["energy"] == "true_state" and c["held"] is False
    assert c["conclusion"]["first_violation_s"] == pytest.approx(T0 + 2.0)
    # H_EEB of sample 100 fails, and it cuts the check at sample 105 (where it acts)
    assert c["hypotheses"]["H_EEB"]["first_failure_s"] == pytest.approx(T0 + 1.0)
    tr = certificate_trace(p, T0, RATE, delay_samples=D)
    assert not tr["applicable"][105] and tr["applicable"][100]
    assert not tr["applicable"][:D].any()  # the hover input flies the first D samples
    assert c["law_delay_samples"] == D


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
    # where a violation starts the ratio is just above 1: the event keeps its excess
    summary["certificate"]["conclusion"]["first_violation_ratio"] = 1.000312
    assert (1.4, "certificate broken (ratio 1.00031)") in certificate_events(summary)
    flipped = {"status": "flipped", "end_time_s": 0.35, "reason": "the vehicle flipped",
               "crash": None, "certificate": {}}
    assert certificate_events(flipped) == [(0.35, "flipped: the vehicle flipped")]


def test_the_trace_gives_the_ratio_and_the_failed_spans():
    sat = np.zeros(N, bool)
    sat[10:20] = True
    tr = certificate_trace(trace(saturated=sat), T0, RATE)
    assert tr["failed_spans"] == [(pytest.approx(T0 + 0.1), pytest.approx(T0 + 0.19), "H_U")]
    assert np.isnan(tr["ratio"][[0, 10, 20]]).all()
    np.testing.assert_allclose(tr["ratio"][21:], 1 / (1 + TOL), rtol=1e-3)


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

def recompute(z, rate: float, floor: float, tol: float, defect_threshold: float):
    """Theorem 1's conclusion by a plain loop over rollout.npz (no production code): a
    sample is checked when it and its predecessor have an input neither the controller nor
    the motor guard clipped, satisfy the RRE condition, have ||d_est - d_true|| <= eeb, a
    converged geodesic and a reference defect within the threshold; m tracks min over the
    span's earlier samples of E(s) exp(-2 rate (t - s)), and the bound is (1 + tol) m + E_f."""
    t, e = z["t"], z["energy"]
    ok = []
    for k in range(len(t)):
        err = math.hypot(z["d_est"][k][0] - z["d_true"][k][0],
                         z["d_est"][k][1] - z["d_true"][k][1])
        good = (not z["saturated"][k]) and (not z["guard_clipped"][k]) \
            and bool(z["rre_satisfied"][k]) and bool(z["geodesic_converged"][k]) \
            and math.isfinite(e[k]) and not z["reference_defect"][k] > defect_threshold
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
            r = e[k] / ((1 + tol) * m + floor)
            worst = max(worst, r)
            if r > 1 and first is None:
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
    held, first, worst = recompute(arrays, k["rate"], k["energy_floor"], k["tolerance"],
                                   c["hypotheses"]["H_ref"]["threshold"])
    assert c["held"] is held
    if first is None:
        assert k["first_violation_s"] is None
    else:
        assert abs(k["first_violation_s"] - first) <= 0.0002 + 1e-9  # one control sample
    assert k["ratio_max"] == pytest.approx(worst, rel=0.01)
    # the rollout's per-sample arrays give the same block as the run's statistics
    ro = Rollout.load(out / "rollout.npz")
    again = certificate(rollout_per_sample(ro), 0.0, 0.0002, k["rate"])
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
    np.testing.assert_allclose(r.ravel(), 1 / (1 + TOL), rtol=1e-3)
    t, f = rrd.read_scalar_series(path, "certificate/hypotheses_failed")
    np.testing.assert_array_equal(np.flatnonzero(f.ravel()), np.arange(20, 25))


def test_violations_close_together_are_one_episode():
    t = DT * np.arange(N)
    e = 30.0 * np.exp(-2 * RATE * t)
    e[200:210:2] *= 1.2  # every other sample for 0.1 s: one episode (gaps 0.02 s)
    e[350] *= 1.3  # a second one 1.4 s later
    k = block(energy=e)["conclusion"]
    assert [[round(ep["start_s"] - T0, 6), round(ep["end_s"] - T0, 6)]
            for ep in k["violation_episodes"]] == [[2.0, 2.08], [3.5, 3.5]]
    assert k["violation_episodes"][1]["ratio_max"] == pytest.approx(1.3 / 1.05, rel=1e-3)
    assert k["violation_episode_count"] == 2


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


# --- flights: what the block says about the settings and the applied input -------------

class _Overdriving:
    """A controller that commands 9 N per rotor (above U's 7.15 N) on its first 10 samples,
    hover after, and reports a rate and an energy so the block is checked."""

    name, rate = "overdriving", RATE

    def reset(self, t0, x0, control_dt):
        self.k, self.x0 = 0, np.asarray(x0, float)

    def command(self, t, x):
        from decm_mj.dynamics.model import PlanarQuadrotor
        from decm_mj.types import ControlOutput

        self.k += 1
        u = np.full(2, 9.0) if self.k <= 10 else PlanarQuadrotor().hover_input()
        return ControlOutput(u, self.x0, u, energy=1.0)


def test_a_command_the_guard_clips_fails_h_u_and_is_counted():
    from decm_mj.simulation.loop import simulate

    ro = simulate(_Overdriving(), x0=[5.0, 5.0, 0, 0, 0, 0], duration=0.01, disturbance=None,
                  log_dt=0.0002)
    s = ro.summary
    h = s["certificate"]["hypotheses"]["H_U"]
    assert s["guard_clipped_samples"] == 10 and s["saturated_samples"] == 0
    assert h["guard_clipped_samples"] == 10 and h["controller_clipped_samples"] == 0
    assert h["share"] == pytest.approx(1 - 10 / s["control_samples"])
    assert ro.guard_clipped[:10].all() and not ro.guard_clipped[10:].any()
    # no reference defect reported: H_ref is not evaluated, held is null
    assert s["certificate"]["held"] is None
    assert s["certificate"]["hypotheses"]["H_ref"]["evaluated"] is False


@pytest.mark.parametrize("flags,code,words", [
    (["--delay-ms", "30", "--predictor", "model"], None, None),
    (["--delay-ms", "30", "--predictor", "model", "--assumed-delay-ms", "40"],
     "delay_model_error", "40 ms"),
    (["--delay-ms", "10", "--filter-kf", "30"], "unmodelled_delay", "10 ms"),
    (["--disturbance", "gust"], "unmatched_disturbance", "body force"),
])
def test_the_static_hypotheses_of_a_flight_follow_its_settings(tmp_path, flags, code, words):
    from decm_mj import cli

    out = tmp_path / "f"
    assert cli.main(["run", "--law", "cancel", "--duration", "0.1", "--quiet",
                     "--no-recording", *flags, "--out", str(out)]) in (0, 1)
    c = json.loads((out / "summary.json").read_text())["certificate"]
    st = c["static_hypotheses"]
    if code is None:  # the predictor models the delay: taken after the controller's reset
        assert st["hold"] is True and st["unmodelled_delay_s"] == 0.0
        assert st["modelled_delay_s"] == pytest.approx(0.03)
        assert c["law_delay_samples"] == 150 and c["conclusion"]["energy"] == "true_state"
    else:
        assert c["held"] is None and c["reason_code"] == code and words in c["reason"]


# --- samples the certificate does not check: an unmatched force, another controller ------

@pytest.mark.parametrize("key, name", [("not_checked", "H_primary"),
                                       ("unmatched_acting", "H_matched")])
def test_samples_marked_not_checked_are_never_counted_and_the_rest_is_checked(key, name):
    # the energy jumps 10x on the marked samples 100-159 (a push, or the recovery flying),
    # then decays at the certified rate again: the marked samples are outside every span, the
    # jump is not a violation, and the samples after them are checked from the new level
    t = DT * np.arange(N)
    e = decayed(t)
    e[100:] *= 10.0
    mask = np.zeros(N, bool)
    mask[100:160] = True
    c = block(energy=e, **{key: mask})
    k = c["conclusion"]
    assert c["held"] is True and k["spans"] == 2
    assert k["checked_samples"] == (100 - 1) + (N - 160 - 1)
    assert c["applicable_fraction"] == pytest.approx(1 - 60 / N)
    h = c["hypotheses"][name]
    assert h["share"] == pytest.approx(1 - 60 / N)
    assert h["first_failure_s"] == pytest.approx(T0 + 1.0)
    tr = certificate_trace(trace(energy=e, **{key: mask}), T0, RATE)
    assert not tr["applicable"][mask].any() and np.isnan(tr["ratio"][mask]).all()
    assert tr["applicable"][~mask].all()
    assert [s[2] for s in tr["failed_spans"]] == [name]
    # without the mask the same jump is a violation
    assert block(energy=e)["held"] is False
    # a marked sample that violates the decay is not checked either
    bad = decayed(t)
    bad[130] *= 5.0
    assert block(energy=bad, **{key: mask})["held"] is True


def test_an_unmatched_force_where_a_delayed_input_acts_cuts_the_command_that_flies_into_it():
    D = 5
    acting = np.zeros(N, bool)
    acting[200:210] = True
    p = trace(unmatched_acting=acting, d_true=np.zeros((N, 2)), d_check=np.zeros((N, 2)))
    del p["estimation_error"]
    tr = certificate_trace(p, T0, RATE, delay_samples=D)
    # the hypothesis of the input computed at k decides the sample k + D where it acts:
    # in acting time, samples 200-209 are the ones the force acts on
    assert not tr["applicable"][200:210].any()
    assert tr["applicable"][D:200].all() and tr["applicable"][210:].all()


def test_too_many_samples_flown_by_another_controller_leave_too_little_checked():
    mask = np.zeros(N, bool)
    mask[50:300] = True
    c = block(not_checked=mask)
    assert c["held"] is None and c["reason_code"] == "too_little_checked"
    assert "H_primary" in c["reason"]


def test_a_timed_unmatched_force_keeps_the_static_hypotheses():
    from decm_mj.dynamics.body_forces import GustField, Push
    from decm_mj.simulation.certificate_static import static_hypotheses
    from decm_mj.simulation.config import SimulationConfig

    config = SimulationConfig(duration=1.0)
    timed = static_hypotheses(config, disturbance=Push())
    assert timed.hold and not timed.disturbance_matched and timed.unmatched_timed
    assert timed.to_dict()["unmatched_timed"] is True
    gust = static_hypotheses(config, disturbance=GustField())
    assert gust.failures() == ["unmatched_disturbance"] and not gust.unmatched_timed
    matched = static_hypotheses(config, disturbance=Push(channel="matched"))
    assert matched.hold and matched.disturbance_matched and not matched.unmatched_timed


def test_a_short_body_push_is_checked_outside_its_samples(tmp_path):
    from decm_mj import cli

    out = tmp_path / "f"
    assert cli.main(["run", "--law", "cancel", "--duration", "0.4", "--quiet",
                     "--no-recording", "--disturbance", "push", "--disturbance-option",
                     "time=0.1", "--disturbance-option", "duration=0.05",
                     "--disturbance-option", "magnitude=0.5", "--out", str(out)]) == 0
    c = json.loads((out / "summary.json").read_text())["certificate"]
    assert c["static_hypotheses"]["hold"] is True
    assert c["static_hypotheses"]["unmatched_timed"] is True
    h = c["hypotheses"]["H_matched"]
    # 0.05 s of a 0.4 s flight at 0.2 ms (the push's window in whole control periods)
    assert h["share"] == pytest.approx(1 - 250 / 2000, abs=1 / 2000)
    assert h["first_failure_s"] == pytest.approx(0.1, abs=2e-4)
    # no longer outside the theorem as a whole (this short start is too little checked)
    assert c["reason_code"] != "unmatched_disturbance"
