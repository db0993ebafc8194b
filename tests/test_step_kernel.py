"""The fused control step (decm_mj.controllers.step_kernel) against the unfused path.

The controller makes one numba call per sample; the unfused path calls the same pieces one
by one as the controller did before the fusion (GeodesicSolver.solve with its warm start,
DisturbanceEstimator.step, the law from the endpoint partials after a converged solve,
contraction_law_kernel from the last converged tangents after a failed one) and must agree
bitwise, sample after sample (the closed loop amplifies any rounding difference, see the
speed notes in benchmarks/bench_closed_loop.py). The law is also checked against the plain
numpy formulas of decm_mj.controllers.law with M = W^{-1} from numpy. """

import time

import numba
import numpy as np
import pytest

from decm_mj.controllers.contraction import _CHUNK, ContractionSettings, make_controller
from decm_mj.controllers.law import law_code, min_norm_law, rre_terms
from decm_mj.controllers.law_kernel import (
    LAW_OUT,
    LAW_WORK,
    contraction_law_kernel,
    law_from_metric_products,
)
from decm_mj.controllers.step_kernel import (
    F_LAYER,
    STEP_BAD_ENDPOINT,
    STEP_FLAGS,
    control_step_kernel,
    monotonic_ns,
)
from decm_mj.estimation.estimator import STATE_SIZE, DisturbanceEstimator
from decm_mj.geodesic.solver import GeodesicSolver
from decm_mj.planning.reference import climb_and_turn_reference

DT = 2e-4
OFFSET = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def reference():
    return climb_and_turn_reference(duration=2.0)


class Unfused:
    """The control step of ``ctrl`` computed piece by piece (separate kernel calls)."""

    def __init__(self, ctrl, x0: np.ndarray) -> None:
        s = ctrl.settings
        self.ctrl = ctrl
        self.solver = GeodesicSolver(ctrl.metric, s.geodesic_degree, s.geodesic_nodes)
        self.solver.max_iter = ctrl.solver.max_iter
        self.estimator = None
        if ctrl.name == "de-ccm":
            self.estimator = DisturbanceEstimator(s.estimator, DT, ctrl.plant)
            self.estimator.reset(x0)
        self.prev = None
        self.u_prev = None
        self.u_last = np.full(2, np.nan)  # the law's previous command (end-of-hold)
        K = ctrl.metric.exponents.shape[0]
        self.work = np.zeros(LAW_WORK + 3 * K)
        self.out = np.zeros(LAW_OUT)

    def step(self, k: int, x: np.ndarray):
        c = self.ctrl
        # the reference rows the controller tabulated (x*, u*, xdot*)
        x_ref, u_ref, xdot_ref = c._tab_x[k], c._tab_u[k], c._tab_xdot[k]
        converged = self.solver.solve(x_ref, x)
        if converged or self.prev is None:
            geo = (self.solver.energy, self.solver.gamma_s0.copy(), self.solver.gamma_s1.copy())
            if converged:
                self.prev = geo
        else:
            geo = self.prev
        energy, gs0, gs1 = geo
        dE_dx_star, dE_dx = (v.copy() for v in self.solver.endpoint_partials)
        d_hat = np.array(c._learned(x))  # zeros without learning
        if self.estimator is not None:
            d_check, _ = self.estimator.step(x, self.u_prev, d_hat)
            est = c.settings.estimator
            eeb = est.initial_eeb if k < self.estimator.samples_per_update else est.eeb
        else:
            d_check, eeb = d_hat, (c.settings.rccm_eeb if c.name == "rccm" else 0.0)
        m = c.metric
        law_args = (energy, d_check, eeb, c.rate, c._u_min, c._u_max,
                    c.settings.enforce_input_set)
        tail = (law_code(c.settings.law), c._tab_dref[k], self.u_last, c._step.fbuf[F_LAYER])
        if converged:  # M(x) gamma_s(1) = dE/dx / 2, M(x*) gamma_s(0) = -dE/dx* / 2
            law_from_metric_products(c._B, c._gravity, x, u_ref, xdot_ref, 0.5 * dE_dx,
                                     -0.5 * dE_dx_star, *law_args, np.zeros(6), self.out,
                                     *tail)
        else:  # the last converged tangents through W(x), W(x*)
            assert contraction_law_kernel(
                m.kind_code, m.exponents, np.ascontiguousarray(m.coeffs), c._B, c._gravity,
                x, x_ref, u_ref, xdot_ref, gs0, gs1, *law_args, self.work, self.out, *tail)
        u = self.out[:2].copy()
        self.u_prev = u
        self.u_last = u.copy()
        return dict(u=u, energy=energy, d_est=d_check, eeb=eeb, geodesic_converged=converged,
                    saturated=bool(self.out[3]), rre_satisfied=bool(self.out[4]),
                    gs=(gs0, gs1), x_ref=x_ref, u_ref=u_ref, xdot_ref=xdot_ref)


