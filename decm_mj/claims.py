"""The paper's qualitative claims (section V and the appendix), checked from run records.

Every claim has a stated, numerical criterion and a function computing its verdict from
:class:`~decm_mj.experiments.RunRecord` objects (summaries plus derived metrics); verdicts
are never hand-written. Verdicts:

* ``reproduced`` / ``not reproduced``: the criterion holds / fails on every case checked;
* ``partly reproduced``: it holds on some cases and fails on others;
* ``not checked``: the runs it needs are absent or were skipped (the reason is given);
* ``error``: computing the verdict raised (a bug; ``decm-mj paper`` exits non-zero).

Common definitions (module constants): a run *tracks* when its status is "ok", it did not
collide and its final position error is below :data:`TRACKING_FINAL_ERROR_M`. Run A is
*more robust* than run B (:func:`more_robust`) when A ran to the end and B failed, or both
ran to the end and A's mean Riemann energy after the transient (t - t0 >= 3 s) is lower;
two failed runs are a tie. Trends (P13) rank runs by :func:`robustness_key`: completed runs
by mean energy, then failed runs, later failures first. Claims P* are the paper's; T* are
checks of this testbed's own design notes and acceptance criteria (DESIGN.md, issue 5).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .experiments import TRANSIENT_S, RunRecord

#: Final position error below which a run counts as tracking (m).
TRACKING_FINAL_ERROR_M = 0.05
#: Issue 5's acceptance: position error after the first 3 s below this (m).
STEADY_ERROR_M = 0.1
#: "Deviates strongly": max position error after the transient (3 s) at least this factor
#: above DE-CCM's
#: under the same learning case, and at least STRONG_DEVIATION_M (m).
STRONG_DEVIATION_FACTOR = 3.0
STRONG_DEVIATION_M = 0.3
#: Exponential decrease: E(t_end) / E(0) at most this and a positive fitted decay rate.
ENERGY_DROP = 1e-2
#: The paper's empirical estimation error bound (N).
PAPER_EEB = 0.1
#: "Little difference": relative spread (max - min) / min of cost J below this.
LITTLE_DIFFERENCE = 0.02
#: Spearman rank correlation above which a trend counts as reproduced.
TREND_CORRELATION = 0.7
#: ODE and MuJoCo agree when their cost J differs by less than this (relative).
BACKEND_AGREEMENT = 0.01
#: "Within about 1 cm" (DESIGN.md, --margin paper): minimum clearance below this (m).
NEAR_MISS_M = 0.03

VERDICTS = ("reproduced", "partly reproduced", "not reproduced", "not checked", "error")


class MissingRuns(LookupError):
    """The runs a claim needs are absent or skipped (the message says which and why)."""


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
    usable = [r for r in found if r.status in ("ok", "failed")]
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


def optional(records, group=None, **settings) -> RunRecord | None:
    try:
        return need(records, group, **settings)
    except MissingRuns:
        return None


def _fmt(value, unit: str = "", digits: int = 3) -> str:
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


def _verdict(passed: Sequence[bool]) -> str:
    if not passed:
        return "not checked"
    if all(passed):
        return "reproduced"
    if any(passed):
        return "partly reproduced"
    return "not reproduced"


def _collided(r: RunRecord) -> bool:
    return bool(r.value("collided", False))


def short_reason(r: RunRecord) -> str:
    """The failure reason in a few words (e.g. "phidot -2.1 beyond 2.09")."""
    reason = (r.reason or "").splitlines()[0] if r.reason else ""
    prefix = "state left the enlarged set X: "
    if reason.startswith(prefix):
        name, _, rest = reason[len(prefix):].partition(" = ")
        value, _, bounds = rest.partition(" outside ")
        hi = bounds.strip("[]").split(",")[-1].strip()
        return f"{name} {value} beyond +-{hi}"
    return reason


#: Classes of :func:`failure_class`, in report order.
FAILURE_CLASSES = ("initial transient", "collision", "in flight", "exception")


def failure_class(r: RunRecord) -> str | None:
    """None for a run that did not fail; else "collision" (it hit an obstacle), "initial
    transient" (left the failure set within 0.5 s without a collision), "in flight" (left it
    later) or "exception" (the controller or plant raised)."""
    if r.status != "failed":
        return None
    reason = (r.reason or "").splitlines()[0] if r.reason else ""
    if _collided(r):
        return "collision"
    if not reason.startswith("state left the enlarged set X: "):
        return "exception"
    t = r.value("failure_time_s")
    return "initial transient" if t is not None and t < 0.5 else "in flight"


def diagnosis(r: RunRecord) -> str:
    """Why a failed run ended, in one sentence computed from its summary ("" if it did not
    fail): a collision whose contact pushed the state out of the failure set, the failure
    set reached during the saturated initial transient, or the run's own reason."""
    if r.status != "failed":
        return ""
    t = r.value("failure_time_s")
    reason = (r.reason or "").splitlines()[0] if r.reason else ""
    prefix = "state left the enlarged set X: "
    if not reason.startswith(prefix):
        return reason
    name, _, rest = reason[len(prefix):].partition(" = ")
    value, _, bounds = rest.partition(" outside ")
    try:
        excess = abs(float(value)) / float(bounds.strip("[]").split(",")[-1]) - 1.0
    except ValueError:
        return reason
    if _collided(r):
        return (f"hit an obstacle (min clearance {_fmt(r.value('min_clearance_m'), 'mm')}); "
                f"the contact pushed {name} {100 * excess:.1f} % past its bound at "
                f"{_fmt(t, 's')}")
    sat, n = r.value("saturated_samples"), r.value("control_samples")
    where = "in the initial transient" if t is not None and t < 0.5 else "in flight"
    return (f"{name} exceeded its failure bound by {100 * excess:.1f} % {where} at "
            f"{_fmt(t, 's')} (saturated {sat} of {n} control samples), without a collision")


