"""The content of a flight's ``summary.json`` (docs/run-contract.md): each quantity once, the
settings its controller does not use as null.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from decm_mj.planning.consistent import ConsistentReference

if TYPE_CHECKING:
    from decm_mj.experiments.flight import RunResult

#: Version of the layout of summary.json (CHANGELOG.md lists the changes).
SUMMARY_SCHEMA_VERSION = 4
#: Keys of the simulation's summary that write_outputs states once elsewhere (provenance,
#: or the settings at the top of the file).
_STATED_ELSEWHERE = ("package_version", "git_commit", "controller", "backend", "sim_dt",
                     "control_dt", "log_dt", "estimator_dt", "delay_ms", "seed",
                     "start_noise_m")


def flight_summary(result: RunResult) -> dict:
    """The content of summary.json (docs/run-contract.md): each quantity once, null where it
    does not apply (a setting or monitor its controller's declaration does not use),
    ``schema_version`` first."""
    s = result.settings
    spec = result.flight.controller
    sim = {k: v for k, v in result.rollout.summary.items() if k not in _STATED_ELSEWHERE}
    stated = {"assumed_delay_ms": s.assumed_delay_in_effect_ms(), **spec.setting_values(s)}

    def setting(name: str):
        if not spec.applies(name):
            return None
        return stated[name] if name in stated else getattr(s, name)

    summary = {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "task": s.task, "controller": s.controller,
        "law": setting("law"), "robust_term": setting("robust_term"),
        "learning": s.learning, "metric": setting("metric"),
        "delay_ms": s.delay_ms, "filter_kf": setting("filter_kf"),
        "eeb": setting("eeb"), "seed": s.seed, "start_noise_m": s.start_noise,
        "sim_dt": s.sim_dt, "control_dt": s.control_dt,
        "estimator_dt": setting("estimator_dt"),
        "log_dt": s.log_dt, "margin": s.margin, "state_margin": s.state_margin,
        "disturbance_name": s.disturbance, "disturbance_options": dict(s.disturbance_options),
        "disturbance_sign": s.disturbance_sign if s.disturbance == "paper" else None,
        "disturbance_scale": s.disturbance_scale,
        "controller_options": dict(s.controller_options),
        # the supervisor's block (its switches) replaces this one when it flew
        "supervisor": {"mode": s.supervisor},
        "backend": s.backend,
        "adaptation_gain": setting("adaptation_gain"),
        "predictor": setting("predictor"), "assumed_delay_ms": setting("assumed_delay_ms"),
        "assumed_motor_tau_s": (setting("assumed_motor_tau") if s.predictor != "none"
                                else None),
        "actuation": s.actuation,
        "plan_cost_J": result.plan.cost_J,
        "arrival_time_s": result.plan.arrival_time_s,
        "plan_margin_m": result.plan.margin_m,
        "reference": s.reference,
        "consistent_reference": consistent_reference_summary(result.reference),
        **sim,
        "provenance": result.provenance,
    }
    if not spec.uses_eeb:
        summary["eeb_violations"] = None
    if not spec.uses_metric:
        for key in ("rre_violations", "geodesic_failures"):
            summary[key] = None
    return summary


#: The measurements of a consistent reference that summary.json states (docs/run-contract.md).
CONSISTENT_REFERENCE_FIELDS = (
    "method", "position_shift_max_m", "input_shift_max_N", "input_clipped_intervals",
    "input_excess_max_N", "extension_s", "unmatched_defect_max", "defect_max")


def consistent_reference_summary(reference) -> dict | None:
    """The summary's ``consistent_reference`` block: what re-integrating the plan changed
    and how consistent the result is (None for the plan's own reference)."""
    if not isinstance(reference, ConsistentReference):
        return None
    return {name: reference.info.get(name) for name in CONSISTENT_REFERENCE_FIELDS}


__all__ = ["CONSISTENT_REFERENCE_FIELDS", "SUMMARY_SCHEMA_VERSION", "consistent_reference_summary",
           "flight_summary"]
