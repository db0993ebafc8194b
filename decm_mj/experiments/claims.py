"""The paper's qualitative claims (section V and the appendix), checked from run records.

Every claim (:data:`CLAIMS`) has a stated, numerical criterion and a function computing its
verdict from :class:`~decm_mj.experiments.records.RunRecord` objects (summaries plus
derived metrics; the functions are :mod:`decm_mj.experiments.claim_checks`); verdicts are
never hand-written. Verdicts:

* ``reproduced`` / ``not reproduced``: the criterion holds / fails on every case checked;
* ``partly reproduced``: it holds on some cases and fails on others;
* ``not checked``: the runs it needs are absent or were skipped (the reason is given);
* ``error``: computing the verdict raised (a bug; ``decm-mj paper`` exits non-zero).

The common definitions (a run *tracks*, run A is *more robust* than run B, the robustness
ranking of trends) are those of :mod:`decm_mj.experiments.claim_helpers`. Claims P* are the
paper's; T* are checks of this testbed's own rules and acceptance criteria.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from decm_mj.experiments.claim_checks import (
    BACKEND_AGREEMENT,
    CHECKS,
    ENERGY_DROP,
    HELD_CONTROL_DT,
    LITTLE_DIFFERENCE,
    NEAR_MISS_M,
    PAPER_EEB,
    STEADY_ERROR_M,
    STRONG_DEVIATION_FACTOR,
    STRONG_DEVIATION_M,
    TREND_CORRELATION,
)
from decm_mj.experiments.claim_helpers import (
    FAILURE_CLASSES,
    TRACKING_FINAL_ERROR_M,
    VERDICTS,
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
from decm_mj.experiments.records import TRANSIENT_S, RunRecord
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.simulation.certificate import DEFAULT_FLOOR_M, DEFAULT_TOLERANCE
from decm_mj.simulation.summary import ENERGY_FLOOR


@dataclass(frozen=True)
class ClaimResult:
    """A claim's verdict with the numbers behind it and the runs it used."""

    claim_id: str
    text: str
    source: str
    criterion: str
    verdict: str
    numbers: str
    runs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"unknown verdict {self.verdict!r}; valid: {VERDICTS}")

    def to_dict(self) -> dict:
        return {"claim_id": self.claim_id, "text": self.text, "source": self.source,
                "criterion": self.criterion, "verdict": self.verdict,
                "numbers": self.numbers, "runs": list(self.runs)}


@dataclass(frozen=True)
class Claim:
    """A claim and its check: ``check(records) -> (verdict, numbers, run names)``."""

    claim_id: str
    text: str
    source: str
    criterion: str
    check: Callable[[Sequence[RunRecord]], tuple[str, str, tuple[str, ...]]]


def _claim(claim_id: str, text: str, source: str, criterion: str) -> Claim:
    return Claim(claim_id, text, source, criterion, CHECKS[claim_id])


