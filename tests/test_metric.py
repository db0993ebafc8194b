"""The metric representation: derivatives, numba kernel, artifact loader and its errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from decm_mj.ccm.metric import (
    DEFAULT_METRIC_PATH,
    Metric,
    MetricError,
    evaluate_features,
    feature_values,
    load_metric,
    metric_eval,
)
from decm_mj.ccm.problem import feature_exponents
from decm_mj.params import STATE_SET


def random_metric(kind: str, degree: int, seed: int = 0) -> Metric:
    """A positive definite metric with random coefficients (identity-dominated)."""
    rng = np.random.default_rng(seed)
    exps = feature_exponents(kind, degree)
    coeffs = 0.02 * rng.standard_normal((exps.shape[0], 6, 6))
    coeffs = coeffs + coeffs.transpose(0, 2, 1)
    coeffs[0] += 5.0 * np.eye(6)  # the constant feature comes first
    return Metric(kind, exps, coeffs, 0.8, 0.01, 10.0)


def random_states(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(STATE_SET.lo, STATE_SET.hi, size=(n, 6))


@pytest.mark.parametrize(("kind", "degree"), [("trig", 2), ("trig", 3), ("poly", 4)])
def test_dW_dx_matches_central_differences(kind, degree):
    metric = random_metric(kind, degree)
    x = random_states(50)
    analytic = metric.dW_dx(x)
    h = 1e-5
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        fd = (metric.W(x + e) - metric.W(x - e)) / (2 * h)
        assert np.abs(analytic[:, i] - fd).max() < 1e-6, f"dW/dx_{i}"
    # W depends on (phi, v_x) only: the other partials are exactly zero
    assert not np.any(analytic[:, [0, 1, 4, 5]])


def test_default_artifact_dW_dx_matches_central_differences():
    metric = load_metric()
    x = random_states(200, seed=3)
    h = 1e-5
    for i in (2, 3):
        e = np.zeros(6)
        e[i] = h
        fd = (metric.W(x + e) - metric.W(x - e)) / (2 * h)
        assert np.abs(metric.dW_dx(x)[:, i] - fd).max() < 1e-6


@pytest.mark.parametrize(("kind", "degree"), [("trig", 2), ("poly", 4)])
def test_numba_kernel_matches_numpy(kind, degree):
    metric = random_metric(kind, degree, seed=2)
    x = random_states(20)
    W, Wp, Wv = (np.empty((6, 6)) for _ in range(3))
    K = metric.exponents.shape[0]
    h, hp, hv = np.empty(K), np.empty(K), np.empty(K)
    h_np, hp_np, hv_np = evaluate_features(kind, metric.exponents, x[:, 2], x[:, 3])
    for n, xn in enumerate(x):
        metric_eval(metric.kind_code, metric.exponents, metric.coeffs, xn[2], xn[3], W, Wp, Wv)
        np.testing.assert_allclose(W, metric.W(xn), rtol=0, atol=1e-13)
        np.testing.assert_allclose(Wp, metric.dW_dx(xn)[2], rtol=0, atol=1e-13)
        np.testing.assert_allclose(Wv, metric.dW_dx(xn)[3], rtol=0, atol=1e-13)
        feature_values(metric.kind_code, metric.exponents, xn[2], xn[3], h, hp, hv)
        np.testing.assert_allclose(np.stack([h, hp, hv]),
                                   np.stack([h_np[n], hp_np[n], hv_np[n]]), atol=1e-14)


def test_M_is_the_inverse_and_batch_shapes():
    metric = random_metric("trig", 2)
    x = random_states(24).reshape(4, 6, 6)
    W, M = metric.W(x), metric.M(x)
    assert W.shape == M.shape == (4, 6, 6, 6)
    np.testing.assert_allclose(W @ M, np.broadcast_to(np.eye(6), W.shape), atol=1e-12)
    np.testing.assert_array_equal(W, np.swapaxes(W, -1, -2))


def test_save_load_roundtrip(tmp_path):
    metric = random_metric("trig", 2)
    meta_metric = Metric(metric.feature_kind, metric.exponents, metric.coeffs, 0.8, 0.01, 10.0,
                         {"method": "test", "numbers": [1.5, 2.5]})
    path = meta_metric.save(tmp_path / "m.npz")
    loaded = load_metric(path)
    np.testing.assert_array_equal(loaded.coeffs, metric.coeffs)
    np.testing.assert_array_equal(loaded.exponents, metric.exponents)
    assert (loaded.rate, loaded.w_lower, loaded.w_upper) == (0.8, 0.01, 10.0)
    assert loaded.meta == {"method": "test", "numbers": [1.5, 2.5]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]  # no temp file left


def test_missing_file_is_a_clear_error(tmp_path):
    path = tmp_path / "nope.npz"
    with pytest.raises(MetricError, match="does not exist"):
        load_metric(path)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "no_coeffs", "bad_json",
                                    "bad_shape"])
def test_corrupt_file_is_a_clear_error(tmp_path, damage):
    good = random_metric("trig", 2).save(tmp_path / "good.npz")
    path = tmp_path / "bad.npz"
    if damage == "garbage":
        path.write_bytes(b"this is not a zip archive" * 10)
    elif damage == "truncated":
        path.write_bytes(good.read_bytes()[:200])
    else:
        with np.load(good) as z:
            arrays = {k: z[k] for k in z.files}
        if damage == "no_coeffs":
            del arrays["coeffs"]
        elif damage == "bad_json":
            arrays["meta"] = np.array("{not json")
        else:
            arrays["coeffs"] = arrays["coeffs"][:, :5, :5]
        np.savez(path, **arrays)
    with pytest.raises(MetricError, match=str(path.name)):
        load_metric(path)
    assert zipfile.is_zipfile(good)


def test_non_positive_definite_file_is_a_clear_error(tmp_path):
    metric = random_metric("trig", 2)
    coeffs = np.array(metric.coeffs)
    coeffs[0] -= 10.0 * np.eye(6)  # constant part negative definite
    bad = Metric("trig", metric.exponents, coeffs, 0.8, 0.01, 10.0)
    path = bad.save(tmp_path / "neg.npz")
    with pytest.raises(MetricError, match="not positive definite"):
        load_metric(path)


def test_constructor_rejects_bad_coefficients():
    exps = feature_exponents("trig", 1)
    with pytest.raises(MetricError, match="shape"):
        Metric("trig", exps, np.zeros((exps.shape[0], 5, 5)), 0.8, 0.01, 1.0)
    with pytest.raises(MetricError, match="non-finite"):
        Metric("trig", exps, np.full((exps.shape[0], 6, 6), np.nan), 0.8, 0.01, 1.0)
    with pytest.raises(MetricError, match="unknown feature kind"):
        Metric("fourier", exps, np.zeros((exps.shape[0], 6, 6)), 0.8, 0.01, 1.0)


def test_default_artifact_is_the_certified_metric():
    metric = load_metric()
    assert DEFAULT_METRIC_PATH.exists()
    assert metric.rate == 0.8 and metric.w_lower == 0.01
    assert metric.condition_number <= 128.0
    assert metric.feature_kind == "trig" and metric.meta["method"] == "sos"
    ver = metric.meta["verification"]
    assert ver["ok"] and ver["certified_rate"] >= 0.8 and ver["n_random_states"] == 100_000
    assert ver["n_grid_states"] >= 201 * 201 * 4
    assert metric.meta["synthesis"]["certificate"]["certified"]
    json.dumps(metric.meta)  # plain JSON
