"""The evidence helpers the studies' claims, figures and tables share: selecting records,
the common definitions, the texts of a run.

Common definitions: a run *tracks* (:func:`tracks`) when its status is "ok", it did not
collide and its final position error is below :data:`TRACKING_FINAL_ERROR_M`. Run A is
*more robust* than run B (:func:`more_robust`) when A ran to the end and B failed, or both
ran to the end and A's mean Riemann energy after the transient (t - t0 >= TRANSIENT_S) is
lower; two failed runs are a tie. :func:`robustness_key` ranks runs: completed runs by mean
energy, then failed runs, later failures first. A failed run's class and diagnosis
(:func:`failure_class`, :func:`diagnosis`) come from the record's structured fields (the
summary's status, end_time_s and crash), never from its reason text.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from decm_mj.experiments.paper.records import FLOWN, TRANSIENT_S, RunRecord
from decm_mj.experiments.settings import RunSettings
from decm_mj.params import NAVIGATION_TASKS
from decm_mj.simulation.verdicts import CRASHED, ERROR, FAILURE_STATUSES

#: Names of the navigation tasks (tasks 1-3), in order.
TASK_NAMES = tuple(t.name for t in NAVIGATION_TASKS)
#: Final position error below which a run counts as tracking (m).
TRACKING_FINAL_ERROR_M = 0.05

class MissingRuns(LookupError):
    """The runs a claim needs are absent or skipped (the message says which and why)."""


# ------------------------------------------------------------------ selection helpers
def select(records: Iterable[RunRecord], group: str | None = None, *,
           include_skipped: bool = False, **settings) -> list[RunRecord]:
    """The records of ``group`` (if given) whose settings match every keyword (e.g.
    ``task="task1", controller="rccm"``); skipped ones only with include_skipped."""
    out = []
    for r in records:
        if group is not None and group not in r.groups:
            continue
        if not include_skipped and r.status == "skipped":
            continue
        if all(r.settings.get(k) == v for k, v in settings.items()):
            out.append(r)
    return out


def need(records: Sequence[RunRecord], group: str | None = None, **settings) -> RunRecord:
    """Exactly one usable record matching; MissingRuns naming the case (and why) otherwise."""
    found = select(records, group, include_skipped=True, **settings)
    label = case_label(settings)
    usable = [r for r in found if r.status in FLOWN]
    if not usable:
        why = "; ".join(sorted({(r.reason or r.status).splitlines()[0] for r in found})) \
            or "not in this suite"
        raise MissingRuns(f"{label} ({why})")
    if len(usable) > 1:
        raise ValueError(f"{len(usable)} runs match {group} [{label}]; expected one")
    return usable[0]


#: Settings shown in case labels (the rest are the defaults of the study's selection).
_LABEL_KEYS = ("task", "controller", "learning", "delay_ms", "filter_kf")


def case_label(settings: dict) -> str:
    """A short name of a case, e.g. ``task1/rccm/good/10 ms``."""
    parts = []
    for k in _LABEL_KEYS:
        if k not in settings:
            continue
        v = settings[k]
        if k == "delay_ms":
            if v:
                parts.append(f"{v:g} ms")
        elif k == "filter_kf":
            if v is not None:
                parts.append(f"k_f {v:g}")
        else:
            parts.append(str(v))
    return "/".join(parts) or "run"


def first_flown(records, group=None, **settings) -> RunRecord | None:
    """The first record of ``group`` matching ``settings`` that flew (ok or failed)."""
    found = [r for r in select(records, group, **settings) if r.status in FLOWN]
    return found[0] if found else None


def optional(records, group=None, **settings) -> RunRecord | None:
    try:
        return need(records, group, **settings)
    except MissingRuns:
        return None


def fmt(value, unit: str = "", digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool):
        return str(value)
    v = float(value)
    if unit == "mm":
        return f"{v * 1e3:.1f} mm"
    if abs(v) >= 1e4 or (0 < abs(v) < 1e-3):
        return f"{v:.{digits}g}{(' ' + unit) if unit else ''}"
    return f"{v:.{digits}g}{(' ' + unit) if unit else ''}"


def has_collided(r: RunRecord) -> bool:
    return bool(r.value("collided", False))


def _first_line(r: RunRecord) -> str:
    return (r.reason or "").splitlines()[0] if r.reason else ""


def flight_status(r: RunRecord) -> str | None:
    """The flight's own status (ok, crashed, flipped, diverged, controller_failed, error,
    interrupted; docs/run-contract.md), None for a run without a summary."""
    return r.summary.get("status") if r.summary is not None else None


def end_time(r: RunRecord) -> float | None:
    """Simulation time (s) at which a failed run ended (None if it did not fail)."""
    return r.value("end_time_s") if r.status == "failed" else None


def short_reason(r: RunRecord) -> str:
    """The verdict in a few words from the structured fields (e.g. "crashed into
    obstacle2 at 1.8 m/s"); the first line of the run's reason for the other verdicts."""
    crash = r.value("crash")
    if flight_status(r) == CRASHED and isinstance(crash, dict):
        return f"into {crash.get('obstacle')} at {fmt(crash.get('impact_speed_m_s'), 'm/s')}"
    return _first_line(r)


#: Classes of :func:`failure_class`, in report order: the verdicts other than ok.
FAILURE_CLASSES = FAILURE_STATUSES


def failure_class(r: RunRecord) -> str | None:
    """None for a run that did not fail; else its verdict (one of FAILURE_CLASSES)."""
    if r.status != "failed":
        return None
    v = flight_status(r)
    return v if v in FAILURE_CLASSES else ERROR


def diagnosis(r: RunRecord) -> str:
    """Why a failed run ended, in one sentence computed from its record ("" if it did not
    fail): the crash (obstacle, time, impact speed) or the run's own reason."""
    if r.status != "failed":
        return ""
    crash = r.value("crash")
    if flight_status(r) == CRASHED and isinstance(crash, dict):
        sat, n = r.value("saturated_samples"), r.value("control_samples")
        return (f"crashed into {crash.get('obstacle')} at {fmt(crash.get('time_s'), 's')} at "
                f"{fmt(crash.get('impact_speed_m_s'), 'm/s')} (saturated {sat} of {n} "
                "control samples)")
    return _first_line(r)


def status_text(r: RunRecord) -> str:
    """"ok", "<verdict> at T s (details)", "skipped" or "error"."""
    if r.status == "failed":
        t = end_time(r)
        why = short_reason(r)
        v = failure_class(r)
        if v == CRASHED:
            return f"crashed at {fmt(t, 's')} ({why})"
        return (f"{v} at {fmt(t, 's')}" if t is not None else str(v)) + \
            (f" ({why})" if why else "")
    return r.status


def certificate_held(r: RunRecord) -> bool | None:
    """Whether Theorem 1's promise held on this flight (the summary's certificate block,
    docs/run-contract.md); None without the block."""
    block = r.value("certificate")
    if not isinstance(block, dict) or block.get("held") is None:
        return None
    return bool(block["held"])


def tracks(r: RunRecord) -> bool:
    """Status ok, no collision, final position error < TRACKING_FINAL_ERROR_M."""
    err = r.value("final_position_error_m")
    return (r.status == "ok" and not has_collided(r) and err is not None
            and err < TRACKING_FINAL_ERROR_M)


def robustness_key(r: RunRecord) -> tuple[int, float]:
    """Smaller is more robust: (0, mean energy after the transient) for a completed run,
    (1, -failure time) for a failed one."""
    if r.status == "ok":
        e = r.value("energy_after_transient_mean")
        return (0, float(e) if e is not None else math.inf)
    t = end_time(r)
    return (1, -float(t) if t is not None else 0.0)


def more_robust(a: RunRecord, b: RunRecord) -> bool:
    """True if run a is strictly more robust than run b: a ran to the end and b failed, or
    both ran to the end and a's mean energy after the transient is lower. Two failed runs
    are a tie (neither supports a robustness claim), whatever their failure times."""
    if a.status != "ok":
        return False
    return robustness_key(a) < robustness_key(b)


def robustness_text(r: RunRecord) -> str:
    if r.status == "ok":
        return (f"mean E after {TRANSIENT_S:g} s {fmt(r.value('energy_after_transient_mean'))}, "
                f"peak {fmt(r.value('energy_after_transient_peak'))}")
    return status_text(r)


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman rank correlation (average ranks for ties); nan if a side is constant."""
    from scipy.stats import rankdata

    rx, ry = rankdata(np.asarray(x, float)), rankdata(np.asarray(y, float))
    if np.ptp(rx) == 0 or np.ptp(ry) == 0:
        return math.nan
    return float(np.corrcoef(rx, ry)[0, 1])


def available_runs(records, group, names: Iterable[dict]) -> tuple[list[RunRecord], list[str]]:
    """The usable records for each settings dict, and the reasons of the missing ones."""
    found, missing = [], []
    for kw in names:
        try:
            found.append(need(records, group, **kw))
        except MissingRuns as exc:
            missing.append(str(exc))
    return found, missing


def coverage_note(missing: list[str]) -> str:
    """A note listing the cases that could not be checked, grouped by reason."""
    if not missing:
        return ""
    missing = list(dict.fromkeys(missing))
    by_reason: dict[str, list[str]] = {}
    for m in missing:
        case, _, why = m.partition(" (")
        why = why[:-1] if why.endswith(")") else why
        by_reason.setdefault(why or "missing", []).append(case)
    notes = "; ".join(f"{', '.join(cases)}: {why}" for why, cases in by_reason.items())
    return f" Not checked ({len(missing)} cases): {notes}."


def require_runs(found: list, missing: list[str]) -> None:
    if not found:
        raise MissingRuns("; ".join(dict.fromkeys(missing)) or "no runs")


#: The settings every baseline case shares (the RunSettings defaults): MuJoCo, body
#: margin, no delay, no start noise, the default control period.
_CASE_DEFAULTS = {k: v for k, v in RunSettings().to_dict().items()
                  if k in ("backend", "margin", "delay_ms", "start_noise", "control_dt")}


def mujoco_case(**kw) -> dict:
    """Settings selecting a default MuJoCo run with the given task, controller, learning."""
    return {**_CASE_DEFAULTS, **kw}


def kf_value(r: RunRecord) -> float:
    """The run's filter bandwidth k_f (rad/s; infinity without a filter)."""
    kf = r.settings.get("filter_kf")
    return math.inf if kf is None else float(kf)


def kf_text(kf: float | None) -> str:
    """"no filter" or "k_f = 30"."""
    return "no filter" if kf is None else f"k_f = {kf:g}"


__all__ = [
    "FAILURE_CLASSES",
    "TASK_NAMES",
    "TRACKING_FINAL_ERROR_M",
    "MissingRuns",
    "available_runs",
    "case_label",
    "certificate_held",
    "coverage_note",
    "diagnosis",
    "end_time",
    "failure_class",
    "first_flown",
    "flight_status",
    "fmt",
    "has_collided",
    "kf_text",
    "kf_value",
    "more_robust",
    "mujoco_case",
    "need",
    "optional",
    "require_runs",
    "robustness_key",
    "robustness_text",
    "select",
    "short_reason",
    "spearman",
    "status_text",
    "tracks",
]
