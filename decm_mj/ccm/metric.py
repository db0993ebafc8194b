"""Dual contraction metric W(x) = sum_k h_k(phi, v_x) C_k and its derivatives.

W depends on (phi, v_x) only (a strong CCM for this plant cannot depend on v_z or phidot).
The feature basis is recorded with the coefficients:

* ``"trig"``: h_k = sin(phi)^a cos(phi)^b v_x^c,
* ``"poly"``: h_k = phi^a v_x^c (b must be 0),

with integer exponents ``exponents[k] = (a, b, c)``. ``coeffs`` has shape (K, 6, 6), each
symmetric. M(x) = W(x)^{-1} is the contraction metric. The artifact (``.npz`` with a JSON
``meta`` string) is written by ``decm-mj synth-ccm`` and loaded by :func:`load_metric`,
which takes a name of :data:`METRIC_NAMES` (``own``, ``authors``) or a path.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from decm_mj.ccm.names import (  # noqa: F401 (re-exported: their one definition is there)
    AUTHORS_METRIC_PATH,
    DATA_DIR,
    DEFAULT_METRIC_PATH,
    FEATURE_KINDS,
    METRIC_NAMES,
    MetricError,
    resolve_metric_path,
)
from decm_mj.fileio import atomic_savez
from decm_mj.params import STATE_DIM


@numba.njit(cache=True, fastmath=False)
def feature_values(kind: int, exps: np.ndarray, phi: float, vx: float,
                   h: np.ndarray, h_phi: np.ndarray, h_vx: np.ndarray) -> None:
    """Fill h (K,), dh/dphi (K,), dh/dv_x (K,) for one (phi, v_x). Numba kernel."""
    if kind == 0:
        a1, b1 = np.sin(phi), np.cos(phi)
        da, db = b1, -a1
    else:
        a1, b1 = phi, 1.0
        da, db = 1.0, 0.0
    for k in range(exps.shape[0]):
        ea, eb, ec = exps[k, 0], exps[k, 1], exps[k, 2]
        pa = a1 ** ea
        pb = b1 ** eb
        pc = vx ** ec
        dpa = ea * a1 ** (ea - 1) * da if ea > 0 else 0.0
        dpb = eb * b1 ** (eb - 1) * db if eb > 0 else 0.0
        dpc = ec * vx ** (ec - 1) if ec > 0 else 0.0
        h[k] = pa * pb * pc
        h_phi[k] = (dpa * pb + pa * dpb) * pc
        h_vx[k] = pa * pb * dpc


@numba.njit(cache=True, fastmath=False)
def metric_value(kind: int, exps: np.ndarray, coeffs: np.ndarray, phi: float, vx: float,
                 h: np.ndarray, hp: np.ndarray, hv: np.ndarray, W: np.ndarray) -> None:
    """Fill W (6, 6) at one (phi, v_x), summed over the features in k order as
    :func:`metric_eval` sums it (without dW). Scratch: h, hp, hv (K,). Numba kernel."""
    feature_values(kind, exps, phi, vx, h, hp, hv)
    K = exps.shape[0]
    for i in range(6):
        for j in range(6):
            s0 = 0.0
            for k in range(K):
                s0 += h[k] * coeffs[k, i, j]
            W[i, j] = s0


@numba.njit(cache=True, fastmath=False)
def metric_eval(kind: int, exps: np.ndarray, coeffs: np.ndarray, phi: float, vx: float,
                W: np.ndarray, W_phi: np.ndarray, W_vx: np.ndarray) -> None:
    """Fill W, dW/dphi, dW/dv_x (each 6x6) at one (phi, v_x). Numba kernel."""
    K = exps.shape[0]
    h = np.empty(K)
    hp = np.empty(K)
    hv = np.empty(K)
    feature_values(kind, exps, phi, vx, h, hp, hv)
    for i in range(6):
        for j in range(6):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for k in range(K):
                c = coeffs[k, i, j]
                s0 += h[k] * c
                s1 += hp[k] * c
                s2 += hv[k] * c
            W[i, j] = s0
            W_phi[i, j] = s1
            W_vx[i, j] = s2


def _features_numpy(kind: str, exps: np.ndarray, phi: np.ndarray, vx: np.ndarray):
    """h, dh/dphi, dh/dvx with shape (..., K) for arrays phi, vx (...)."""
    phi = np.asarray(phi, float)[..., None]
    vx = np.asarray(vx, float)[..., None]
    ea, eb, ec = exps[:, 0], exps[:, 1], exps[:, 2]
    if kind == "trig":
        a1, b1, da, db = np.sin(phi), np.cos(phi), np.cos(phi), -np.sin(phi)
    else:
        a1, b1, da, db = phi, np.ones_like(phi), np.ones_like(phi), np.zeros_like(phi)

    def pw(base, e):
        return np.where(e > 0, base ** np.maximum(e, 0), 1.0)

    def dpw(base, e):
        return np.where(e > 0, e * base ** np.maximum(e - 1, 0), 0.0)

    pa, pb, pc = pw(a1, ea), pw(b1, eb), pw(vx, ec)
    h = pa * pb * pc
    h_phi = (dpw(a1, ea) * da * pb + pa * dpw(b1, eb) * db) * pc
    h_vx = pa * pb * dpw(vx, ec)
    return h, h_phi, h_vx


def evaluate_features(kind: str, exponents: np.ndarray, phi: np.ndarray, vx: np.ndarray):
    """Features h_k and their partials dh_k/dphi, dh_k/dv_x, each (..., K), in numpy.

    kind: ``"trig"`` or ``"poly"``; exponents (K, 3) int; phi (rad) and vx (m/s) arrays of
    equal shape (...). The vectorized counterpart of the numba kernel ``feature_values``.
    """
    if kind not in FEATURE_KINDS:
        raise ValueError(f"unknown feature kind {kind!r}; valid: {sorted(FEATURE_KINDS)}")
    return _features_numpy(kind, np.asarray(exponents, dtype=np.int64), phi, vx)


@dataclass(frozen=True)
class Metric:
    """A dual metric W(x) in a feature basis of (phi, v_x).

    feature_kind: ``"trig"`` or ``"poly"``; exponents: int (K, 3); coeffs: (K, 6, 6)
    symmetric; rate: the contraction rate lambda (1/s) it was synthesized for;
    w_lower, w_upper: the synthesis bounds w_lower I <= W <= w_upper I; meta: settings and
    the verification report.
    """

    feature_kind: str
    exponents: np.ndarray
    coeffs: np.ndarray
    rate: float
    w_lower: float
    w_upper: float
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.feature_kind not in FEATURE_KINDS:
            raise MetricError(
                f"unknown feature kind {self.feature_kind!r}; valid: {sorted(FEATURE_KINDS)}")
        exps = np.ascontiguousarray(self.exponents, dtype=np.int64)
        coeffs = np.ascontiguousarray(self.coeffs, dtype=float)
        if exps.ndim != 2 or exps.shape[1] != 3:
            raise MetricError(f"exponents must have shape (K, 3), got {exps.shape}")
        if coeffs.shape != (exps.shape[0], STATE_DIM, STATE_DIM):
            raise MetricError(
                f"coeffs must have shape ({exps.shape[0]}, 6, 6), got {coeffs.shape}")
        if not np.all(np.isfinite(coeffs)):
            raise MetricError("metric coefficients contain non-finite values")
        if self.feature_kind == "poly" and np.any(exps[:, 1] != 0):
            raise MetricError("poly features take exponents (a, 0, c)")
        object.__setattr__(self, "exponents", exps)
        object.__setattr__(self, "coeffs", 0.5 * (coeffs + coeffs.transpose(0, 2, 1)))
        self.exponents.setflags(write=False)
        self.coeffs.setflags(write=False)

    @property
    def kind_code(self) -> int:
        return FEATURE_KINDS[self.feature_kind]

    @property
    def condition_number(self) -> float:
        return self.w_upper / self.w_lower

    def _features(self, x: np.ndarray):
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (STATE_DIM,):
            raise ValueError(f"states must have shape (..., 6), got {x.shape}")
        return _features_numpy(self.feature_kind, self.exponents, x[..., 2], x[..., 3])

    def W(self, x: np.ndarray) -> np.ndarray:
        """Dual metric W(x), (..., 6, 6)."""
        h, _, _ = self._features(x)
        return np.einsum("...k,kij->...ij", h, self.coeffs)

    def dW_dx(self, x: np.ndarray) -> np.ndarray:
        """dW/dx_i, (..., 6, 6, 6) with the derivative index first: out[..., i, :, :]."""
        x = np.asarray(x, dtype=float)
        _, hp, hv = self._features(x)
        out = np.zeros((*x.shape[:-1], STATE_DIM, STATE_DIM, STATE_DIM))
        out[..., 2, :, :] = np.einsum("...k,kij->...ij", hp, self.coeffs)
        out[..., 3, :, :] = np.einsum("...k,kij->...ij", hv, self.coeffs)
        return out

    def M(self, x: np.ndarray) -> np.ndarray:
        """Metric M(x) = W(x)^{-1}, (..., 6, 6)."""
        return np.linalg.inv(self.W(x))

    def to_dict(self) -> dict:
        return {
            "feature_kind": self.feature_kind, "rate": self.rate,
            "w_lower": self.w_lower, "w_upper": self.w_upper, **self.meta,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the artifact atomically (a temp file renamed into place)."""
        meta = json.dumps(self.to_dict(), sort_keys=True, default=float)
        return atomic_savez(path, compressed=False, exponents=self.exponents,
                            coeffs=self.coeffs, meta=np.array(meta))


