"""Contraction core: the metric W(x), the CCM condition, its synthesis (certified SOS,
gridded LMIs), the independent verification and :func:`synth_ccm` (synthesize, verify, store).

Only the synthesis modules import cvxpy, and only when a synthesis runs.
"""

from decm_mj.ccm.build import synth_ccm
from decm_mj.ccm.condition import (
    B_PERP,
    VERTICES,
    condition_matrix,
    condition_of_metric,
    metric_time_derivative,
    vertex_states,
)
from decm_mj.ccm.problem import SynthesisError, SynthesisInfeasibleError, feature_exponents
from decm_mj.ccm.sos import SosSettings, synthesize_sos
from decm_mj.ccm.synthesis import GridSettings, synthesize_grid
from decm_mj.ccm.verify import VerificationReport, VerificationSettings, verify_metric

__all__ = [
    "B_PERP", "VERTICES", "GridSettings", "SosSettings", "SynthesisError",
    "SynthesisInfeasibleError", "VerificationReport", "VerificationSettings",
    "condition_matrix", "condition_of_metric", "feature_exponents", "metric_time_derivative",
    "synth_ccm", "synthesize_grid", "synthesize_sos", "verify_metric", "vertex_states",
]
