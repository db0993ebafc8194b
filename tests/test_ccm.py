"""CCM condition, synthesis (SOS and gridded) and independent verification."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from decm_mj.ccm import (
    GridSettings,
    SosSettings,
    SynthesisError,
    SynthesisInfeasibleError,
    VerificationSettings,
    condition_matrix,
    condition_of_metric,
    metric_time_derivative,
    synth_ccm,
    synthesize_grid,
    synthesize_sos,
    verify_metric,
    vertex_states,
)
from decm_mj.ccm.condition import VERTICES, condition_basis, feature_time_derivatives
from decm_mj.ccm.metric import Metric, load_metric
from decm_mj.ccm.normal_form import (
    fit_normal_form,
    monomial_values,
    multiply,
    normal_monomials,
    reduce_monomial,
)
from decm_mj.ccm.problem import MIRROR_SIGNS, coefficients_from_vector, feature_exponents
from decm_mj.ccm.sos import check_certificate
from decm_mj.ccm.sos_certificate import refine_certificate
from decm_mj.ccm.verify import finite_difference_jacobian, finite_difference_metric_rate
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_SET

MODEL = PlanarQuadrotor()
FAST_VERIFY = VerificationSettings(n_phi=61, n_vx=61, n_random=5000, seed=4)


def random_metric(kind: str = "trig", degree: int = 2, seed: int = 0) -> Metric:
    rng = np.random.default_rng(seed)
    exps = feature_exponents(kind, degree)
    c = 0.05 * rng.standard_normal((exps.shape[0], 6, 6))
    c = c + c.transpose(0, 2, 1)
    c[0] += np.eye(6)
    return Metric(kind, exps, c, 0.8, 0.01, 10.0)


def random_states(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(STATE_SET.lo, STATE_SET.hi, size=(n, 6))


def files_in(path):
    return sorted(p.name for p in path.iterdir())


# --- the condition matrix -------------------------------------------------------------


def test_condition_matrix_for_a_constant_metric_is_the_symmetric_part_of_A():
    x = random_states(10)
    A = MODEL.dfdx(x)
    C = condition_matrix(A, np.eye(6), np.zeros((6, 6)), 0.8)
    np.testing.assert_allclose(C, (A + np.swapaxes(A, 1, 2))[:, :4, :4] + 1.6 * np.eye(4),
                               atol=1e-15)
    # entry (0, 2) by hand: A02 + A20 with A02 = -v_x sin phi - v_z cos phi, A20 = 0
    phi, vx, vz = x[:, 2], x[:, 3], x[:, 4]
    np.testing.assert_allclose(C[:, 0, 2], -vx * np.sin(phi) - vz * np.cos(phi), atol=1e-15)


def test_analytic_dW_dt_matches_the_derivative_along_the_flow():
    metric = random_metric()
    x = random_states(30)
    f = MODEL.f(x)
    h = 1e-6
    fd = (metric.W(x + h * f) - metric.W(x - h * f)) / (2 * h)
    np.testing.assert_allclose(metric_time_derivative(metric, x), fd, rtol=0, atol=1e-7)
    # and the verifier's own fourth-order difference agrees much more tightly
    np.testing.assert_allclose(finite_difference_metric_rate(metric, x, f, 1e-3),
                               metric_time_derivative(metric, x), rtol=0, atol=1e-10)


def test_verifier_jacobian_matches_the_analytic_model():
    x = random_states(30, seed=5)
    np.testing.assert_allclose(finite_difference_jacobian(MODEL, x, 1e-3), MODEL.dfdx(x),
                               rtol=0, atol=1e-10)


def test_condition_is_multi_affine_in_vz_and_phidot():
    """C equals the bilinear interpolation of its vertex values, and the mixed difference
    is exactly the v_z phidot term -4 (pi/3) dW/dv_x restricted to B_perp."""
    metric = random_metric(seed=3)
    rng = np.random.default_rng(7)
    phi = rng.uniform(-np.pi / 3, np.pi / 3, 40)
    vx = rng.uniform(-2, 2, 40)
    corners = condition_of_metric(metric, vertex_states(phi, vx), 0.8)  # (40, 4, 4, 4)
    Cv = {v: corners[:, k] for k, v in enumerate(VERTICES)}
    w_max = math.pi / 3
    vz = rng.uniform(-1, 1, 40)
    w = rng.uniform(-w_max, w_max, 40)
    x = np.zeros((40, 6))
    x[:, 2], x[:, 3], x[:, 4], x[:, 5] = phi, vx, vz, w
    a, b = (vz + 1) / 2, (w + w_max) / (2 * w_max)  # barycentric coordinates in the box
    interp = ((1 - a) * (1 - b))[:, None, None] * Cv[(-1.0, -w_max)] \
        + ((1 - a) * b)[:, None, None] * Cv[(-1.0, w_max)] \
        + (a * (1 - b))[:, None, None] * Cv[(1.0, -w_max)] \
        + (a * b)[:, None, None] * Cv[(1.0, w_max)]
    np.testing.assert_allclose(condition_of_metric(metric, x, 0.8), interp, rtol=0, atol=1e-11)
    mixed = Cv[(1.0, w_max)] - Cv[(1.0, -w_max)] - Cv[(-1.0, w_max)] + Cv[(-1.0, -w_max)]
    dW_dvx = metric.dW_dx(vertex_states(phi, vx)[:, 0])[:, 3, :4, :4]
    np.testing.assert_allclose(mixed, -4 * w_max * dW_dvx, rtol=0, atol=1e-11)
    assert np.abs(mixed).max() > 1e-3  # the bilinear term is really there
    # consequence used by synthesis and verification: the box maximum sits at a vertex
    lam_inside = np.linalg.eigvalsh(condition_of_metric(metric, x, 0.8))[:, -1]
    lam_vertex = np.linalg.eigvalsh(corners)[..., -1].max(axis=1)
    assert np.all(lam_inside <= lam_vertex + 1e-12)


def test_condition_basis_is_the_condition_of_the_assembled_metric():
    metric_exps = feature_exponents("trig", 2)
    rng = np.random.default_rng(11)
    g = rng.standard_normal(metric_exps.shape[0] * 21)
    metric = Metric("trig", metric_exps, coefficients_from_vector(g, metric_exps.shape[0]),
                    0.8, 0.01, 1.0)
    x = random_states(25, seed=9)
    h, h_dot = feature_time_derivatives("trig", metric_exps, x)
    Cb = condition_basis(h, h_dot, MODEL.dfdx(x), 0.8)
    np.testing.assert_allclose(np.einsum("nkeij,ke->nij", Cb, g.reshape(-1, 21)),
                               condition_of_metric(metric, x, 0.8), rtol=0, atol=1e-12)


def test_floor_of_the_condition_number_at_phi_zero():
    """Any W needs w_upper / w_lower >= 125.8 at phi = 0, lambda = 0.8 (free W, W_phi, W_vx
    at one point): reproduces the established floor through condition_matrix."""
    import cvxpy as cp

    W, Wp, Wv = (cp.Variable((6, 6), symmetric=True) for _ in range(3))
    wu = cp.Variable()
    cons = [W >> 0.01 * np.eye(6), W << wu * np.eye(6)]
    for x in vertex_states(np.array(0.0), np.array(0.0)):
        f, A = MODEL.f(x), MODEL.dfdx(x)
        G = -(f[2] * Wp + f[3] * Wv) + A @ W + W @ A.T + 1.6 * W
        cons.append(-(G[:4, :4] + G[:4, :4].T) / 2 >> 0)
    cp.Problem(cp.Minimize(wu), cons).solve(solver=cp.CLARABEL)
    assert wu.value / 0.01 == pytest.approx(125.84, abs=0.01)


# --- normal form -----------------------------------------------------------------------


def test_normal_form_reduction_and_products_are_identities_on_the_circle():
    rng = np.random.default_rng(0)
    phi, vx = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-2, 2, 50)
    s, c = np.sin(phi), np.cos(phi)
    for a, b, k in [(0, 2, 0), (1, 3, 2), (2, 4, 1), (0, 5, 0)]:
        red = reduce_monomial(a, b, k)
        assert all(e[1] <= 1 and sum(e) <= a + b + k for e in red)
        val = sum(coef * monomial_values([e], phi, vx)[:, 0] for e, coef in red.items())
        np.testing.assert_allclose(val, s**a * c**b * vx**k, atol=1e-13)
    p = {(1, 1, 0): 2.0, (0, 0, 1): -1.0}
    q = {(0, 1, 1): 1.5, (2, 0, 0): 0.5}
    pq = multiply(p, q)
    val = sum(coef * monomial_values([e], phi, vx)[:, 0] for e, coef in pq.items())
    np.testing.assert_allclose(val, (2 * s * c - vx) * (1.5 * c * vx + 0.5 * s**2), atol=1e-13)
    assert len(normal_monomials(2)) == 9 and len(normal_monomials(4)) == 25


def test_fit_normal_form_recovers_a_known_polynomial():
    monos = normal_monomials(4)
    true = np.random.default_rng(1).standard_normal(len(monos))
    coef, residual = fit_normal_form(lambda p, v: monomial_values(monos, p, v) @ true, monos)
    np.testing.assert_allclose(coef, true, atol=1e-11)
    assert residual < 1e-12
    # a function outside the span is flagged by the residual
    _, residual_bad = fit_normal_form(lambda p, v: np.sin(5 * p) * v**5, monos)
    assert residual_bad > 1e-3


# --- SOS synthesis ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def sos_result():
    return synthesize_sos(SosSettings())


#: The floor of the condition number at lambda = 0.8, less the tolerance of its test
#: (test_floor_of_the_condition_number_at_phi_zero): no metric beats it.
FLOOR = 125.84 - 0.01


def assert_certificate_holds_on_samples(result, n=41, n_random=3000, seed=3):
    """What the certificate proves, checked where C and W are evaluated directly.

    The certificate proves C <= -slack I for the polynomial of C in the normal-form basis
    (interpolated from the analytic condition) at each condition identity's vertex, hence at
    all four vertices (mirror symmetry) and on all of X (multi-affinity), and
    W in [w_lower - err_lower, w_upper + err_upper]. Checked on an n x n (phi, v_x) grid and
    n_random random (phi, v_x) at the four vertices: the distance between the polynomial and
    the analytic C is measured at the samples (rounding level) and is the only tolerance.
    """
    from decm_mj.ccm.normal_form import monomial_values

    metric, cert = result.metric, result.certificate
    assert cert["certified"] and cert["condition_slack"] > 0
    assert cert["condition_slack"] == pytest.approx(cert["margin"] - cert["condition_error_bound"])
    rng = np.random.default_rng(seed)
    P, V = np.meshgrid(np.linspace(-np.pi / 3, np.pi / 3, n), np.linspace(-2, 2, n), indexing="ij")
    phi = np.concatenate([P.ravel(), rng.uniform(-np.pi / 3, np.pi / 3, n_random)])
    vx = np.concatenate([V.ravel(), rng.uniform(-2, 2, n_random)])
    states = vertex_states(phi, vx)  # (N, 4, 6)
    C = condition_of_metric(metric, states, metric.rate)  # (N, 4, 4, 4)
    iu, ju = np.triu_indices(4)
    discrepancy = 0.0
    for ident in result.identities:
        if not ident.condition:
            continue
        k = VERTICES.index(ident.vertex)
        coef = -(ident.target @ result.solution).reshape(len(ident.monomials), iu.size)
        upper = monomial_values(ident.monomials, phi, vx) @ coef  # (N, 10)
        C_poly = np.zeros((phi.size, 4, 4))
        C_poly[:, iu, ju] = upper
        C_poly[:, ju, iu] = upper
        gap = np.linalg.norm(C_poly - C[:, k], 2, axis=(1, 2))
        discrepancy = max(discrepancy, float(gap.max()))
    assert discrepancy < 1e-3 * cert["condition_slack"]  # the polynomial is C
    lam = np.linalg.eigvalsh(C)[..., -1]
    assert lam.max() <= -cert["condition_slack"] + discrepancy
    bound = {r["identity"]: r["error_bound"] for r in cert["identities"]}
    w_eig = np.linalg.eigvalsh(metric.W(states[:, 0]))
    assert w_eig.min() >= metric.w_lower - max(bound["W - w_lower I"], 0.0)
    assert w_eig.max() <= metric.w_upper + max(bound["w_upper I - W"], 0.0)


def test_sos_synthesis_is_certified(sos_result):  # its speed: benchmarks/bench_synthesis.py
    metric = sos_result.metric
    settings = SosSettings()
    cert = sos_result.certificate
    assert settings.margin <= cert["margin"] <= settings.max_margin
    assert_certificate_holds_on_samples(sos_result)
    # the stored values re-check to the same certificate
    again = check_certificate(sos_result.identities, sos_result.solution, sos_result.gram_values,
                              cert["margin"])
    assert again["certified"] and again["condition_slack"] == cert["condition_slack"]
    # no metric can beat the floor at phi = 0; the acceptance asks for <= 128
    assert FLOOR <= metric.condition_number <= 128.0
    report = verify_metric(metric, settings=FAST_VERIFY)
    assert report.ok and report.certified_rate >= 0.8
    assert report.w_eig_min >= 0.01 - 1e-8 and report.w_eig_max <= metric.w_upper + 1e-8


def test_sos_certificate_check_rejects_a_perturbed_solution(sos_result):
    z = sos_result.solution.copy()
    margin = sos_result.certificate["margin"]
    ok = check_certificate(sos_result.identities, z, sos_result.gram_values, margin)
    assert ok["certified"]
    z[5] += 1e-4  # one coefficient of W moved: the identities no longer hold
    bad = check_certificate(sos_result.identities, z, sos_result.gram_values, margin)
    assert not bad["certified"] and bad["condition_error_bound"] > margin


def perturbed(grams, size, rng):
    """Gram matrices plus symmetric noise of the given entry size."""
    out = []
    for Qs in grams:
        row = []
        for Q in Qs:
            E = size * rng.standard_normal(Q.shape)
            row.append(Q + 0.5 * (E + E.T))
        out.append(row)
    return out


def test_refinement_certifies_gram_matrices_perturbed_far_beyond_the_margin(sos_result):
    """A solver that got the metric right but its Gram matrices only to 1e-5 (an
    eigenvalue error ~1e-4, 10^3 x the margin): the check fails, the refinement (recentring
    with the metric fixed, then the exact projection) certifies the same metric."""
    ids, z = sos_result.identities, sos_result.solution
    margin = sos_result.certificate["margin"]
    noisy = perturbed(sos_result.gram_values, 1e-5, np.random.default_rng(0))
    raw = check_certificate(ids, z, noisy, margin)
    assert not raw["certified"] and raw["condition_error_bound"] > 100 * margin
    grams, cert = refine_certificate(ids, z, noisy, margin, 1e-9, 400)
    assert cert["certified"]
    assert cert == check_certificate(ids, z, grams, margin) | {"refinement": cert["refinement"]}
    for row, ident in zip(cert["refinement"], (i for i in ids if i.condition), strict=True):
        assert row["identity"] == ident.name and row["kept"] != "solver"
        assert row["error_bound_after"] < margin < row["error_bound_before"]
    # the refined certificate is a certificate of the same metric as the solver's
    assert_certificate_holds_on_samples(replace(sos_result, gram_values=grams, certificate={
        **sos_result.certificate, **cert}))


def test_a_less_accurate_solver_still_gives_a_certified_metric(monkeypatch):
    """Every solve returns the metric's coefficients off by 1e-7 and the Gram matrices off
    by 1e-5 (far worse than any CPU's floating-point kernels make Clarabel): the first
    certificate fails whatever the CPU (error ~5e-3 >= 1e-6), refinement brings it to the
    metric's own shortfall, and the stage is solved again at the margin derived from it."""
    import decm_mj.ccm.sos as sos

    rng = np.random.default_rng(1)
    exact = sos._solution_values

    def inaccurate(keep_z, z_free, grams):
        z, gram_values = exact(keep_z, z_free, grams)
        z = z + 1e-7 * rng.standard_normal(z.size) * keep_z
        return z, perturbed(gram_values, 1e-5, rng)

    monkeypatch.setattr(sos, "_solution_values", inaccurate)
    settings = SosSettings()
    result = synthesize_sos(settings)
    attempts = result.certificate["attempts"]
    assert attempts[0]["solver_error_bound"] > 100 * settings.margin
    assert attempts[0]["refined"] and not attempts[0]["certified"] and len(attempts) >= 2
    for before, after in itertools.pairwise(attempts):  # each margin derived from the error
        assert after["margin"] == pytest.approx(3 * before["error_bound"])
    assert attempts[-1]["certified"] and result.certificate["margin"] <= settings.max_margin
    assert_certificate_holds_on_samples(result)
    assert FLOOR <= result.metric.condition_number <= 128.0
    report = verify_metric(result.metric, settings=FAST_VERIFY)
    assert report.ok and report.certified_rate >= 0.8


@pytest.mark.slow
def test_loose_solver_tolerances_still_give_a_certified_metric():
    """Clarabel at 1e-5 instead of 1e-9: whatever accuracy that gives on this CPU, the
    result is certified (refined or re-solved at a derived margin) and verified."""
    settings = SosSettings(tolerance=1e-5, max_margin=1e-3)
    result = synthesize_sos(settings)
    assert result.certificate["margin"] <= settings.max_margin
    assert_certificate_holds_on_samples(result)
    report = verify_metric(result.metric, settings=FAST_VERIFY)
    assert report.ok and report.certified_rate >= 0.8


def test_sos_metric_is_mirror_symmetric(sos_result):
    metric = sos_result.metric
    x = random_states(20, seed=2)
    S = np.diag(MIRROR_SIGNS)
    np.testing.assert_allclose(metric.W(x * MIRROR_SIGNS), S @ metric.W(x) @ S, atol=1e-14)


def test_infeasible_rate_is_reported_and_nothing_written(tmp_path, capsys):
    from decm_mj.cli import main

    # synth_ccm raises SynthesisInfeasibleError, which the command reports as a bad request:
    # exit 2, one line naming its flags, nothing written
    assert main(["synth-ccm", "--out", str(tmp_path / "metric.npz"), "--rate", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is infeasible" in err
    assert err.endswith("lower --rate or raise --degree or raise --max-condition-number")
    assert files_in(tmp_path) == []


def test_an_error_names_what_to_change_in_the_caller_s_spelling():
    exc = SynthesisInfeasibleError("no metric", remedies=(("lower", "rate"),
                                                          ("raise", "max_margin")))
    assert isinstance(exc, ValueError) and str(exc) == "no metric; lower rate or raise max_margin"
    assert exc.describe(lambda s: "--" + s.replace("_", "-")) == (
        "no metric; lower --rate or raise --max-margin")
    assert str(SynthesisError("solver failed")) == "solver failed"


def test_smoothing_stage_flattens_the_metric_within_its_cap(sos_result):
    cap = 127.9
    smooth = synthesize_sos(SosSettings(smooth_condition_number=cap))
    assert_certificate_holds_on_samples(smooth)
    stage1 = smooth.metric.meta["min_condition_number"]
    assert FLOOR <= stage1 <= smooth.metric.condition_number <= cap  # w_upper is projected

    def roughness(m):
        return float(np.sum(m.coeffs[1:] ** 2))  # the constant feature comes first

    assert roughness(smooth.metric) < 0.5 * roughness(sos_result.metric)
    report = verify_metric(smooth.metric, settings=FAST_VERIFY)
    assert report.ok and report.certified_rate >= 0.8
    with pytest.raises(SynthesisInfeasibleError, match="below the smallest achievable"):
        synthesize_sos(SosSettings(smooth_condition_number=FLOOR))


@pytest.mark.slow
def test_mirror_symmetry_loses_nothing():
    """The mirror image of a feasible W is feasible, and so is their average: both programs
    have the same optimum at the same margin (compared at 10^4 x the solver's tolerance)."""
    full = synthesize_sos(SosSettings(mirror_symmetric=False))
    assert full.certificate["certified"]
    sym = synthesize_sos(SosSettings(margin=full.certificate["margin"]))
    assert sym.certificate["margin"] == full.certificate["margin"]
    assert full.metric.w_upper == pytest.approx(sym.metric.w_upper,
                                                rel=1e4 * SosSettings().tolerance)


# --- gridded synthesis and the verifier ------------------------------------------------


def test_gridded_metric_holds_on_its_grid_but_the_verifier_finds_gaps():
    settings = GridSettings(n_phi=7, n_vx=7)
    result = synthesize_grid(settings)
    metric = result.metric
    phi = np.linspace(-np.pi / 3, np.pi / 3, 7)
    vx = np.linspace(-2, 2, 7)
    P, V = np.meshgrid(phi, vx, indexing="ij")
    C = condition_of_metric(metric, vertex_states(P, V), 0.8)
    assert np.linalg.eigvalsh(C)[..., -1].max() < 0  # every grid LMI holds
    report = verify_metric(metric, settings=FAST_VERIFY)
    assert not report.ok and report.max_eig_C_relative > 1e-9
    assert report.certified_rate < 0.8
    # the worst point is off the grid
    w = np.array(report.worst_state)
    assert not (np.isclose(phi, w[2]).any() and np.isclose(vx, w[3]).any())


def test_certified_rate_is_the_exact_threshold():
    metric = load_metric()
    report = verify_metric(metric, settings=FAST_VERIFY)
    x = np.array(report.certified_rate_state)
    lam = report.certified_rate
    at = np.linalg.eigvalsh(condition_of_metric(metric, x, lam))[-1]
    above = np.linalg.eigvalsh(condition_of_metric(metric, x, lam + 1e-6))[-1]
    assert abs(at) < 1e-10 and above > 0  # FD (verifier) vs analytic dW/dt: ~1e-12


def test_default_artifact_passes_the_full_verification():
    metric = load_metric()
    report = verify_metric(metric)  # 201 x 201 x 4 vertices + 10^5 random states
    assert report.n_grid_states == 201 * 201 * 4 and report.n_random_states == 100_000
    assert report.ok and report.condition_holds and report.w_positive_definite
    assert report.max_eig_C_relative <= 1e-9
    assert report.certified_rate >= 0.8
    assert report.condition_number <= 128.0
    assert report.overshoot == pytest.approx(math.sqrt(report.alpha_2 / report.alpha_1))
    stored = metric.meta["verification"]
    assert stored["certified_rate"] == pytest.approx(report.certified_rate, rel=1e-9)


# --- the command ------------------------------------------------------------------------


def test_grid_command_writes_a_verified_artifact(tmp_path):
    out = tmp_path / "sub" / "grid.npz"
    report = synth_ccm(out, method="grid", grid=(7, 7), rate_margin=0.05,
                       verification=FAST_VERIFY)
    metric = load_metric(out)
    assert report["verification"]["ok"] and metric.meta["method"] == "grid"
    assert metric.meta["verification"]["certified_rate"] >= 0.8
    assert metric.w_upper == pytest.approx(report["w_upper"])


def test_failed_verification_writes_nothing(tmp_path):
    with pytest.raises(SynthesisError, match="failed verification") as exc:
        synth_ccm(tmp_path / "m.npz", method="grid", grid=(7, 7), rate_margin=0.0,
                  verification=FAST_VERIFY)
    assert str(exc.value).endswith("nothing written; raise rate_margin or refine grid")
    assert files_in(tmp_path) == []


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"method": "newton"}, "unknown method"),
    ({"features": "fourier"}, "unknown features"),
    ({"features": "poly"}, "needs features 'trig'"),
    ({"rate": -0.8}, "rate"),
    ({"rate": float("nan")}, "rate"),
    ({"degree": 0}, "degree"),
    ({"degree": 2.5}, "degree"),
    ({"w_lower": 0.0}, "w_lower"),
    ({"margin": -1.0}, "margin"),
    ({"method": "grid", "grid": (1, 7)}, "n_phi"),
])
def test_bad_arguments_are_clear_errors_and_write_nothing(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        synth_ccm(tmp_path / "m.npz", **kwargs)
    assert files_in(tmp_path) == []


def test_bad_output_paths(tmp_path):
    with pytest.raises(ValueError, match=r"\.npz"):
        synth_ccm(tmp_path / "m.txt")
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(ValueError, match="directory"):
        synth_ccm(tmp_path / "d.npz")


def _remedies_in_the_synthesis_code() -> set[str]:
    """Every setting a SynthesisError / SynthesisInfeasibleError of decm_mj.ccm tells the
    user to change (the string pairs passed as ``remedies=``)."""
    import ast
    from pathlib import Path

    import decm_mj.ccm

    found = set()
    for path in Path(decm_mj.ccm.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.keyword) and node.arg == "remedies":
                for pair in ast.walk(node.value):  # the (verb, setting) string pairs
                    if isinstance(pair, ast.Tuple) and len(pair.elts) == 2 and all(
                            isinstance(e, ast.Constant) and isinstance(e.value, str)
                            for e in pair.elts):
                        found.add(pair.elts[1].value)
    return found


def test_every_setting_an_error_names_is_a_flag_of_the_command():
    from decm_mj import cli
    from decm_mj.commands.synth_ccm import FLAG_OF

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["synth-ccm"]
    flags = {s for a in sub._actions for s in a.option_strings}
    named = _remedies_in_the_synthesis_code()
    assert {"max_margin", "tolerance", "rate", "degree", "max_condition_number",
            "smooth_condition_number", "rate_margin", "grid"} <= named
    assert named <= FLAG_OF.keys()
    assert set(FLAG_OF.values()) <= flags
    text = " ".join(sub.format_help().split())
    for flag in ("--margin", "--max-margin", "--tolerance", "--max-condition-number"):
        entry = text[text.index(f"{flag} "):][:400]
        assert "(default:" in entry, flag


def test_a_certificate_that_cannot_be_had_names_the_flags_and_writes_nothing(
        tmp_path, capsys, monkeypatch):
    """Gram matrices off by 1e-3 at every solve and a refinement that cannot help
    (replaced by the identity): the error derived from the first solve asks for a margin
    above --max-margin, and the message says which flags to change."""
    import decm_mj.ccm.sos as sos
    from decm_mj.cli import main

    rng = np.random.default_rng(2)
    exact = sos._solution_values

    def inaccurate(keep_z, z_free, grams):
        z, gram_values = exact(keep_z, z_free, grams)
        return z, perturbed(gram_values, 1e-3, rng)

    monkeypatch.setattr(sos, "_solution_values", inaccurate)
    monkeypatch.setattr(sos, "refine_certificate", lambda ids, z, grams, margin, *_: (
        grams, check_certificate(ids, z, grams, margin)))
    out = tmp_path / "m.npz"
    assert main(["synth-ccm", "--out", str(out), "--max-margin", "1e-5"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "a posteriori certificate failed" in err
    assert "exceeds max_margin 1.000e-05 1/s" in err
    assert err.endswith("raise --max-margin or tighten --tolerance")
    assert files_in(tmp_path) == []


def test_command_line_helpers_report_errors_with_a_status(tmp_path, capsys):
    from decm_mj.cli import main

    # bad input: one line on stderr, exit 2, nothing written
    assert main(["synth-ccm", "--out", str(tmp_path / "m.npz"), "--features", "poly"]) == 2
    err = capsys.readouterr().err
    assert "needs features 'trig'" in err and len(err.strip().splitlines()) == 1
    assert files_in(tmp_path) == []
