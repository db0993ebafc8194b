"""Contraction core: the CCM condition, its synthesis (certified SOS, gridded LMIs), the
independent verification and the ``synth-ccm`` command.

Only the synthesis modules import cvxpy, and only when a synthesis runs.
"""

from .command import synth_ccm
from .condition import (
    B_PERP,
    VERTICES,
    condition_matrix,
    condition_of_metric,
    metric_time_derivative,
    vertex_states,
)
from .problem import SynthesisError, SynthesisInfeasibleError, feature_exponents
from .sos import SosSettings, synthesize_sos
from .synthesis import GridSettings, synthesize_grid
from .verify import VerificationReport, VerificationSettings, verify_metric

__all__ = [
    "B_PERP", "VERTICES", "GridSettings", "SosSettings", "SynthesisError",
    "SynthesisInfeasibleError", "VerificationReport", "VerificationSettings",
    "condition_matrix", "condition_of_metric", "feature_exponents", "metric_time_derivative",
    "synth_ccm", "synthesize_grid", "synthesize_sos", "verify_metric", "vertex_states",
]
