"""Make a contraction metric: synthesize, verify and store it (behind ``decm-mj synth-ccm``).

:func:`synth_ccm` validates every argument first, runs the synthesis (certified SOS by
default, gridded LMIs as the fast option), verifies the result independently
(:mod:`decm_mj.ccm.verify`) and only then writes the artifact, atomically, through
:meth:`decm_mj.ccm.metric.Metric.save`. Any failure (bad input, infeasible request, solver
failure, failed certificate or verification) raises and writes nothing.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from decm_mj.ccm.metric import FEATURE_KINDS, Metric
from decm_mj.ccm.names import METHODS
from decm_mj.ccm.problem import SynthesisError, feature_exponents
from decm_mj.ccm.sos import SosSettings, synthesize_sos
from decm_mj.ccm.synthesis import GridSettings, synthesize_grid
from decm_mj.ccm.verify import VerificationSettings, verify_metric
from decm_mj.dynamics.model import PlanarQuadrotor

#: Default feature degree per basis (trig 2: certified 127.3 in seconds; poly 4: the
#: authors' 15 monomials).
DEFAULT_DEGREE = {"trig": 2, "poly": 4}


def _check_out_path(out_path) -> Path:
    if not isinstance(out_path, (str, os.PathLike)):
        raise ValueError(f"out_path must be a path, got {out_path!r}")
    path = Path(out_path)
    if path.suffix != ".npz":
        raise ValueError(f"out_path must end in .npz, got {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"out_path {str(path)!r} is a directory")
    return path


def _default_max_margin(margin) -> float:
    """SosSettings' default max_margin, or the margin itself when that is larger."""
    default = SosSettings.max_margin
    if isinstance(margin, (int, float)) and not isinstance(margin, bool) and margin > default:
        return float(margin)
    return default


def _certificate_summary(cert: dict, requested_margin: float) -> dict:
    """The JSON part of an SOS certificate that goes into the report: the proved slack, the
    margin it was proved at (and the one asked for), the error bounds, each solve."""
    return {"certified": cert["certified"], "margin": cert["margin"],
            "requested_margin": requested_margin,
            "condition_error_bound": cert["condition_error_bound"],
            "condition_slack": cert["condition_slack"],
            "fit_residual": cert["fit_residual"], "solver_status": cert["solver_status"],
            "attempts": cert["attempts"], "stage1_attempts": cert.get("stage1_attempts"),
            "bound_error_bounds": {r["identity"]: r["error_bound"] for r in cert["identities"]
                                   if not r["identity"].startswith("condition")}}


def _summary(metric: Metric, method: str, synthesis: dict, verification: dict) -> dict:
    return {"method": method, "features": metric.feature_kind,
            "degree": int(metric.meta.get("degree", -1)),
            "n_features": int(metric.exponents.shape[0]), "rate": metric.rate,
            "w_lower": metric.w_lower, "w_upper": metric.w_upper,
            "condition_number": metric.condition_number,
            "synthesis": synthesis, "verification": verification}


