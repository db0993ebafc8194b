"""The selectable control laws (decm_mj.controllers.law.LAWS, docs/control-laws.md).

``cancel`` sets u = u* - d_check + k' with k' the min-norm solution of the nominal
condition phi0(0) + phi1^T k' <= 0. Checked here: the algebra (the same inequality as the
paper's, equality when active, min-norm among the cancelling inputs), the cases where it
must equal the paper's min-norm law, the robust Riemann energy inequality re-evaluated from
the logged states of a closed-loop flight (fresh geodesic solves), determinism, and that
``law="min-norm"`` is the default bitwise.
"""

import subprocess
import sys

import numpy as np
import pytest

from decm_mj.controllers.contraction import ContractionSettings, make_controller
from decm_mj.controllers.law import (
    LAW_CANCEL,
    LAW_MIN_NORM,
    LAWS,
    contraction_law,
    law_code,
    law_correction,
    min_norm_correction,
    min_norm_law,
    rre_terms,
)
from decm_mj.dynamics.disturbance import ConstantDisturbance
from decm_mj.geodesic.solver import GeodesicSolver
from decm_mj.planning.reference import climb_and_turn_reference
from decm_mj.simulation.loop import simulate

DT = 2e-4
OFFSET = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.0])
U_MIN, U_MAX = np.zeros(2), np.full(2, 7.15149)
Z = np.zeros(2)  # d_ref: no learned disturbance in the reference


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(15)


def test_law_names_and_codes():
    assert LAWS[0] == "min-norm"  # the default is the paper's law
    assert (law_code("min-norm"), law_code("cancel")) == (LAW_MIN_NORM, LAW_CANCEL)
    with pytest.raises(ValueError, match="'sliding'"):
        law_code("sliding")
    with pytest.raises(ValueError, match="'sliding'"):
        ContractionSettings(law="sliding")


def test_cancel_satisfies_the_same_inequality_with_equality_when_active(rng):
    """phi0(d) + phi1^T k = phi0(0) + phi1^T k' : zero when phi0(0) > 0, phi0(0) otherwise."""
    active = 0
    for _ in range(400):
        phi1 = rng.normal(size=2)
        d = rng.normal(0.0, 2.0, 2)
        phi0 = rng.normal(0.0, 5.0)
        k = law_correction(LAW_CANCEL, phi0, phi1, d, Z)
        nominal = phi0 - phi1 @ d
        value = phi0 + phi1 @ k
        scale = max(1.0, abs(phi0), abs(phi1 @ d))
        if nominal > 0:
            active += 1
            assert value == pytest.approx(0.0, abs=1e-12 * scale)
        else:
            np.testing.assert_array_equal(k, -d)  # k' = 0: pure cancellation
            assert value == pytest.approx(nominal, abs=1e-12 * scale)
            assert value <= 1e-12 * scale
    assert 50 < active < 350  # both branches exercised


def test_cancel_relative_to_the_reference_disturbance(rng):
    """k = -(d_check - d_ref) + k': the same inequality for any d_ref; d_check = d_ref gives
    the paper's law bitwise (the reference already accounts for the whole estimate)."""
    for _ in range(200):
        phi0, phi1 = rng.normal(0.0, 5.0), rng.normal(size=2)
        d, d_ref = rng.normal(size=2), rng.normal(size=2)
        k = law_correction(LAW_CANCEL, phi0, phi1, d, d_ref)
        nominal = phi0 - phi1 @ (d - d_ref)
        scale = max(1.0, abs(phi0), abs(phi1 @ d), abs(phi1 @ d_ref))
        assert phi0 + phi1 @ k == pytest.approx(min(nominal, 0.0) if nominal <= 0 else 0.0,
                                                abs=1e-12 * scale)
        assert (law_correction(LAW_CANCEL, phi0, phi1, d, d.copy()).tobytes()
                == law_correction(LAW_MIN_NORM, phi0, phi1, d, d_ref).tobytes())