CLAIMS: tuple[Claim, ...] = (
    _claim("P1", "DE-CCM tracks the planned trajectories of tasks 1-3 under every learning "
          "case", "sec. V-B, fig:results-diff-learning (top)",
          f"each run: status ok, no collision, final position error < "
          f"{TRACKING_FINAL_ERROR_M * 1e3:g} mm"),
    _claim("P2", "CCM deviates strongly from the plan without learning (task 1)",
          "sec. V-B, fig:results-diff-learning (bottom)",
          f"CCM/none fails, collides, or its max position error after {TRANSIENT_S:g} s is >= "
          f"{STRONG_DEVIATION_FACTOR:g}x DE-CCM's and >= {STRONG_DEVIATION_M:g} m"),
    _claim("P3", "CCM occasionally collides with obstacles, except with good learning",
          "sec. V-B, fig:results-diff-learning (bottom)",
          "some CCM run among none/poor/moderate collides; CCM/good does not"),
    _claim("P4", "Ad-CCM tracks poorly under moderate learning (task 1)",
          "sec. V-B, fig:results-diff-learning (bottom)",
          "Ad-CCM/moderate deviates strongly (criterion of P2 against DE-CCM/moderate)"),
    _claim("P5", "RCCM performs similarly to DE-CCM without input delay (task 1)",
          "sec. V-B, fig:results-diff-learning (bottom)",
          "each RCCM run tracks (criterion of P1)"),
    _claim("P6", "The Riemann energy under DE-CCM decreases exponentially (task 1; none, "
          "poor, good)", "sec. V-B, fig:energy",
          f"status ok, E(end)/E(0) <= {ENERGY_DROP:g} and a positive least-squares decay "
          "rate of log E (the strict bound E(0)e^(-2 lambda t) is reported as the ratio)"),
    _claim("P7", "The estimated disturbances stay close to the true ones (task 1; none, good)",
          "sec. V-B, fig:disturbance",
          f"max |d_est - d_true| after the first sample period <= EEB = {PAPER_EEB} N"),
    _claim("P8", "Good learning avoids the high-disturbance area (smaller disturbance "
          "encountered, task 1)", "sec. V-B, fig:disturbance",
          "max and mean ||d_true|| along the flight are smaller with good learning"),
    _claim("P9", "Good learning reduces the cost J of the executed trajectory for all tasks",
          "sec. V-C, fig:cost_diff_learning", "J(good) < J(none) for tasks 1-3"),
    _claim("P10", "Poor or moderate learning increases the cost for some tasks",
          "sec. V-C, fig:cost_diff_learning",
          "J(poor) > J(none) or J(moderate) > J(none) for at least one task"),
    _claim("P11", "DE-CCM is more robust to input delay than RCCM (10 and 30 ms, each "
          "learning case, k_f = 30)", "sec. V-C, fig:delays",
          "in each pair DE-CCM runs to the end and RCCM fails, or both run to the end and "
          f"DE-CCM's mean energy after {TRANSIENT_S:g} s is lower (both failing: not shown)"),
    _claim("P12", "Learning improves the robustness of DE-CCM and RCCM against input delay",
          "sec. V-C, fig:delays",
          "good learning more robust than no learning (as in P11) for each delay and "
          "controller"),
    _claim("P13", "The low-pass filter's protection against a 10 ms delay decreases as k_f "
          "increases", "appendix, fig:filters",
          f"Spearman correlation of k_f (no filter = infinity) with the robustness rank > "
          f"{TREND_CORRELATION:g} (> 0: partly)"),
    _claim("P14", "With a 10 ms delay, k_f = 200 and no filter diverge (smaller k_f do not)",
          "appendix, fig:filters",
          "k_f = 200 and no filter end with status failed; every k_f <= 100 runs to the end"),
    _claim("P15", "Without input delay the filter bandwidth makes little difference",
          "appendix (text)",
          f"all runs track and the relative spread of J is < {LITTLE_DIFFERENCE:g}"),
    _claim("P16", "DE-CCM explores safely: the nine exploration flights end without collision",
          "sec. V-B, fig:safe_explore", "each flight: status ok, no collision"),
    _claim("T1", "Acceptance: DE-CCM without learning tracks tasks 1-3 from their offset "
          "starts", "the testbed's acceptance criteria",
          f"status ok, no collision, final error < {TRACKING_FINAL_ERROR_M * 1e3:g} mm, "
          f"position error after {TRANSIENT_S:g} s < {STEADY_ERROR_M * 1e3:g} mm"),
    _claim("T2", f"Holding the DE-CCM command for {HELD_CONTROL_DT * 1e3:g} ms degrades "
          "tracking", "the testbed's timing rule (the law runs at every physics step)",
          f"control_dt = {HELD_CONTROL_DT * 1e3:g} ms fails, collides, or has an energy ratio "
          f"> 10x that at {DEFAULT_TIME_STEPS.control_dt * 1e3:g} ms"),
    _claim("T3", "The ODE backend reproduces the MuJoCo tracking results",
          "the testbed's --backend ode (docs/run-contract.md)",
          "same verdict and collision flag; flights of the whole horizon: cost J within "
          f"{100 * BACKEND_AGREEMENT:g} %; crashes: the same obstacle"),
    _claim("T4", "DE-CCM is collision-free from perturbed starts (Monte Carlo)",
          "beyond the paper", "no DE-CCM Monte-Carlo run fails or collides, per task"),
    _claim("T5", "With the authors' 0.2 m margin a rotor arm passes within about 1 cm of an "
          "obstacle", "the testbed's --margin paper (docs/run-contract.md)",
          f"min clearance over tasks 1-3 < {NEAR_MISS_M * 1e3:g} mm"),
    _claim("T6", "Theorem 1's energy bound E(t) <= E(0) e^(-2 lambda t) holds along the DE-CCM "
          "tracking flights", "Theorem 1 (its conditions do not all hold in this testbed)",
          f"energy_bound_ratio_max <= 1 (relative floor {ENERGY_FLOOR:g}, saturated and "
          "non-converged samples excluded)"),
    _claim("T7", "Theorem 1's promise holds on the DE-CCM tracking flights (tasks 1-3, every "
          "learning case)", "Theorem 1 (the summary's certificate block, docs/run-contract.md)",
          "certificate held: on every span where the input is unsaturated, the RRE condition "
          "and the EEB hold and the geodesic converged, E(t) + E_f <= (1 + "
          f"{DEFAULT_TOLERANCE:g}) (min_s E(s) e^(-2 lambda (t - s)) + E_f), E_f the energy "
          f"of a {DEFAULT_FLOOR_M * 1e3:g} mm offset"),
)


def check_claims(records: Sequence[RunRecord], claims: Sequence[Claim] = CLAIMS
                 ) -> list[ClaimResult]:
    """Every claim's verdict computed from ``records`` (see the module docstring)."""
    out = []
    for c in claims:
        try:
            verdict, numbers, runs = c.check(records)
        except MissingRuns as exc:
            verdict, numbers, runs = "not checked", f"missing: {exc}", ()
        except Exception as exc:  # a bug in a check: reported, and paper exits non-zero
            verdict, numbers, runs = "error", f"{type(exc).__name__}: {exc}", ()
        out.append(ClaimResult(c.claim_id, c.text, c.source, c.criterion, verdict, numbers,
                               tuple(runs)))
    return out


__all__ = [
    "CLAIMS", "FAILURE_CLASSES", "VERDICTS", "Claim", "ClaimResult", "MissingRuns",
    "check_claims", "diagnosis", "failure_class",
    "more_robust", "need", "robustness_key", "select", "spearman", "tracks",
]
