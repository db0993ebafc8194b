"""Record selection and verdict helpers shared by the claims and the report.

Common definitions: a run *tracks* (:func:`tracks`) when its status is "ok", it did not
collide and its final position error is below :data:`TRACKING_FINAL_ERROR_M`. Run A is
*more robust* than run B (:func:`more_robust`) when A ran to the end and B failed, or both
ran to the end and A's mean Riemann energy after the transient (t - t0 >= TRANSIENT_S) is
lower; two failed runs are a tie. :func:`robustness_key` ranks runs: completed runs by mean
energy, then failed runs, later failures first. A failed run's class and diagnosis
(:func:`failure_class`, :func:`diagnosis`) come from the record's structured fields
(status, collided, failure_time_s and the failure-set exit of
:func:`decm_mj.experiments.records.failure_exit`), never from its reason text.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from decm_mj.experiments.flight import RunSettings
from decm_mj.experiments.records import FLOWN, TRANSIENT_S, RunRecord
from decm_mj.params import NAVIGATION_TASKS

#: Names of the navigation tasks (tasks 1-3), in order.
TASK_NAMES = tuple(t.name for t in NAVIGATION_TASKS)
#: Final position error below which a run counts as tracking (m).
TRACKING_FINAL_ERROR_M = 0.05
#: A run that leaves the failure set within this time (s) fails in the initial transient.
INITIAL_TRANSIENT_S = 0.5

VERDICTS = ("reproduced", "partly reproduced", "not reproduced", "not checked", "error")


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


def verdict_of(passed: Sequence[bool]) -> str:
    if not passed:
        return "not checked"
    if all(passed):
        return "reproduced"
    if any(passed):
        return "partly reproduced"
    return "not reproduced"


def has_collided(r: RunRecord) -> bool:
    return bool(r.value("collided", False))


def _first_line(r: RunRecord) -> str:
    return (r.reason or "").splitlines()[0] if r.reason else ""


def failure_exit(r: RunRecord) -> tuple[str, float, float] | None:
    """(state name, value, crossed bound) of a run that left the failure set, from the
    structured fields ``failure_state`` / ``failure_value`` / ``failure_bound``
    (:func:`decm_mj.experiments.records.failure_exit`); None when the run did not leave it
    (it completed, or ended for another reason)."""
    name, value, bound = (r.value(k) for k in ("failure_state", "failure_value",
                                               "failure_bound"))
    if name is None or value is None or bound is None:
        return None
    return str(name), float(value), float(bound)


def short_reason(r: RunRecord) -> str:
    """The failure reason in a few words (e.g. "phidot -2.1 beyond +-2.0944"); the first
    line of the run's reason when it did not leave the failure set."""
    exit_ = failure_exit(r)
    if exit_ is not None:
        name, value, bound = exit_
        return f"{name} {value:.6g} beyond +-{abs(bound):.6g}"
    return _first_line(r)


#: Classes of :func:`failure_class`, in report order.
FAILURE_CLASSES = ("initial transient", "collision", "in flight", "exception")


def _in_initial_transient(t: float | None) -> bool:
    return t is not None and t < INITIAL_TRANSIENT_S


def failure_class(r: RunRecord) -> str | None:
    """None for a run that did not fail; else "collision" (it hit an obstacle), "initial
    transient" (left the failure set within INITIAL_TRANSIENT_S without a collision), "in
    flight" (left it later) or "exception" (it ended for another reason: the controller or
    plant raised, a non-finite state or input, the geodesic did not converge)."""
    if r.status != "failed":
        return None
    if has_collided(r):
        return "collision"
    if failure_exit(r) is None:
        return "exception"
    return "initial transient" if _in_initial_transient(r.value("failure_time_s")) \
        else "in flight"


def diagnosis(r: RunRecord) -> str:
    """Why a failed run ended, in one sentence computed from its record ("" if it did not
    fail): a collision whose contact pushed the state out of the failure set, the failure
    set reached during the saturated initial transient, or the run's own reason."""
    if r.status != "failed":
        return ""
    t = r.value("failure_time_s")
    exit_ = failure_exit(r)
    if exit_ is None or exit_[2] == 0.0:
        return _first_line(r)
    name, value, bound = exit_
    excess = abs(value) / abs(bound) - 1.0
    if has_collided(r):
        return (f"hit an obstacle (min clearance {fmt(r.value('min_clearance_m'), 'mm')}); "
                f"the contact pushed {name} {100 * excess:.1f} % past its bound at "
                f"{fmt(t, 's')}")
    sat, n = r.value("saturated_samples"), r.value("control_samples")
    where = "in the initial transient" if _in_initial_transient(t) else "in flight"
    return (f"{name} exceeded its failure bound by {100 * excess:.1f} % {where} at "
            f"{fmt(t, 's')} (saturated {sat} of {n} control samples), without a collision")


def status_text(r: RunRecord) -> str:
    """"ok", "failed at T s (reason)", "skipped" or "error"."""
    if r.status == "failed":
        t = r.value("failure_time_s")
        why = short_reason(r)
        return (f"failed at {fmt(t, 's')}" if t is not None else "failed") + \
            (f" ({why})" if why else "")
    return r.status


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
    t = r.value("failure_time_s")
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
    "FAILURE_CLASSES", "INITIAL_TRANSIENT_S", "TASK_NAMES", "TRACKING_FINAL_ERROR_M",
    "VERDICTS", "MissingRuns", "available_runs", "case_label", "coverage_note", "diagnosis",
    "failure_class", "failure_exit", "first_flown", "fmt", "has_collided", "kf_text", "kf_value",
    "more_robust", "mujoco_case", "need", "optional", "require_runs", "robustness_key",
    "robustness_text", "select", "short_reason", "spearman", "status_text", "tracks",
    "verdict_of",
]