def test_cancel_is_the_min_norm_point_among_cancelling_inputs(rng):
    """k + d is the smallest correction beyond cancellation that satisfies the condition."""
    for _ in range(100):
        phi1, d = rng.normal(size=2), rng.normal(size=2)
        phi0 = phi1 @ d + rng.uniform(0.1, 5.0)  # nominal condition active
        k_prime = law_correction(LAW_CANCEL, phi0, phi1, d, Z) + d
        perp = np.array([-phi1[1], phi1[0]])
        for s in rng.normal(size=5):
            other = k_prime + s * perp  # also on the constraint line
            assert np.linalg.norm(other) >= np.linalg.norm(k_prime) - 1e-12


def test_cancel_equals_the_paper_law_where_they_must(rng):
    """d_check = 0: bitwise the min-norm correction. d_check parallel to phi1 with both
    conditions active: the same input (the compensation then lies along phi1 anyway)."""
    for _ in range(200):
        phi0, phi1 = rng.normal(0.0, 5.0), rng.normal(size=2)
        zero = np.zeros(2)
        assert (law_correction(LAW_CANCEL, phi0, phi1, zero, zero).tobytes()
                == law_correction(LAW_MIN_NORM, phi0, phi1, zero, zero).tobytes())
        d = rng.normal() * phi1
        phi0 = max(phi0, 0.0) + max(phi1 @ d, 0.0) + 0.1  # phi0 > 0 and phi0 - phi1.d > 0
        np.testing.assert_allclose(law_correction(LAW_CANCEL, phi0, phi1, d, Z),
                                   law_correction(LAW_MIN_NORM, phi0, phi1, d, Z),
                                   rtol=1e-12, atol=1e-12)


def test_cancel_differs_from_the_paper_law_off_phi1(rng):
    """The paper law puts the whole compensation along phi1; cancel removes d on both
    rotors, so their inputs differ by d's component orthogonal to phi1."""
    phi1 = np.array([1.0, 1.0])
    d = np.array([-0.5, 0.5])  # orthogonal to phi1: phi0(d) = phi0(0)
    phi0 = 2.0
    k_paper = law_correction(LAW_MIN_NORM, phi0, phi1, d, Z)
    k_cancel = law_correction(LAW_CANCEL, phi0, phi1, d, Z)
    np.testing.assert_allclose(k_cancel - k_paper, -d, atol=1e-15)


def test_saturation_is_reported_and_the_condition_re_evaluated():
    phi1, d = np.array([1.0, -1.0]), np.array([-3.0, 0.0])
    u_ref = np.array([6.0, 2.0])
    u, saturated, satisfied = contraction_law("cancel", 0.5, phi1, d, u_ref, U_MIN, U_MAX)
    assert saturated and u[0] == U_MAX[0]
    assert satisfied == (0.5 + phi1 @ (u - u_ref) <= 1e-9)
    u2, sat2, ok2 = contraction_law("min-norm", 0.5, phi1, d, u_ref, U_MIN, U_MAX)
    assert (u2, sat2, ok2)[1:] == min_norm_law(0.5, phi1, u_ref, U_MIN, U_MAX)[1:]


# ------------------------------------------------------------------ closed loop
@pytest.fixture(scope="module")
def reference():
    return climb_and_turn_reference(duration=1.0)


#: a constant matched disturbance, unequal on the rotors (not along phi1)
FIELD = ConstantDisturbance((-0.6, -0.9))


def _learned_field(x):
    """A smooth stand-in for a learned model (..., 6) -> (..., 2) N (d_ref = d_hat(x*) != 0)."""
    x = np.asarray(x, dtype=float)
    return np.stack([-0.4 + 0.05 * x[..., 0], -0.7 - 0.04 * x[..., 3]], axis=-1)


def _fly(metric, reference, law=None, kind="de-ccm", duration=0.4, learned_model=None):
    kw = {} if law is None else {"law": law}
    ctrl = make_controller(kind, metric, reference, learned_model=learned_model, **kw)
    x0 = reference.sample(np.array([0.0]))[0][0] + OFFSET
    ro = simulate(ctrl, reference=reference, x0=x0, disturbance=FIELD, duration=duration,
                  log_dt=DT, estimator_dt=ctrl.estimator_dt)
    return ctrl, ro