def check_positive_definite(metric: Metric, n_phi: int = 41, n_vx: int = 41) -> float:
    """Smallest eigenvalue of W over a (phi, v_x) grid of X; MetricError if not > 0."""
    phi = np.linspace(-np.pi / 3, np.pi / 3, n_phi)
    vx = np.linspace(-2.0, 2.0, n_vx)
    P, V = np.meshgrid(phi, vx, indexing="ij")
    x = np.zeros((P.size, STATE_DIM))
    x[:, 2], x[:, 3] = P.ravel(), V.ravel()
    eig_min = float(np.linalg.eigvalsh(metric.W(x)).min())
    if not eig_min > 0:
        raise MetricError(f"metric W is not positive definite on X: min eigenvalue {eig_min:.3e}")
    return eig_min


def load_metric(metric: str | os.PathLike | None = None) -> Metric:
    """Load a metric artifact: a name of :data:`METRIC_NAMES` (``own``, the default
    ``decm_mj/data/metric.npz``; ``authors``, ``decm_mj/data/metric_authors.npz``) or a path.

    Raises MetricError naming the file if it is missing, corrupt, for another state
    dimension or not positive definite, and naming the string for an unknown name.
    """
    path = resolve_metric_path(metric)
    if not path.exists():
        raise MetricError(f"metric file {path} does not exist; run `decm-mj synth-ccm`")
    try:
        with np.load(path, allow_pickle=False) as z:
            exps, coeffs = z["exponents"], z["coeffs"]
            meta = json.loads(str(z["meta"]))
        kind = meta.pop("feature_kind")
        rate, wl, wu = meta.pop("rate"), meta.pop("w_lower"), meta.pop("w_upper")
    except Exception as exc:  # zip, key or JSON errors: the file is corrupt
        raise MetricError(f"metric file {path} is corrupt: {exc}") from exc
    if coeffs.ndim != 3 or coeffs.shape[1] != coeffs.shape[2]:
        raise MetricError(f"metric file {path}: coefficients of shape {coeffs.shape} are not "
                          "a stack of square matrices")
    if coeffs.shape[1] != STATE_DIM:
        raise MetricError(f"metric file {path} is for a {coeffs.shape[1]}-dimensional state; "
                          f"this plant's state has {STATE_DIM} (p_x, p_z, phi, v_x, v_z, "
                          "phidot)")
    try:
        metric = Metric(kind, exps, coeffs, float(rate), float(wl), float(wu), meta)
        check_positive_definite(metric)
    except (MetricError, TypeError, ValueError) as exc:
        raise MetricError(f"metric file {path}: {exc}") from exc
    return metric
