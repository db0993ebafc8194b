"""Contraction core: the metric W(x), the CCM condition, its synthesis (certified SOS,
gridded LMIs), the independent verification and :func:`synth_ccm` (synthesize, verify, store).

Only the synthesis modules import cvxpy, and only when a synthesis runs.
"""

from __future__ import annotations

import importlib

#: {name: the submodule that defines it}; imported on first use, so that importing a light
#: submodule (:mod:`decm_mj.ccm.names`) loads neither numba nor scipy.
_NAMES = {
    "synth_ccm": "build",
    "B_PERP": "condition", "VERTICES": "condition", "condition_matrix": "condition",
    "condition_of_metric": "condition", "metric_time_derivative": "condition",
    "vertex_states": "condition",
    "SynthesisError": "problem", "SynthesisInfeasibleError": "problem",
    "feature_exponents": "problem",
    "SosSettings": "sos", "synthesize_sos": "sos",
    "GridSettings": "synthesis", "synthesize_grid": "synthesis",
    "VerificationReport": "verify", "VerificationSettings": "verify", "verify_metric": "verify",
}


def __getattr__(name: str):
    if name in _NAMES:
        return getattr(importlib.import_module(f"decm_mj.ccm.{_NAMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "B_PERP", "VERTICES", "GridSettings", "SosSettings", "SynthesisError",
    "SynthesisInfeasibleError", "VerificationReport", "VerificationSettings",
    "condition_matrix", "condition_of_metric", "feature_exponents", "metric_time_derivative",
    "synth_ccm", "synthesize_grid", "synthesize_sos", "verify_metric", "vertex_states",
]
