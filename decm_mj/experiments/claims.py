"""The paper's qualitative claims (section V and the appendix), checked from run records.

Each claim belongs to its study (:mod:`decm_mj.experiments.suite`, the ``studies_*``
modules), where its text, source, criterion, thresholds and check are one
:class:`~decm_mj.experiments.study.Claim` definition; :data:`CLAIMS` is every claim of the
suite's registry, P* (the paper's) then T* (this testbed's own rules and acceptance
criteria). An outcome is computed from :class:`~decm_mj.experiments.records.RunRecord`
objects (summaries plus derived metrics), never hand-written; the outcomes are those of
:mod:`decm_mj.experiments.study` (reproduced, partly reproduced, not reproduced, undecided
when some cases did not fly, not checked, error).

The common definitions (a run *tracks*, run A is *more robust* than run B, the robustness
ranking of trends) are those of :mod:`decm_mj.experiments.claim_helpers`.
"""

from __future__ import annotations

from collections.abc import Sequence

from decm_mj.experiments import study
from decm_mj.experiments.claim_helpers import (
    FAILURE_CLASSES,
    MissingRuns,
    diagnosis,
    failure_class,
    more_robust,
    need,
    robustness_key,
    select,
    spearman,
    tracks,
)
from decm_mj.experiments.records import RunRecord
from decm_mj.experiments.study import OUTCOMES, Claim, ClaimResult, Evidence, outcome_of
from decm_mj.experiments.suite import STUDIES

#: Every claim of the suite, P1..P16 then T1..T7.
CLAIMS: tuple[Claim, ...] = STUDIES.claims()


def check_claims(records: Sequence[RunRecord], claims: Sequence[Claim] = CLAIMS
                 ) -> list[ClaimResult]:
    """Every claim's outcome computed from ``records`` (see the module docstring)."""
    return study.check_claims(records, claims)


__all__ = [
    "CLAIMS", "FAILURE_CLASSES", "OUTCOMES", "Claim", "ClaimResult", "Evidence",
    "MissingRuns", "check_claims", "diagnosis", "failure_class", "more_robust", "need",
    "outcome_of", "robustness_key", "select", "spearman", "tracks",
]
