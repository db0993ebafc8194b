"""The DE-CCM paper authors' published dual metric as a package artifact.

``decm_mj/data/authors_metric_W.json`` holds the authors' W(phi, v_x) as exact polynomial
coefficients (lambda = 0.8, w_lower = 0.01, w_upper = 1.269), taken from the MATLAB handle
``controller.W_fcn`` of ``pvtol/ccm_0.8_plim_0.33pi.mat`` in their public repository
boranzhao/de-ccm-w-learning (commit 4bfacdde7dac708350d49a1be8aa85ffc0a6f211; the
provenance note is ``decm_mj/data/authors_metric_W.md``). The repository has no licence
file, so the package ships these coefficients with that note, not the .mat file.

The JSON's polynomial is W = sum_k C_k phi^i_k v_x^j_k (15 monomials, i + j <= 4, C_k
symmetric 6x6 in the state order [p_x, p_z, phi, v_x, v_z, phidot]): exactly the ``"poly"``
feature kind of :class:`~decm_mj.ccm.metric.Metric` with exponents (i, 0, j), so the
artifact ``decm_mj/data/metric_authors.npz`` (``decm-mj run --metric authors``) is the
same format as the project's own ``metric.npz``. Regenerate it (developer command; runs
the project's verification, about a minute, and stores the report in the meta)::

    python -m decm_mj.ccm.authors [--json PATH] [--out PATH] [--no-verify]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from decm_mj.ccm.metric import AUTHORS_METRIC_PATH, DATA_DIR, Metric, MetricError
from decm_mj.fileio import sha256_file
from decm_mj.params import STATE_DIM

AUTHORS_JSON_PATH = DATA_DIR / "authors_metric_W.json"
PROVENANCE = {
    "repository": "boranzhao/de-ccm-w-learning",
    "commit": "4bfacdde7dac708350d49a1be8aa85ffc0a6f211",
    "file": "pvtol/ccm_0.8_plim_0.33pi.mat",
    "field": "controller.W_fcn",
    "licence": "none in the repository; the coefficients are shipped with this provenance "
               "note, not the .mat file",
}


def read_polynomial(path: str | os.PathLike = AUTHORS_JSON_PATH) -> dict:
    """The JSON polynomial: {exponents (K, 2) int (i, j), coefficients (K, 6, 6), lambda,
    w_lower, w_upper, source}; MetricError naming the file and the bad entry."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        exps = np.asarray(data["exponents"], dtype=np.int64)
        coeffs = np.asarray(data["coefficients"], dtype=float)
        rate, wl, wu = float(data["lambda"]), float(data["w_lower"]), float(data["w_upper"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MetricError(f"polynomial metric file {path} is unreadable: {exc!r}") from exc
    if exps.ndim != 2 or exps.shape[1] != 2 or np.any(exps < 0):
        raise MetricError(f"{path}: exponents must be (K, 2) non-negative, got {exps.shape}")
    if coeffs.shape != (exps.shape[0], STATE_DIM, STATE_DIM):
        raise MetricError(f"{path}: coefficients must have shape ({exps.shape[0]}, 6, 6), "
                          f"got {coeffs.shape}")
    asym = float(np.abs(coeffs - coeffs.transpose(0, 2, 1)).max())
    if asym != 0.0:
        raise MetricError(f"{path}: coefficient matrices are not symmetric (max {asym:.3e})")
    if len({tuple(e) for e in exps.tolist()}) != exps.shape[0]:
        raise MetricError(f"{path}: repeated monomials in exponents")
    for name, v in (("lambda", rate), ("w_lower", wl), ("w_upper", wu)):
        if not (math.isfinite(v) and v > 0):
            raise MetricError(f"{path}: {name} must be positive, got {v!r}")
    return {"exponents": exps, "coefficients": coeffs, "lambda": rate, "w_lower": wl,
            "w_upper": wu, "source": data.get("source", {})}


def polynomial_W(poly: dict, x: np.ndarray) -> np.ndarray:
    """W(x) (..., 6, 6) straight from the JSON polynomial, sum_k C_k phi^i v_x^j (a reference
    evaluation independent of :class:`Metric`)."""
    x = np.asarray(x, dtype=float)
    phi, vx = x[..., 2], x[..., 3]
    out = np.zeros((*x.shape[:-1], STATE_DIM, STATE_DIM))
    for (i, j), C in zip(poly["exponents"].tolist(), poly["coefficients"], strict=True):
        out += (phi ** i * vx ** j)[..., None, None] * C
    return out


def metric_from_polynomial(path: str | os.PathLike = AUTHORS_JSON_PATH) -> Metric:
    """The JSON polynomial as a ``"poly"`` :class:`Metric` (exponents (i, 0, j)), exact:
    the coefficients are copied, not refitted. Meta: provenance and the JSON's sha256."""
    poly = read_polynomial(path)
    e = poly["exponents"]
    exps = np.stack([e[:, 0], np.zeros_like(e[:, 0]), e[:, 1]], axis=1)
    meta = {
        "created_by": "python -m decm_mj.ccm.authors",
        "method": "authors' published metric (exact polynomial coefficients)",
        "features": "poly", "degree": int(e.sum(axis=1).max()), "n_features": int(e.shape[0]),
        "provenance": {**PROVENANCE, **{k: v for k, v in poly["source"].items()
                                         if k in ("repository", "commit", "file")}},
        "source_json": Path(path).name, "source_json_sha256": sha256_file(path),
        "condition_number": poly["w_upper"] / poly["w_lower"],
    }
    return Metric("poly", exps, poly["coefficients"], poly["lambda"], poly["w_lower"],
                  poly["w_upper"], meta)


def build_authors_metric(json_path: str | os.PathLike = AUTHORS_JSON_PATH,
                         out_path: str | os.PathLike = AUTHORS_METRIC_PATH, *,
                         verify: bool = True, settings=None) -> tuple[Metric, Path]:
    """Convert the JSON into the metric artifact at ``out_path``; with ``verify`` the
    project's verification (:func:`decm_mj.ccm.verify.verify_metric`, default settings
    unless ``settings``) runs at the metric's rate and its report is stored in the meta
    under ``verification`` (numbers as measured, also when the check does not pass)."""
    metric = metric_from_polynomial(json_path)
    if verify:
        from dataclasses import asdict

        from decm_mj.ccm.verify import VerificationSettings, verify_metric

        settings = settings or VerificationSettings()
        tic = time.perf_counter()
        report = verify_metric(metric, settings=settings)
        rec = {**report.to_dict(), "n_phi": settings.n_phi, "n_vx": settings.n_vx,
               "seed": settings.seed, "time_s": time.perf_counter() - tic}
        metric = Metric(metric.feature_kind, metric.exponents, metric.coeffs, metric.rate,
                        metric.w_lower, metric.w_upper,
                        {**metric.meta, "verification": rec,
                         "verification_settings": asdict(settings)})
    return metric, metric.save(out_path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m decm_mj.ccm.authors",
        description="convert the authors' polynomial metric (JSON) into a metric artifact")
    parser.add_argument("--json", default=str(AUTHORS_JSON_PATH))
    parser.add_argument("--out", default=str(AUTHORS_METRIC_PATH))
    parser.add_argument("--no-verify", action="store_true")
    args = parser.parse_args(argv)
    metric, path = build_authors_metric(args.json, args.out, verify=not args.no_verify)
    v = metric.meta.get("verification")
    print(f"wrote {path}: {metric.exponents.shape[0]} poly features, rate {metric.rate}, "
          f"w in [{metric.w_lower:.6g}, {metric.w_upper:.6g}]")
    if v:
        print(f"  verification: ok {v['ok']}, certified rate {v['certified_rate']:.6f} 1/s at "
              f"{v['certified_rate_state']}, max eig C / ||W|| {v['max_eig_C_relative']:.3e}, "
              f"W eigenvalues [{v['w_eig_min']:.6g}, {v['w_eig_max']:.6g}], condition number "
              f"{v['condition_number']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