def _samples(reference, n: int, seed: int, spread: float) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    x_ref = reference.sample(np.arange(n) * DT)[0]
    return [x_ref[k] + OFFSET + rng.normal(0.0, spread, 6) * [1, 1, 0.2, 1, 1, 1]
            for k in range(n)]


def _learned_field(x):
    """A smooth stand-in for a learned model, (..., 6) -> (..., 2) N."""
    x = np.asarray(x, dtype=float)
    return np.stack([-0.3 + 0.05 * x[..., 0], -0.2 - 0.04 * x[..., 3]], axis=-1)


@pytest.mark.parametrize("kind,law,learned", [
    ("de-ccm", "min-norm", False), ("ccm", "min-norm", False), ("rccm", "min-norm", False),
    ("de-ccm", "cancel", False), ("rccm", "cancel", False), ("de-ccm", "cancel", True),
    ("ccm", "cancel", True), ("de-ccm", "min-norm", True)])
def test_fused_step_is_bitwise_the_unfused_path(metric, reference, kind, law, learned):
    xs = _samples(reference, 40, seed=3, spread=0.02)
    # the unfused path warm starts like GeodesicSolver.solve: from the last sample
    ctrl = make_controller(kind, metric, reference, geodesic_warm_start="previous", law=law,
                           learned_model=_learned_field if learned else None)
    ctrl.reset(0.0, xs[0], DT)
    ref = Unfused(ctrl, xs[0])
    for k, x in enumerate(xs):
        out = ctrl.command(k * DT, x)
        exp = ref.step(k, x)
        for name in ("u", "d_est"):
            np.testing.assert_array_equal(getattr(out, name), exp[name], err_msg=name)
        for name in ("energy", "eeb", "geodesic_converged", "saturated", "rre_satisfied"):
            assert getattr(out, name) == exp[name], (k, name)
        np.testing.assert_array_equal(ctrl.solver.coef, ref.solver.coef)
    if kind == "de-ccm":
        np.testing.assert_array_equal(ctrl.estimator.state_array, ref.estimator.state_array)
    assert len(ctrl.geodesic_us) == len(xs)
    assert all(0.0 < v < 1e6 for v in ctrl.geodesic_us)


def test_fallback_to_the_last_converged_geodesic_is_the_unfused_one(metric, reference):
    """With one Newton step per solve, jumps of the state make some solves fail: the fused
    step reuses the last converged curve exactly like the unfused path."""
    rng = np.random.default_rng(5)
    xs = [x + (rng.normal(0.0, 0.3, 6) * [1, 1, 0.2, 1, 1, 1] if k in (20, 21, 30) else 0.0)
          for k, x in enumerate(_samples(reference, 40, seed=5, spread=0.0))]
    ctrl = make_controller("de-ccm", metric, reference, geodesic_warm_start="previous")
    ctrl.solver.max_iter = 1
    ctrl.reset(0.0, xs[0], DT)
    ref = Unfused(ctrl, xs[0])
    flags = []
    for k, x in enumerate(xs):
        out = ctrl.command(k * DT, x)
        exp = ref.step(k, x)
        np.testing.assert_array_equal(out.u, exp["u"])
        assert out.energy == exp["energy"] and out.geodesic_converged == exp["geodesic_converged"]
        flags.append(out.geodesic_converged)
    assert not all(flags) and any(flags)


def test_converged_step_takes_the_metric_products_from_the_endpoint_partials(metric,
                                                                           reference):
    """After a converged solve the step's M(x) gamma_s(1) (Ad-CCM's input) is dE/dx / 2
    exactly, and equals W(x)^{-1} gamma_s(1) from numpy to rounding."""
    xs = _samples(reference, 10, seed=4, spread=0.03)
    ctrl = make_controller("de-ccm", metric, reference)
    ctrl.reset(0.0, xs[0], DT)
    for k, x in enumerate(xs):
        assert ctrl.command(k * DT, x).geodesic_converged
        dE_dx = ctrl.solver.endpoint_partials[1]
        np.testing.assert_array_equal(ctrl._step.Mgs1, 0.5 * dE_dx)
        np.testing.assert_allclose(ctrl._step.Mgs1, np.linalg.solve(metric.W(x),
                                                                    ctrl.solver.gamma_s1),
                                   rtol=1e-9, atol=1e-12 * np.abs(dE_dx).max())


