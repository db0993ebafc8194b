"""The authors' published metric: the JSON polynomial, its artifact, W and dW/dx, and the
project's verification of it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from decm_mj.ccm.authors import (
    AUTHORS_JSON_PATH,
    build_authors_metric,
    metric_from_polynomial,
    polynomial_W,
    read_polynomial,
)
from decm_mj.ccm.metric import (
    AUTHORS_METRIC_PATH,
    DEFAULT_METRIC_PATH,
    METRIC_NAMES,
    MetricError,
    load_metric,
    metric_eval,
    resolve_metric_path,
)
from decm_mj.ccm.verify import VerificationSettings, verify_metric
from decm_mj.fileio import sha256_file
from decm_mj.params import STATE_SET


def raw_json() -> dict:
    return json.loads(AUTHORS_JSON_PATH.read_text())


def json_W_and_partials(x: np.ndarray):
    """W, dW/dphi, dW/dv_x straight from the raw JSON (exponents (i, j), phi^i v_x^j),
    differentiated by hand: independent of Metric and of read_polynomial."""
    data = raw_json()
    phi, vx = x[:, 2], x[:, 3]
    W = np.zeros((x.shape[0], 6, 6))
    Wp, Wv = np.zeros_like(W), np.zeros_like(W)
    for (i, j), C in zip(data["exponents"], data["coefficients"], strict=True):
        C = np.array(C)
        W += np.einsum("n,ab->nab", phi ** i * vx ** j, C)
        if i > 0:
            Wp += np.einsum("n,ab->nab", i * phi ** (i - 1) * vx ** j, C)
        if j > 0:
            Wv += np.einsum("n,ab->nab", j * phi ** i * vx ** (j - 1), C)
    return W, Wp, Wv


def random_states(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(STATE_SET.lo, STATE_SET.hi, size=(n, 6))


def test_the_json_is_the_published_degree_4_polynomial():
    data = raw_json()
    assert data["source"]["repository"] == "boranzhao/de-ccm-w-learning"
    assert data["source"]["file"] == "pvtol/ccm_0.8_plim_0.33pi.mat"
    exps = sorted(tuple(e) for e in data["exponents"])
    assert exps == sorted((i, j) for i in range(5) for j in range(5) if i + j <= 4)
    C = np.array(data["coefficients"])
    assert C.shape == (15, 6, 6) and np.array_equal(C, C.transpose(0, 2, 1))
    assert data["lambda"] == 0.8
    assert data["w_lower"] == pytest.approx(0.01, rel=1e-4)
    assert data["w_upper"] == pytest.approx(1.269, rel=1e-3)


def test_the_poly_kind_represents_the_polynomial_exactly():
    metric = load_metric("authors")
    assert metric.feature_kind == "poly" and np.all(metric.exponents[:, 1] == 0)
    data = raw_json()
    assert metric.exponents[:, [0, 2]].tolist() == data["exponents"]
    assert np.array_equal(metric.coeffs, np.array(data["coefficients"]))  # copied, not fitted
    x = random_states(500, seed=11)
    W, Wp, Wv = json_W_and_partials(x)
    assert np.abs(metric.W(x) - W).max() < 1e-12
    dW = metric.dW_dx(x)
    assert np.abs(dW[:, 2] - Wp).max() < 1e-12
    assert np.abs(dW[:, 3] - Wv).max() < 1e-12
    assert not np.any(dW[:, [0, 1, 4, 5]])
    np.testing.assert_allclose(polynomial_W(read_polynomial(), x), W, rtol=0, atol=1e-12)


def test_the_numba_kernel_evaluates_the_same_polynomial():
    metric = load_metric("authors")
    x = random_states(50, seed=12)
    W, Wp, Wv = json_W_and_partials(x)
    out = np.empty((3, 6, 6))
    for n in range(x.shape[0]):
        metric_eval(metric.kind_code, metric.exponents, np.ascontiguousarray(metric.coeffs),
                    x[n, 2], x[n, 3], out[0], out[1], out[2])
        assert np.abs(out[0] - W[n]).max() < 1e-12
        assert np.abs(out[1] - Wp[n]).max() < 1e-12
        assert np.abs(out[2] - Wv[n]).max() < 1e-12


def test_dW_dx_matches_central_differences_of_the_json_polynomial():
    metric = load_metric("authors")
    x = random_states(200, seed=13)
    dW = metric.dW_dx(x)
    h = 1e-5
    for i in (2, 3):
        e = np.zeros(6)
        e[i] = h
        fd = (json_W_and_partials(x + e)[0] - json_W_and_partials(x - e)[0]) / (2 * h)
        assert np.abs(dW[:, i] - fd).max() < 1e-8, f"dW/dx_{i}"


def test_the_artifact_is_reproduced_from_the_json(tmp_path):
    metric, path = build_authors_metric(AUTHORS_JSON_PATH, tmp_path / "m.npz", verify=False)
    committed = load_metric(AUTHORS_METRIC_PATH)
    assert np.array_equal(metric.coeffs, committed.coeffs)
    assert np.array_equal(metric.exponents, committed.exponents)
    assert (metric.rate, metric.w_lower, metric.w_upper) == (
        committed.rate, committed.w_lower, committed.w_upper)
    assert committed.meta["source_json_sha256"] == sha256_file(AUTHORS_JSON_PATH)
    prov = committed.meta["provenance"]
    assert prov["repository"] == "boranzhao/de-ccm-w-learning"
    assert prov["commit"] == "4bfacdde7dac708350d49a1be8aa85ffc0a6f211"
    assert prov["file"] == "pvtol/ccm_0.8_plim_0.33pi.mat"
    loaded = load_metric(path)
    assert np.array_equal(loaded.coeffs, committed.coeffs)


def test_the_stored_verification_is_the_measured_one():
    """The committed report (201 x 201 vertex grid + 1e5 random states): condition number
    127.06 and a certified rate slightly below the design rate 0.8."""
    ver = load_metric("authors").meta["verification"]
    assert ver["n_grid_states"] == 201 * 201 * 4 and ver["n_random_states"] == 100_000
    assert ver["condition_number"] == pytest.approx(127.06, abs=0.01)
    assert ver["w_positive_definite"]
    assert 0.78 < ver["certified_rate"] < 0.8 and not ver["ok"]


def test_a_coarse_verification_agrees_with_the_stored_report():
    metric = load_metric("authors")
    ver = metric.meta["verification"]
    rep = verify_metric(metric, settings=VerificationSettings(n_phi=21, n_vx=21, n_random=2000))
    assert rep.w_positive_definite
    assert rep.w_eig_min >= ver["w_eig_min"] - 1e-12  # the full grid contains the worst point
    assert rep.w_eig_max <= ver["w_eig_max"] + 1e-12
    assert rep.certified_rate >= ver["certified_rate"] - 1e-9
    assert rep.certified_rate < 0.8  # the shortfall shows already on the coarse grid


def test_metric_names_and_paths(tmp_path):
    assert METRIC_NAMES == {"own": DEFAULT_METRIC_PATH, "authors": AUTHORS_METRIC_PATH}
    assert resolve_metric_path(None) == DEFAULT_METRIC_PATH
    assert resolve_metric_path("own") == DEFAULT_METRIC_PATH
    assert resolve_metric_path("authors") == AUTHORS_METRIC_PATH
    assert load_metric("own").feature_kind == "trig"
    copy = tmp_path / "mine.npz"
    copy.write_bytes(AUTHORS_METRIC_PATH.read_bytes())
    assert load_metric(str(copy)).feature_kind == "poly"
    with pytest.raises(MetricError, match="unknown metric 'theirs'; valid: own, authors"):
        load_metric("theirs")


def test_a_metric_file_for_another_state_dimension_is_named(tmp_path):
    path = tmp_path / "four.npz"
    meta = {"feature_kind": "poly", "rate": 0.8, "w_lower": 0.01, "w_upper": 1.0}
    np.savez(path, exponents=np.zeros((1, 3), dtype=np.int64), coeffs=np.eye(4)[None],
             meta=np.array(json.dumps(meta)))
    with pytest.raises(MetricError, match="4-dimensional state"):
        load_metric(path)


@pytest.mark.parametrize("damage", ["asymmetric", "shape", "missing_key", "not_json"])
def test_bad_polynomial_json_is_named(tmp_path, damage):
    data = raw_json()
    if damage == "asymmetric":
        data["coefficients"][3][0][2] += 1e-3
    elif damage == "shape":
        data["coefficients"] = data["coefficients"][:-1]
    elif damage == "missing_key":
        del data["lambda"]
    path = tmp_path / "poly.json"
    path.write_text("{" if damage == "not_json" else json.dumps(data))
    with pytest.raises(MetricError, match=r"poly\.json"):
        metric_from_polynomial(path)