def _arrays(ro):
    return {k: getattr(ro, k) for k in ("t", "x", "x_ref", "u", "u_cmd", "u_ref", "energy",
                                         "d_true", "d_learned", "d_est", "eeb",
                                         "saturated", "geodesic_converged")}


@pytest.fixture(scope="module")
def cancel_run(metric, reference):
    return _fly(metric, reference, "cancel")


@pytest.fixture(scope="module")
def cancel_learned_run(metric, reference):
    return _fly(metric, reference, "cancel", learned_model=_learned_field)


@pytest.mark.parametrize("run", ["cancel_run", "cancel_learned_run"])
def test_cancel_flight_satisfies_the_robust_energy_inequality_on_recorded_states(
        metric, reference, run, request):
    """At every unsaturated logged sample (every control sample: log_dt = control_dt), a
    fresh geodesic solve from (x*, x) and the logged d_check, EEB give
    phi0 + phi1^T (u_cmd - u*) <= 0 to the solver's tolerance; the command cancels
    d_check - d_hat(x*) on both rotors (d_hat(x*) = 0 without learning)."""
    ctrl, ro = request.getfixturevalue(run)
    s = ro.summary
    assert s["status"] == "ok"
    assert s["rre_violations"] <= s["saturated_samples"] == int(ro.saturated[:-1].sum())
    solver = GeodesicSolver(metric)
    assert len(ro) < 4096 and np.allclose(ro.t, np.arange(len(ro)) * DT)
    xdot = ctrl._tab_xdot  # the reference derivative the controller used, row k = sample k
    checked, active = 0, 0
    worst = -np.inf
    for i in range(0, len(ro), 4):
        if ro.saturated[i] or not ro.geodesic_converged[i]:
            continue
        x, x_ref = ro.x[i], ro.x_ref[i]
        solver.reset()
        assert solver.solve(x_ref, x)
        gs0, gs1 = solver.gamma_s0.copy(), solver.gamma_s1.copy()
        assert solver.energy == pytest.approx(ro.energy[i], rel=1e-6, abs=1e-10)
        phi0, phi1 = rre_terms(metric.M(x) @ gs1, metric.M(x_ref) @ gs0, ctrl.plant.f(x),
                               ctrl._B, ro.u_ref[i], ro.d_est[i], xdot[i], ro.eeb[i],
                               ctrl.rate, solver.energy)
        value = phi0 + phi1 @ (ro.u_cmd[i] - ro.u_ref[i])
        scale = abs(phi0) + np.linalg.norm(phi1) * np.linalg.norm(ro.u_cmd[i] - ro.u_ref[i])
        worst = max(worst, value / scale)
        assert value <= 1e-6 * scale, (i, value, scale)  # measured worst: 8e-8
        # the applied command cancels the estimate on both rotors
        d_ref = ctrl._tab_dref[i]
        if ctrl.learned_model is not None:
            np.testing.assert_allclose(d_ref, _learned_field(x_ref), rtol=1e-15)
        nominal = phi0 - phi1 @ (ro.d_est[i] - d_ref)
        k_prime = ro.u_cmd[i] - ro.u_ref[i] + (ro.d_est[i] - d_ref)
        if nominal <= 0:
            np.testing.assert_allclose(k_prime, 0.0, atol=1e-9)
        else:
            active += 1
        checked += 1
    assert checked > 400 and active > 10
    assert np.abs(ro.d_est[-1] - FIELD.value).max() < 0.05  # the estimate is real
    assert ctrl.learned_model is None or np.abs(ctrl._tab_dref).min() > 0.3


def test_cancel_is_deterministic(metric, reference, cancel_run):
    _, ro = cancel_run
    _, again = _fly(metric, reference, "cancel")
    for name, a in _arrays(ro).items():
        assert np.array_equal(a, _arrays(again)[name], equal_nan=True), name