def test_law_matches_the_numpy_formulas(metric, reference):
    """u of the fused step equals the law of decm_mj.controllers.law evaluated with numpy's
    M = W^{-1} and f(x) from the dynamics (to rounding)."""
    xs = _samples(reference, 20, seed=11, spread=0.05)
    ctrl = make_controller("de-ccm", metric, reference, geodesic_warm_start="previous")
    ctrl.reset(0.0, xs[0], DT)
    ref = Unfused(ctrl, xs[0])
    for k, x in enumerate(xs):
        out = ctrl.command(k * DT, x)
        exp = ref.step(k, x)
        gs0, gs1 = exp["gs"]
        phi0, phi1 = rre_terms(metric.M(x) @ gs1, metric.M(exp["x_ref"]) @ gs0,
                               ctrl.plant.f(x), ctrl._B, exp["u_ref"], out.d_est,
                               exp["xdot_ref"], out.eeb, ctrl.rate, out.energy)
        u, saturated, satisfied = min_norm_law(phi0, phi1, exp["u_ref"], ctrl._u_min,
                                               ctrl._u_max)
        np.testing.assert_allclose(out.u, u, rtol=1e-9, atol=1e-9)
        assert (out.saturated, out.rre_satisfied) == (saturated, satisfied)


def test_metric_not_positive_definite_raises_with_the_values(metric, reference):
    """W turns indefinite near |v_x| = 2.4: the law cannot form M(x) there."""
    ctrl = make_controller("ccm", metric, reference)
    x_star = reference.sample(np.array([0.0]))[0][0]
    x = x_star + np.array([0.0, 0.0, 1.0, 3.5, 0.0, 0.0])  # W(x) has eigenvalue -0.024
    ctrl.reset(0.0, x, DT)
    with pytest.raises(FloatingPointError, match=r"not positive definite at x = \[.*3\.5"):
        ctrl.command(0.0, x)


def test_non_finite_learned_value_is_a_clear_estimator_error(metric, reference):
    ctrl = make_controller("de-ccm", metric, reference,
                           learned_model=lambda x: np.full((*np.shape(x)[:-1], 2), np.nan))
    x = reference.sample(np.array([0.0]))[0][0] + OFFSET
    ctrl.reset(0.0, x, DT)
    with pytest.raises(ValueError, match=r"estimator inputs must be finite.*nan"):
        ctrl.command(0.0, x)


@numba.njit
def _clock_pair():
    a = monotonic_ns()
    b = monotonic_ns()
    return a, b


def test_kernel_clock_is_the_monotonic_clock():
    before = time.monotonic_ns()
    a, b = _clock_pair()
    after = time.monotonic_ns()
    assert before <= a <= b <= after


def test_two_back_warm_start_saves_newton_steps_within_the_solver_tolerance(metric,
                                                                            reference):
    """Under a period-2 alternation of the state (the min-norm law's chattering), warm
    starting from two samples ago ("closer") needs almost no Newton steps; the converged
    curves equal the default warm start's within the solver's tolerance (not bitwise)."""
    n = 120
    x_ref = reference.sample(np.arange(n) * DT)[0]
    delta = np.array([0.0, 0.0, 0.002, 0.003, 0.0, 0.2])
    xs = [x_ref[k] + OFFSET + (delta if k % 2 else -delta) for k in range(n)]
    runs = {}
    for warm in ("previous", "closer"):
        ctrl = make_controller("de-ccm", metric, reference, geodesic_warm_start=warm)
        ctrl.reset(0.0, xs[0], DT)
        energy, tangent, steps = [], [], 0
        for k, x in enumerate(xs):
            out = ctrl.command(k * DT, x)
            assert out.geodesic_converged
            energy.append(out.energy)
            tangent.append(ctrl.solver.gamma_s1.copy())
            steps += ctrl.solver.iterations
        runs[warm] = np.array(energy), np.array(tangent), steps
    (e0, g0, steps0), (e1, g1, steps1) = runs["previous"], runs["closer"]
    assert steps1 < 0.2 * steps0
    np.testing.assert_allclose(e1, e0, rtol=1e-8)
    np.testing.assert_allclose(g1, g0, rtol=0, atol=1e-5 * np.abs(g0).max())


def test_unknown_warm_start_is_named():
    with pytest.raises(ValueError, match="'newest'"):
        ContractionSettings(geodesic_warm_start="newest")