def synth_ccm(out_path: str | os.PathLike, method: str = "sos",
              rate: float = 0.8, features: str = "trig", degree: int | None = None,
              w_lower: float = 0.01, *, margin: float = 1e-6, max_margin: float | None = None,
              tolerance: float | None = None, max_condition_number: float = 1e4,
              grid: tuple[int, int] = (15, 15), rate_margin: float = 0.005,
              smooth_condition_number: float | None = None,
              verification: VerificationSettings | None = None,
              model: PlanarQuadrotor | None = None) -> dict:
    """Synthesize a CCM, verify it and write it to ``out_path``; return the report.

    There is no default path: the shipped metric (``DEFAULT_METRIC_PATH``) is replaced only
    when a developer asks for it (``decm-mj synth-ccm --to-package``).

    method: ``"sos"`` (certified, trig features only) or ``"grid"`` (gridded LMIs);
    rate: lambda (1/s); features: ``"trig"`` or ``"poly"``; degree: total feature degree
    (default :data:`DEFAULT_DEGREE`); w_lower: fixed lower bound of W; margin: the program
    imposes -C >= margin I (1/s), the room for the solver's errors; max_margin: SOS only, the
    largest margin (1/s) a stage is re-solved with when its certificate fails (default
    1e-4, or margin if larger; see :mod:`decm_mj.ccm.sos`); tolerance: Clarabel tolerance
    (default 1e-9 for SOS, 1e-8 for grid); max_condition_number: cap on w_upper / w_lower;
    grid, rate_margin: grid size and design rate excess of the gridded method (ignored by
    SOS); smooth_condition_number: SOS only, a second stage that flattens the metric within
    this condition number (see :class:`~decm_mj.ccm.sos.SosSettings`); verification:
    resolution of the independent check (default 201 x 201 vertex grid plus 10^5 random
    states).

    The report (JSON-serializable, also stored in the artifact's ``meta``) holds the
    settings, synthesis times (s), problem size, the SOS certificate check (for SOS) and
    the verification report. Raises ValueError for bad arguments,
    SynthesisInfeasibleError (a ValueError) when no metric of the family meets the request
    and SynthesisError when the solve, the certificate or the verification fails.
    """
    path = _check_out_path(out_path)
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if features not in FEATURE_KINDS:
        raise ValueError(f"unknown features {features!r}; valid: {sorted(FEATURE_KINDS)}")
    if method == "sos" and features != "trig":
        raise ValueError(
            f"method 'sos' needs features 'trig' (got {features!r}): the condition is a "
            "polynomial in (sin phi, cos phi, v_x) only for trig features; use method 'grid'")
    degree = DEFAULT_DEGREE[features] if degree is None else degree
    feature_exponents(features, degree)  # validates degree
    if not (isinstance(grid, (tuple, list)) and len(grid) == 2):
        raise ValueError(f"grid must be a pair (n_phi, n_vx), got {grid!r}")
    verification = verification or VerificationSettings()
    model = model or PlanarQuadrotor()
    if method == "sos":
        settings = SosSettings(rate=rate, degree=degree, w_lower=w_lower, margin=margin,
                               max_margin=_default_max_margin(margin) if max_margin is None
                               else max_margin,
                               tolerance=1e-9 if tolerance is None else tolerance,
                               max_condition_number=max_condition_number,
                               smooth_condition_number=smooth_condition_number)
    else:
        for name, value in (("smooth_condition_number", smooth_condition_number),
                            ("max_margin", max_margin)):
            if value is not None:
                raise ValueError(f"{name} is an option of method 'sos' only")
        settings = GridSettings(rate=rate, rate_margin=rate_margin, features=features,
                                degree=degree, w_lower=w_lower, n_phi=grid[0], n_vx=grid[1],
                                margin=margin,
                                tolerance=1e-8 if tolerance is None else tolerance,
                                max_condition_number=max_condition_number)

    t0 = time.perf_counter()
    if method == "sos":
        result = synthesize_sos(settings, model)
        synthesis = {"setup_time_s": result.setup_time_s, "solve_time_s": result.solve_time_s,
                     "wall_time_s": result.wall_time_s, "problem_size": result.problem_size,
                     "certificate": _certificate_summary(result.certificate, margin)}
    else:
        result = synthesize_grid(settings, model)
        synthesis = {"setup_time_s": result.setup_time_s, "solve_time_s": result.solve_time_s,
                     "wall_time_s": result.wall_time_s, "problem_size": result.problem_size,
                     "rate_margin": rate_margin, "grid": list(grid)}
    t_verify = time.perf_counter()
    report = verify_metric(result.metric, settings=verification, model=model)
    verification_dict = {**report.to_dict(), "time_s": time.perf_counter() - t_verify,
                         "n_phi": verification.n_phi, "n_vx": verification.n_vx,
                         "seed": verification.seed}
    if not report.ok:
        raise SynthesisError(
            f"{method} metric (rate {rate:g}) failed verification: largest eigenvalue of C "
            f"{report.max_eig_C_relative:.3e} ||W|| (tolerance {report.tolerance:g}) at "
            f"{report.worst_state}, certified rate {report.certified_rate:.5f}, "
            f"W positive definite: {report.w_positive_definite}; nothing written",
            # the gridded LMIs leave gaps between grid points (the certified SOS does not)
            remedies=(("raise", "rate_margin"), ("refine", "grid")) if method == "grid" else ())
    summary = _summary(result.metric, method, synthesis, verification_dict)
    summary["total_time_s"] = time.perf_counter() - t0
    summary["created_by"] = "decm-mj synth-ccm"
    metric = Metric(result.metric.feature_kind, result.metric.exponents, result.metric.coeffs,
                    result.metric.rate, result.metric.w_lower, result.metric.w_upper,
                    {**result.metric.meta,
                     **{k: v for k, v in summary.items()
                        if k not in ("rate", "w_lower", "w_upper")}})
    metric.save(path)
    return {"path": str(path), **summary}
