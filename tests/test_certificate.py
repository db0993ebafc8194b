"""Certificate telemetry on constructed flights: a flight that keeps Theorem 1's promise,
one that leaves X, one that saturates, one that breaks the energy bound; the events on the
recording's timeline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.params import STATE_NAMES, STATE_SET
from decm_mj.recording import rrd
from decm_mj.simulation.certificate import (
    CertificateSettings,
    certificate,
    certificate_events,
)
from decm_mj.simulation.rollout import Rollout

DT = 0.01
T0 = 0.5
N = 400  # 4 s


def flight(v_z=None, saturated=None, ratio=None):
    """A constructed flight inside X (v_z on the edge +1 of X, like tasks 1 and 2), with
    optional replacements of v_z (N,), the saturation flags (N,) and the energy ratio."""
    t = T0 + DT * np.arange(N)
    x = np.tile([5.0, 5.0, 0.1, 0.5, 1.0, 0.2], (N, 1))
    x[:, 4] = 1.0 + 0.001 * np.sin(20 * (t - T0))  # millimetre-per-second errors beyond v_z = 1
    if v_z is not None:
        x[:, 4] = v_z
    sat = np.zeros(N, bool) if saturated is None else saturated
    r = 0.9 * np.exp(-(t - T0)) if ratio is None else ratio
    return dict(t=t, x=x, saturated=sat, t0=T0, control_dt=DT, ratio_t=t[1:], ratio=r[1:],
                eeb_violations=0, first_eeb_violation_s=None)


def test_a_flight_on_the_edge_of_x_with_millimetre_errors_holds():
    c = certificate(**flight())
    assert c["held"] is True and c["broken_by"] == []
    assert c["slack"]["v_z"] == pytest.approx(0.05 * 2.0)  # 5 % of X's v_z width [-1, 1]
    assert c["tolerance"] == 0.05 and c["settle_s"] == 1.0
    # it is outside X itself about half of the time (by at most 1 mm/s)
    assert 1.5 < c["time_outside_X_s"] < 2.5
    assert c["max_excursion_beyond_X"]["v_z"] == pytest.approx(0.001, rel=1e-3)
    assert c["max_excursion_beyond_X"]["p_x"] == 0.0
    assert c["first_exit_time_s"] == pytest.approx(T0 + DT)
    assert c["first_break_time_s"] is None
    assert c["saturated_fraction"] == 0.0 and c["first_saturation_time_s"] is None
    assert c["energy_bound_ratio_max"] == pytest.approx(0.9 * math.exp(-DT))
    assert c["eeb_violations"] == 0


def test_leaving_x_beyond_the_slack_after_settling_breaks_it():
    t = T0 + DT * np.arange(N)
    v_z = np.where((t - T0 >= 2.0) & (t - T0 < 2.5), 1.3, 0.5)  # 0.3 m/s beyond X for 0.5 s
    c = certificate(**flight(v_z=v_z))
    assert c["held"] is False and c["broken_by"] == ["X"]
    assert c["time_outside_X_s"] == pytest.approx(0.5)
    assert c["first_exit_time_s"] == pytest.approx(T0 + 2.0)
    assert c["first_break_time_s"] == pytest.approx(T0 + 2.0)
    assert c["max_excursion_beyond_X"]["v_z"] == pytest.approx(0.3)
    # the same excursion inside the first second does not count
    early = np.where(t - T0 < 0.5, 1.3, 0.5)
    c = certificate(**flight(v_z=early))
    assert c["held"] is True and c["time_outside_X_s"] == pytest.approx(0.5)


def test_saturation_after_settling_breaks_it_and_is_counted():
    t = T0 + DT * np.arange(N)
    sat = (t - T0 < 0.3) | (np.abs(t - T0 - 3.0) < 1e-9)
    c = certificate(**flight(saturated=sat))
    assert c["held"] is False and c["broken_by"] == ["saturation"]
    assert c["saturated_fraction"] == pytest.approx(np.count_nonzero(sat) / N)
    assert c["first_saturation_time_s"] == pytest.approx(T0)
    assert c["first_break_time_s"] == pytest.approx(T0 + 3.0)
    only_early = certificate(**flight(saturated=t - T0 < 0.3))
    assert only_early["held"] is True and only_early["saturated_fraction"] == 0.3 / 4.0


def test_the_energy_ratio_beyond_the_tolerance_breaks_it():
    t = T0 + DT * np.arange(N)
    within = certificate(**flight(ratio=np.full(N, 1.04)))
    assert within["held"] is True
    over = certificate(**flight(ratio=np.where(t - T0 > 3.0, 1.2, 0.5)))
    assert over["held"] is False and over["broken_by"] == ["energy"]
    assert over["energy_bound_ratio_max"] == 1.2
    assert over["energy_bound_ratio_max_after_settle"] == 1.2
    assert over["first_break_time_s"] == pytest.approx(T0 + 3.0 + DT, abs=1e-9)


def test_without_an_energy_or_an_estimator_the_fields_are_null():
    f = flight()
    f.update(ratio_t=np.zeros(0), ratio=np.zeros(0), eeb_violations=None)
    c = certificate(**f)
    assert c["held"] is None and c["energy_bound_ratio_max"] is None
    assert c["eeb_violations"] is None and c["first_eeb_violation_time_s"] is None


def test_settings_are_validated_and_scale_the_slack():
    with pytest.raises(ValueError, match="slack_fraction"):
        CertificateSettings(slack_fraction=-0.1)
    s = CertificateSettings(slack_fraction=0.1)
    np.testing.assert_allclose(s.slack(), 0.1 * (STATE_SET.hi - STATE_SET.lo))
    assert set(certificate(**flight(), settings=s)["slack"]) == set(STATE_NAMES)


def test_events_are_sorted_and_name_the_crash():
    summary = {"status": "crashed", "end_time_s": 6.8,
               "crash": {"time_s": 6.8, "obstacle": "obstacle2", "impact_speed_m_s": 1.3},
               "certificate": {"first_exit_time_s": 0.2, "first_break_time_s": 1.4,
                               "broken_by": ["energy"], "first_saturation_time_s": None,
                               "first_eeb_violation_time_s": None}}
    assert certificate_events(summary) == [
        (0.2, "first exit from X"), (1.4, "certificate broken (energy)"),
        (6.8, "crash into obstacle2 at 1.3 m/s")]
    flipped = {"status": "flipped", "end_time_s": 0.35, "reason": "the vehicle flipped",
               "crash": None, "certificate": {}}
    assert certificate_events(flipped) == [(0.35, "flipped: the vehicle flipped")]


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