# ------------------------------------------- the controller's call across a table change
class DirectCall:
    """The controller's per-sample call made the direct way: control_step_kernel with the
    16 arrays (the reference rows, the solver's and estimator's state, the buffers)."""

    def __init__(self, ctrl) -> None:
        self.ctrl = ctrl

    def command(self, t: float, x: np.ndarray):
        c = self.ctrl
        k = round((t - c._t0) / c._control_dt)
        if not 0 <= k - c._tab_start < _CHUNK:
            c._tabulate(k)
        i = k - c._tab_start
        sv = c.solver
        est = c.estimator.kernel_state if c.estimator is not None else np.zeros(STATE_SIZE)
        u, d = np.empty(2), np.empty(2)
        code = control_step_kernel(x, c._tab_x[i], c._tab_u[i], c._tab_xdot[i], c._zeros2,
                                   c._tab_dref[i], k,
                                   sv.coef, sv.factor, sv.work, sv.out, sv.istate, est,
                                   c._step.fbuf, c._step.ibuf, u, d, c._pbuf)
        assert code >= 0
        return u, d, c._step.res.copy(), code


@pytest.mark.parametrize("kind", ["de-ccm", "ccm"])
def test_command_is_bitwise_the_direct_kernel_call_across_a_table_change(
        metric, reference, kind):
    """Two controllers in lockstep, one through command, one through the direct kernel
    call; samples from just before the first tabulated chunk ends to after it, so the
    reference tables are replaced in between."""
    ks = range(_CHUNK - 6, _CHUNK + 6)
    x_ref = reference.sample(np.array(ks) * DT)[0]
    rng = np.random.default_rng(9)
    xs = [x_ref[j] + OFFSET + rng.normal(0.0, 0.01, 6) for j in range(len(ks))]
    bound = make_controller(kind, metric, reference)
    direct = make_controller(kind, metric, reference)
    for c in (bound, direct):
        c.reset(0.0, xs[0], DT)
    other = DirectCall(direct)
    for k, x in zip(ks, xs, strict=True):
        out = bound.command(k * DT, x)
        u, d, res, code = other.command(k * DT, x)
        assert out.u.tobytes() == u.tobytes()
        if kind == "de-ccm":
            assert out.d_est.tobytes() == d.tobytes()
        assert (out.energy, out.eeb) == tuple(res[:2])
        assert (out.geodesic_converged, out.saturated, out.rre_satisfied) == STEP_FLAGS[code]
        assert bound.solver.coef.tobytes() == direct.solver.coef.tobytes()
        np.testing.assert_array_equal(out.x_ref, direct._tab_x[k - direct._tab_start])
    assert bound._tab_start == _CHUNK  # the tables were replaced
    if kind == "de-ccm":
        assert bound.estimator.kernel_state.tobytes() == direct.estimator.kernel_state.tobytes()


def test_a_short_state_is_refused_before_anything_changes(metric, reference):
    ctrl = make_controller("ccm", metric, reference)
    x = reference.sample(np.array([0.0]))[0][0] + OFFSET
    ctrl.reset(0.0, x, DT)
    coef = ctrl.solver.coef.copy()
    u, d = np.empty(2), np.empty(2)
    code = control_step_kernel(x[:5].copy(), ctrl._tab_x[0], ctrl._tab_u[0], ctrl._tab_xdot[0],
                               ctrl._zeros2, ctrl._tab_dref[0], 0, *ctrl._step_state, u, d,
                               ctrl._pbuf)
    assert code == STEP_BAD_ENDPOINT
    assert ctrl.solver.coef.tobytes() == coef.tobytes()  # nothing changed


def test_last_geodesic_is_bitwise_the_numpy_formula(metric, reference):
    xs = _samples(reference, 30, seed=2, spread=0.05)
    ctrl = make_controller("de-ccm", metric, reference)
    ctrl.reset(0.0, xs[0], DT)
    for k, x in enumerate(xs):
        ctrl.command(k * DT, x)
        x_star, xx = ctrl._last_endpoints
        expected = (0.5 * (x_star + xx) + np.outer(ctrl._curve_t, 0.5 * (xx - x_star))
                    + ctrl._curve_basis @ ctrl.solver.coef)
        got = ctrl.last_geodesic
        assert got.tobytes() == expected.tobytes()
        np.testing.assert_allclose(got[0], x_star, rtol=0, atol=1e-12)  # gamma(0) = x*
        np.testing.assert_allclose(got[-1], xx, rtol=0, atol=1e-12)  # gamma(1) = x