def status_text(r: RunRecord) -> str:
    """"ok", "failed at T s (reason)", "skipped" or "error"."""
    if r.status == "failed":
        t = r.value("failure_time_s")
        why = short_reason(r)
        return (f"failed at {_fmt(t, 's')}" if t is not None else "failed") + \
            (f" ({why})" if why else "")
    return r.status


def tracks(r: RunRecord) -> bool:
    """Status ok, no collision, final position error < TRACKING_FINAL_ERROR_M."""
    err = r.value("final_position_error_m")
    return (r.status == "ok" and not _collided(r) and err is not None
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
        return (f"mean E after {TRANSIENT_S:g} s {_fmt(r.value('energy_after_transient_mean'))}, "
                f"peak {_fmt(r.value('energy_after_transient_peak'))}")
    return status_text(r)


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman rank correlation (average ranks for ties); nan if a side is constant."""
    from scipy.stats import rankdata

    rx, ry = rankdata(np.asarray(x, float)), rankdata(np.asarray(y, float))
    if np.ptp(rx) == 0 or np.ptp(ry) == 0:
        return math.nan
    return float(np.corrcoef(rx, ry)[0, 1])


def _available(records, group, names: Iterable[dict]) -> tuple[list[RunRecord], list[str]]:
    """The usable records for each settings dict, and the reasons of the missing ones."""
    found, missing = [], []
    for kw in names:
        try:
            found.append(need(records, group, **kw))
        except MissingRuns as exc:
            missing.append(str(exc))
    return found, missing


def _coverage(missing: list[str]) -> str:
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


def _require(found: list, missing: list[str]) -> None:
    if not found:
        raise MissingRuns("; ".join(dict.fromkeys(missing)) or "no runs")


def _mj(**kw) -> dict:
    return {"backend": "mujoco", "margin": "body", "delay_ms": 0.0, "start_noise": 0.0,
            "control_dt": 2e-4, **kw}


LEARNING = ("none", "poor", "moderate", "good")
TASKS = ("task1", "task2", "task3")


# ------------------------------------------------------------------ the paper's claims
def _p1(records):
    cases = [_mj(task=t, controller="de-ccm", learning=lc) for t in TASKS for lc in LEARNING]
    found, missing = _available(records, "tracking", cases)
    _require(found, missing)
    parts = [f"{r.settings['task']}/{r.settings['learning']}: "
             f"{'tracks' if tracks(r) else 'does not track'} ({status_text(r)}, final "
             f"{_fmt(r.value('final_position_error_m'), 'mm')}, max after {TRANSIENT_S:g} s "
             f"{_fmt(steady_error(r), 'mm')}"
             f"{', collided' if _collided(r) else ''})" for r in found]
    return _verdict([tracks(r) for r in found]), "; ".join(parts) + _coverage(missing), \
        tuple(r.name for r in found)


def steady_error(r: RunRecord) -> float | None:
    """Max position error after the transient (3 s), else after 1 s for runs shorter than
    3 s (m); None for runs shorter than 1 s (nothing measured)."""
    e = r.value("position_error_after_transient_max_m")
    if e is not None:
        return e
    simulated = r.value("simulated_s", r.value("duration_s"))
    if simulated is not None and simulated < 1.0:
        return None
    return r.value("max_position_error_m")


def _strong_deviation(r: RunRecord, ref: RunRecord) -> bool:
    if r.status != "ok" or _collided(r):
        return True
    e, e_ref = steady_error(r), steady_error(ref)
    return e is not None and e_ref is not None and e >= STRONG_DEVIATION_M and \
        e >= STRONG_DEVIATION_FACTOR * e_ref


def _p2(records):
    ccm = need(records, "tracking", **_mj(task="task1", controller="ccm", learning="none"))
    de = need(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="none"))
    ok = _strong_deviation(ccm, de)
    text = (f"CCM/none: {status_text(ccm)}, max error after {TRANSIENT_S:g} s "
            f"{_fmt(steady_error(ccm), 'mm')}, final "
            f"{_fmt(ccm.value('final_position_error_m'), 'mm')}, collided {_collided(ccm)}; "
            f"DE-CCM/none: max error after {TRANSIENT_S:g} s {_fmt(steady_error(de), 'mm')}")
    return _verdict([ok]), text, (ccm.name, de.name)


def _p3(records):
    cases = [_mj(task="task1", controller="ccm", learning=lc) for lc in LEARNING]
    found, missing = _available(records, "tracking", cases)
    _require(found, missing)
    not_good = [r for r in found if r.settings["learning"] != "good"]
    good = [r for r in found if r.settings["learning"] == "good"]
    checks = []
    if not_good:
        checks.append(any(_collided(r) for r in not_good))
    if good:
        checks.append(not _collided(good[0]))
    parts = [f"CCM/{r.settings['learning']}: collided {_collided(r)}, min clearance "
             f"{_fmt(r.value('min_clearance_m'), 'mm')} ({status_text(r)})" for r in found]
    return _verdict(checks), "; ".join(parts) + _coverage(missing), tuple(r.name for r in found)


def _p4(records):
    ad = need(records, "tracking", **_mj(task="task1", controller="ad-ccm", learning="moderate"))
    de = need(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="moderate"))
    ok = _strong_deviation(ad, de)
    text = (f"Ad-CCM/moderate: {status_text(ad)}, max error after {TRANSIENT_S:g} s "
            f"{_fmt(steady_error(ad), 'mm')}, collided {_collided(ad)}; "
            f"DE-CCM/moderate: {status_text(de)}, {_fmt(steady_error(de), 'mm')}")
    return _verdict([ok]), text, (ad.name, de.name)


def _p5(records):
    cases = [_mj(task="task1", controller="rccm", learning=lc) for lc in LEARNING]
    found, missing = _available(records, "tracking", cases)
    _require(found, missing)
    parts = []
    for r in found:
        de = optional(records, "tracking", **_mj(task="task1", controller="de-ccm",
                                                  learning=r.settings["learning"]))
        de_txt = "" if de is None else (
            f" vs DE-CCM final {_fmt(de.value('final_position_error_m'), 'mm')}")
        parts.append(f"RCCM/{r.settings['learning']}: {status_text(r)}, saturated "
                     f"{r.value('saturated_samples')} of {r.value('control_samples')} samples, "
                     f"final {_fmt(r.value('final_position_error_m'), 'mm')}{de_txt}")
    return _verdict([tracks(r) for r in found]), "; ".join(parts) + _coverage(missing), \
        tuple(r.name for r in found)


def _decreases_exponentially(r: RunRecord) -> bool:
    e0, ef, rate = r.value("energy_initial"), r.value("energy_final"), \
        r.value("energy_decay_rate")
    return (r.status == "ok" and e0 is not None and ef is not None and rate is not None
            and e0 > 0 and ef / e0 <= ENERGY_DROP and rate > 0)


def _p6(records):
    cases = [_mj(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "poor", "good")]
    found, missing = _available(records, "energy", cases)
    _require(found, missing)
    parts = []
    for r in found:
        e0, ef = r.value("energy_initial"), r.value("energy_final")
        drop = ef / e0 if (e0 and ef is not None) else None
        parts.append(f"{r.settings['learning']}: {status_text(r)}, E(0) {_fmt(e0)}, "
                     f"E(end)/E(0) {_fmt(drop)}, "
                     f"fitted rate {_fmt(r.value('energy_decay_rate'), '1/s')} (lambda 0.8), "
                     f"max E/(E(0)(e^(-2 lambda t)+1e-4)) "
                     f"{_fmt(r.value('energy_bound_ratio_max'))}")
    return _verdict([_decreases_exponentially(r) for r in found]), \
        "; ".join(parts) + _coverage(missing), tuple(r.name for r in found)


def _p7(records):
    cases = [_mj(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "good")]
    found, missing = _available(records, "disturbance", cases)
    _require(found, missing)
    checks, parts = [], []
    for r in found:
        err = r.value("d_est_error_max_N")
        checks.append(err is not None and err <= PAPER_EEB)
        parts.append(f"{r.settings['learning']}: max |d_est - d| after T_s {_fmt(err, 'N')} "
                     f"(EEB {PAPER_EEB} N, violations {r.value('eeb_violations')})")
    return _verdict(checks), "; ".join(parts) + _coverage(missing), tuple(r.name for r in found)


def _p8(records):
    none = need(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning="none"))
    good = need(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning="good"))
    keys = ("d_true_norm_max_N", "d_true_norm_mean_N")
    vals = {k: (none.value(k), good.value(k)) for k in keys}
    ok = all(a is not None and b is not None and b < a for a, b in vals.values())
    text = "; ".join(f"{k}: none {_fmt(a, 'N')}, good {_fmt(b, 'N')}" for k, (a, b) in
                     vals.items())
    return _verdict([ok]), text, (none.name, good.name)


def _cost_pairs(records, learning: str):
    """(task, none run, learned run) per task where both ran to the end (the cost of a run
    that ended early is not comparable), and the reasons of the other tasks."""
    pairs, missing = [], []
    for task in TASKS:
        try:
            base = need(records, "cost", **_mj(task=task, controller="de-ccm", learning="none"))
            other = need(records, "cost", **_mj(task=task, controller="de-ccm",
                                                learning=learning))
        except MissingRuns as exc:
            missing.append(str(exc))
            continue
        ended = [r for r in (base, other) if r.status != "ok"]
        if ended:
            missing.extend(f"{case_label(r.settings)} (not comparable: {status_text(r)})"
                           for r in ended)
        else:
            pairs.append((task, base, other))
    return pairs, missing


def _p9(records):
    pairs, missing = _cost_pairs(records, "good")
    _require(pairs, missing)
    checks = [o.value("cost_J") < b.value("cost_J") for _, b, o in pairs]
    parts = [f"{t}: J none {_fmt(b.value('cost_J'))}, good {_fmt(o.value('cost_J'))}"
             for t, b, o in pairs]
    return _verdict(checks), "; ".join(parts) + _coverage(missing), \
        tuple(n for _, b, o in pairs for n in (b.name, o.name))


def _p10(records):
    parts, increases, missing_all, runs = [], [], [], []
    for learning in ("poor", "moderate"):
        pairs, missing = _cost_pairs(records, learning)
        missing_all += missing
        for t, b, o in pairs:
            up = o.value("cost_J") > b.value("cost_J")
            increases.append(up)
            runs += [b.name, o.name]
            parts.append(f"{t}/{learning}: J {_fmt(o.value('cost_J'))} vs none "
                         f"{_fmt(b.value('cost_J'))} ({'higher' if up else 'lower'})")
    _require(increases, missing_all)
    return ("reproduced" if any(increases) else "not reproduced"), \
        "; ".join(parts) + _coverage(missing_all), tuple(dict.fromkeys(runs))


def _delay_cases(records, delays=(10.0, 30.0)):
    out, missing = [], []
    for delay in delays:
        for lc in LEARNING:
            try:
                de = need(records, "delay", task="task1", controller="de-ccm", learning=lc,
                          delay_ms=delay)
                rc = need(records, "delay", task="task1", controller="rccm", learning=lc,
                          delay_ms=delay)
                out.append((delay, lc, de, rc))
            except MissingRuns as exc:
                missing.append(str(exc))
    return out, missing


def _p11(records):
    cases, missing = _delay_cases(records)
    _require(cases, missing)
    checks = [more_robust(de, rc) for _, _, de, rc in cases]
    parts = [f"{d:g} ms/{lc}: DE-CCM {robustness_text(de)} | RCCM {robustness_text(rc)}"
             for d, lc, de, rc in cases]
    return _verdict(checks), "; ".join(parts) + _coverage(missing), \
        tuple(n for *_, de, rc in cases for n in (de.name, rc.name))


def _p12(records):
    checks, parts, missing, runs = [], [], [], []
    for delay in (10.0, 30.0):
        for ctrl in ("de-ccm", "rccm"):
            try:
                none = need(records, "delay", task="task1", controller=ctrl, learning="none",
                            delay_ms=delay)
                good = need(records, "delay", task="task1", controller=ctrl, learning="good",
                            delay_ms=delay)
            except MissingRuns as exc:
                missing.append(str(exc))
                continue
            checks.append(more_robust(good, none))
            runs += [none.name, good.name]
            parts.append(f"{delay:g} ms/{ctrl}: good {robustness_text(good)} | none "
                         f"{robustness_text(none)}")
    _require(checks, missing)
    return _verdict(checks), "; ".join(parts) + _coverage(missing), tuple(runs)


def _filter_runs(records, delay_ms: float, group: str):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms)
            if r.status in ("ok", "failed")]
    return sorted(runs, key=lambda r: _kf_value(r))


def _kf_value(r: RunRecord) -> float:
    kf = r.settings.get("filter_kf")
    return math.inf if kf is None else float(kf)


def _kf_text(r: RunRecord) -> str:
    kf = r.settings.get("filter_kf")
    return "no filter" if kf is None else f"k_f {kf:g}"


def _p13(records):
    runs = _filter_runs(records, 10.0, "filter")
    if len(runs) < 3:
        raise MissingRuns(f"filter study: {len(runs)} usable runs, need >= 3")
    kfs = [min(_kf_value(r), 1e9) for r in runs]
    # rank of robustness: completed runs by mean energy, then failed runs by failure time
    order = sorted(range(len(runs)), key=lambda i: robustness_key(runs[i]))
    badness = [0.0] * len(runs)
    for rank, i in enumerate(order):
        badness[i] = float(rank)
    rho = spearman(kfs, badness)
    verdict = "not checked" if math.isnan(rho) else (
        "reproduced" if rho > TREND_CORRELATION else
        "partly reproduced" if rho > 0 else "not reproduced")
    text = (f"Spearman rho(k_f, worse robustness) = {_fmt(rho)}; " +
            "; ".join(f"{_kf_text(r)}: {robustness_text(r)}" for r in runs))
    return verdict, text, tuple(r.name for r in runs)


def _p14(records):
    runs = _filter_runs(records, 10.0, "filter")
    by_kf = {_kf_value(r): r for r in runs}
    targets = [by_kf.get(200.0), by_kf.get(math.inf)]
    if any(t is None for t in targets):
        raise MissingRuns("filter study: needs k_f = 200 and no filter with a 10 ms delay")
    low = [r for k, r in by_kf.items() if k <= 100.0]
    checks = [t.status == "failed" for t in targets] + [r.status == "ok" for r in low]
    text = "; ".join(f"{_kf_text(r)}: {status_text(r)}" for r in runs)
    return _verdict(checks), text, tuple(r.name for r in runs)


def _p15(records):
    runs = _filter_runs(records, 0.0, "filter-nodelay")
    if len(runs) < 2:
        raise MissingRuns(f"filter study without delay: {len(runs)} usable runs, need >= 2")
    costs = [r.value("cost_J") for r in runs]
    all_track = all(tracks(r) for r in runs)
    spread = (max(costs) - min(costs)) / min(costs) if all(c is not None for c in costs) \
        else math.inf
    ok = all_track and spread < LITTLE_DIFFERENCE
    text = (f"relative spread of J {_fmt(spread)}; " + "; ".join(
        f"{_kf_text(r)}: J {_fmt(r.value('cost_J'))}, final "
        f"{_fmt(r.value('final_position_error_m'), 'mm')} ({status_text(r)})" for r in runs))
    return _verdict([ok]), text, tuple(r.name for r in runs)


def _p16(records):
    runs = [r for r in select(records, "exploration") if r.status in ("ok", "failed")]
    skipped = [r for r in select(records, "exploration", include_skipped=True)
               if r.status not in ("ok", "failed")]
    if not runs:
        raise MissingRuns("no exploration runs")
    checks = [r.status == "ok" and not _collided(r) for r in runs]
    text = "; ".join(f"{r.settings['task']}: {status_text(r)}, min clearance "
                     f"{_fmt(r.value('min_clearance_m'), 'mm')}, final "
                     f"{_fmt(r.value('final_position_error_m'), 'mm')}" for r in runs)
    if skipped:
        text += f" ({len(skipped)} not run)"
    return _verdict(checks), text, tuple(r.name for r in runs)


# ------------------------------------------------------------------ testbed checks
def _t1(records):
    cases = [_mj(task=t, controller="de-ccm", learning="none") for t in TASKS]
    found, missing = _available(records, "tracking", cases)
    _require(found, missing)
    checks, parts = [], []
    for r in found:
        late = r.value("position_error_after_transient_max_m")
        checks.append(tracks(r) and late is not None and late < STEADY_ERROR_M)
        parts.append(f"{r.settings['task']}: final {_fmt(r.value('final_position_error_m'), 'mm')}"
                     f", max after 3 s {_fmt(late, 'mm')}, collided {_collided(r)}, energy "
                     f"ratio {_fmt(r.value('energy_bound_ratio_max'))}, saturated "
                     f"{r.value('saturated_samples')}, time outside X "
                     f"{_fmt(r.value('time_outside_X_s'), 's')}")
    return _verdict(checks), "; ".join(parts) + _coverage(missing), tuple(r.name for r in found)


def _t2(records):
    runs = [r for r in select(records, "control-dt") if r.status in ("ok", "failed")]
    by_dt = {r.settings["control_dt"]: r for r in runs}
    fine, held = by_dt.get(2e-4), by_dt.get(2e-3)
    if fine is None or held is None:
        raise MissingRuns("control_dt study: needs control_dt = 0.2 ms and 2 ms")
    rf, rh = fine.value("energy_bound_ratio_max"), held.value("energy_bound_ratio_max")
    degraded = (held.status != "ok" or _collided(held) or
                (rf is not None and rh is not None and rh > 10 * rf))
    text = "; ".join(
        f"control_dt {r.settings['control_dt'] * 1e3:g} ms (T_s "
        f"{r.settings['estimator_dt'] * 1e3:g} ms): {status_text(r)}, final "
        f"{_fmt(r.value('final_position_error_m'), 'mm')}, max after 3 s "
        f"{_fmt(r.value('position_error_after_transient_max_m'), 'mm')}, energy ratio "
        f"{_fmt(r.value('energy_bound_ratio_max'))}, collided {_collided(r)}"
        for r in sorted(runs, key=lambda r: (r.settings["control_dt"],
                                             r.settings["estimator_dt"])))
    return _verdict([degraded]), text, tuple(r.name for r in runs)


def _t3(records):
    pairs, missing = [], []
    for r in select(records, "ode"):
        kw = {k: r.settings[k] for k in ("task", "controller", "learning")}
        try:
            pairs.append((need(records, "tracking", **_mj(**kw)), r))
        except MissingRuns as exc:
            missing.append(str(exc))
    _require(pairs, missing)
    checks, parts = [], []
    for mj, ode in pairs:
        jm, jo = mj.value("cost_J"), ode.value("cost_J")
        rel = abs(jo - jm) / jm if (jm and jo is not None) else math.inf
        same = (mj.status == ode.status and _collided(mj) == _collided(ode)
                and rel < BACKEND_AGREEMENT)
        checks.append(same)
        parts.append(f"{ode.settings['task']}/{ode.settings['controller']}/"
                     f"{ode.settings['learning']}: J {_fmt(jm)} vs {_fmt(jo)} "
                     f"({_fmt(100 * rel)} %), final "
                     f"{_fmt(mj.value('final_position_error_m'), 'mm')} vs "
                     f"{_fmt(ode.value('final_position_error_m'), 'mm')}, "
                     f"{status_text(mj)} vs {status_text(ode)}")
    return _verdict(checks), "; ".join(parts) + _coverage(missing), \
        tuple(n for a, b in pairs for n in (a.name, b.name))


def _t4(records):
    runs = [r for r in select(records, "montecarlo", controller="de-ccm")
            if r.status in ("ok", "failed")]
    if not runs:
        raise MissingRuns("no DE-CCM Monte-Carlo runs")
    checks, parts = [], []
    for task in TASKS:
        rs = [r for r in runs if r.settings["task"] == task]
        if not rs:
            continue
        n_coll = sum(_collided(r) for r in rs)
        n_fail = sum(r.status != "ok" for r in rs)
        checks.append(n_coll == 0 and n_fail == 0)
        finals = [r.value("final_position_error_m") for r in rs
                  if r.value("final_position_error_m") is not None]
        parts.append(f"{task}: {len(rs)} starts, {n_fail} failed, {n_coll} collided, "
                     f"max final error {_fmt(max(finals) if finals else None, 'mm')}")
    return _verdict(checks), "; ".join(parts), tuple(r.name for r in runs)


def _t5(records):
    runs = [r for r in select(records, "margin-paper") if r.status in ("ok", "failed")]
    if not runs:
        raise MissingRuns("no --margin paper runs")
    parts, clearances = [], []
    for r in runs:
        body = optional(records, "tracking", **_mj(task=r.settings["task"],
                                                    controller="de-ccm", learning="none"))
        c = r.value("min_clearance_m")
        clearances.append(c if c is not None else math.inf)
        parts.append(f"{r.settings['task']}: min clearance {_fmt(c, 'mm')} (body margin "
                     f"{_fmt(None if body is None else body.value('min_clearance_m'), 'mm')}), "
                     f"collided {_collided(r)}, {status_text(r)}")
    ok = min(clearances) < NEAR_MISS_M
    return _verdict([ok]), "; ".join(parts), tuple(r.name for r in runs)


def _t6(records):
    cases = [_mj(task=t, controller="de-ccm", learning=lc) for t in TASKS for lc in LEARNING]
    found, missing = _available(records, "tracking", cases)
    _require(found, missing)
    ratios = [r.value("energy_bound_ratio_max") for r in found]
    checks = [r.status == "ok" and v is not None and v <= 1.0 for r, v in
              zip(found, ratios, strict=True)]
    parts = [f"{r.settings['task']}/{r.settings['learning']}: {_fmt(v)}"
             for r, v in zip(found, ratios, strict=True)]
    return _verdict(checks), "max E(t)/(E(0)(e^(-2 lambda t)+1e-4)): " + "; ".join(parts) + \
        _coverage(missing), tuple(r.name for r in found)


CLAIMS: tuple[Claim, ...] = (
    Claim("P1", "DE-CCM tracks the planned trajectories of tasks 1-3 under every learning "
          "case", "sec. V-B, fig:results-diff-learning (top)",
          f"each run: status ok, no collision, final position error < "
          f"{TRACKING_FINAL_ERROR_M * 1e3:g} mm", _p1),
    Claim("P2", "CCM deviates strongly from the plan without learning (task 1)",
          "sec. V-B, fig:results-diff-learning (bottom)",
          f"CCM/none fails, collides, or its max position error after {TRANSIENT_S:g} s is >= "
          f"{STRONG_DEVIATION_FACTOR:g}x DE-CCM's and >= {STRONG_DEVIATION_M:g} m", _p2),
    Claim("P3", "CCM occasionally collides with obstacles, except with good learning",
          "sec. V-B, fig:results-diff-learning (bottom)",
          "some CCM run among none/poor/moderate collides; CCM/good does not", _p3),
    Claim("P4", "Ad-CCM tracks poorly under moderate learning (task 1)",
          "sec. V-B, fig:results-diff-learning (bottom)",
          "Ad-CCM/moderate deviates strongly (criterion of P2 against DE-CCM/moderate)", _p4),
    Claim("P5", "RCCM performs similarly to DE-CCM without input delay (task 1)",
          "sec. V-B, fig:results-diff-learning (bottom)",
          "each RCCM run tracks (criterion of P1)", _p5),
    Claim("P6", "The Riemann energy under DE-CCM decreases exponentially (task 1; none, "
          "poor, good)", "sec. V-B, fig:energy",
          f"status ok, E(end)/E(0) <= {ENERGY_DROP:g} and a positive least-squares decay "
          "rate of log E (the strict bound E(0)e^(-2 lambda t) is reported as the ratio)", _p6),
    Claim("P7", "The estimated disturbances stay close to the true ones (task 1; none, good)",
          "sec. V-B, fig:disturbance",
          f"max |d_est - d_true| after the first sample period <= EEB = {PAPER_EEB} N", _p7),
    Claim("P8", "Good learning avoids the high-disturbance area (smaller disturbance "
          "encountered, task 1)", "sec. V-B, fig:disturbance",
          "max and mean ||d_true|| along the flight are smaller with good learning", _p8),
    Claim("P9", "Good learning reduces the cost J of the executed trajectory for all tasks",
          "sec. V-C, fig:cost_diff_learning", "J(good) < J(none) for tasks 1-3", _p9),
    Claim("P10", "Poor or moderate learning increases the cost for some tasks",
          "sec. V-C, fig:cost_diff_learning",
          "J(poor) > J(none) or J(moderate) > J(none) for at least one task", _p10),
    Claim("P11", "DE-CCM is more robust to input delay than RCCM (10 and 30 ms, each "
          "learning case, k_f = 30)", "sec. V-C, fig:delays",
          "in each pair DE-CCM runs to the end and RCCM fails, or both run to the end and "
          f"DE-CCM's mean energy after {TRANSIENT_S:g} s is lower (both failing: not shown)",
          _p11),
    Claim("P12", "Learning improves the robustness of DE-CCM and RCCM against input delay",
          "sec. V-C, fig:delays",
          "good learning more robust than no learning (as in P11) for each delay and "
          "controller", _p12),
    Claim("P13", "The low-pass filter's protection against a 10 ms delay decreases as k_f "
          "increases", "appendix, fig:filters",
          f"Spearman correlation of k_f (no filter = infinity) with the robustness rank > "
          f"{TREND_CORRELATION:g} (> 0: partly)", _p13),
    Claim("P14", "With a 10 ms delay, k_f = 200 and no filter diverge (smaller k_f do not)",
          "appendix, fig:filters",
          "k_f = 200 and no filter end with status failed; every k_f <= 100 runs to the end",
          _p14),
    Claim("P15", "Without input delay the filter bandwidth makes little difference",
          "appendix (text)",
          f"all runs track and the relative spread of J is < {LITTLE_DIFFERENCE:g}", _p15),
    Claim("P16", "DE-CCM explores safely: the nine exploration flights end without collision",
          "sec. V-B, fig:safe_explore", "each flight: status ok, no collision", _p16),
    Claim("T1", "Issue 5 acceptance: DE-CCM without learning tracks tasks 1-3 from their "
          "offset starts", "issue 5",
          f"status ok, no collision, final error < {TRACKING_FINAL_ERROR_M * 1e3:g} mm, "
          f"position error after 3 s < {STEADY_ERROR_M * 1e3:g} mm", _t1),
    Claim("T2", "Holding the DE-CCM command for 2 ms degrades tracking (DESIGN.md section 2)",
          "DESIGN.md section 2",
          "control_dt = 2 ms fails, collides, or has an energy ratio > 10x that at 0.2 ms", _t2),
    Claim("T3", "The ODE backend reproduces the MuJoCo tracking results",
          "DESIGN.md section 3 (--backend ode)",
          f"same status and collision flag, cost J within {100 * BACKEND_AGREEMENT:g} %", _t3),
    Claim("T4", "DE-CCM is collision-free from perturbed starts (Monte Carlo)",
          "beyond the paper", "no DE-CCM Monte-Carlo run fails or collides, per task", _t4),
    Claim("T5", "With the authors' 0.2 m margin a rotor arm passes within about 1 cm of an "
          "obstacle", "DESIGN.md section 3 (--margin paper)",
          f"min clearance over tasks 1-3 < {NEAR_MISS_M * 1e3:g} mm", _t5),
    Claim("T6", "Theorem 1's energy bound E(t) <= E(0) e^(-2 lambda t) holds along the DE-CCM "
          "tracking flights", "Theorem 1; DESIGN.md section 1 (its conditions do not all "
          "hold here)", "energy_bound_ratio_max <= 1 (relative floor 1e-4, saturated and "
          "non-converged samples excluded)", _t6),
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