def test_min_norm_by_name_is_the_default_bitwise(metric, reference):
    _, default = _fly(metric, reference, None, duration=0.2)
    _, named = _fly(metric, reference, "min-norm", duration=0.2)
    for name, a in _arrays(default).items():
        assert np.array_equal(a, _arrays(named)[name], equal_nan=True), name


def test_cancel_equals_min_norm_without_a_disturbance_estimate(metric, reference):
    """CCM without learning has d_check = 0: the two laws fly bitwise the same."""
    _, a = _fly(metric, reference, "min-norm", kind="ccm", duration=0.2)
    ctrl_b, b = _fly(metric, reference, "cancel", kind="ccm", duration=0.2)
    assert ctrl_b.law == "cancel"
    for name, arr in _arrays(a).items():
        assert np.array_equal(arr, _arrays(b)[name], equal_nan=True), name


def test_cli_rejects_an_unknown_law_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", "--law", "sliding",
                           "--out", str(tmp_path / "x"), "--no-recording"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "'sliding'" in lines[0]


# --- the robust term: the paper's and the boundary layer ---------------------------------

def test_the_boundary_layer_is_continuous_and_costs_at_most_a_quarter_of_its_width():
    from decm_mj.controllers.law import robust_term

    layer, eeb = 1e-3, 0.1
    r = np.linspace(0.0, 3 * layer / eeb, 3001)  # ||phi1|| across the layer
    paper = np.array([robust_term(v, eeb, 0.0) for v in r])
    layered = np.array([robust_term(v, eeb, layer) for v in r])
    np.testing.assert_array_equal(paper, r * eeb)  # layer 0: the paper's term exactly
    deficit = paper - layered
    assert deficit.min() >= 0.0 and deficit.max() <= layer / 4 * (1 + 1e-12)
    assert deficit.max() == pytest.approx(layer / 4, rel=1e-4)  # at rho = layer / 2
    assert np.all(deficit[r * eeb >= layer] == 0.0)  # outside the layer: the paper's
    # continuous at the layer's edge (slope 2 inside, 1 outside)
    edge = layer / eeb
    assert robust_term(edge * (1 - 1e-9), eeb, layer) == pytest.approx(layer, rel=1e-8)


def test_the_layered_correction_vanishes_at_x_star_where_the_papers_jumps():
    """At phi0 = the robust term alone (the nominal part 0: x on x*'s Killing orbit), the
    paper's min-norm correction has magnitude eeb for every phi1 != 0, flipping with its
    direction; the layered one is linear in phi1 and tends to 0."""
    from decm_mj.controllers.law import robust_term

    eeb, layer = 0.1, 1e-3
    direction = np.array([0.6, -0.8])
    for scale in (1e-2, 1e-4, 1e-6):
        phi1 = scale * direction
        n = np.linalg.norm(phi1)
        k_paper = min_norm_correction(robust_term(n, eeb, 0.0), phi1)
        k_layer = min_norm_correction(robust_term(n, eeb, layer), phi1)
        assert np.linalg.norm(k_paper) == pytest.approx(eeb, rel=1e-12)
        if n * eeb < layer:
            np.testing.assert_allclose(k_layer, -eeb * eeb / layer * phi1, rtol=1e-12)
    assert np.linalg.norm(k_layer) == pytest.approx(eeb * eeb / layer * 1e-6)  # -> 0


def test_the_boundary_layer_width_is_derived_from_the_floor():
    from decm_mj.controllers.builders import boundary_layer
    from decm_mj.params import HOVER_ENERGY_PER_M2

    floor_m, rate = 1e-3, 0.8
    c = boundary_layer(rate, floor_m)
    energy_floor = HOVER_ENERGY_PER_M2 * floor_m ** 2
    # the deficit inside the layer, c / 4 in phi0 (half of dE/dt), levels E off at
    # (c / 4) / lambda = E_f / 2: half the floor
    assert (c / 4) / rate == pytest.approx(energy_floor / 2)
