"""The check functions of the claims in :data:`decm_mj.experiments.claims.CLAIMS`.

Each ``_p*`` (the paper's claims) and ``_t*`` (this testbed's own checks) maps the run
records to (verdict, numbers, run names) with the helpers of
:mod:`decm_mj.experiments.claim_helpers`; the thresholds of their criteria are the module
constants below.
"""

from __future__ import annotations

import math

from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.experiments.claim_helpers import (
    TASK_NAMES,
    MissingRuns,
    available_runs,
    case_label,
    certificate_held,
    coverage_note,
    fmt,
    has_collided,
    kf_text,
    kf_value,
    more_robust,
    need,
    optional,
    require_runs,
    robustness_key,
    robustness_text,
    select,
    spearman,
    status_text,
    tracks,
    verdict,
    verdict_of,
)
from decm_mj.experiments.claim_helpers import mujoco_case as _mj
from decm_mj.experiments.records import FLOWN, TRANSIENT_S, RunRecord
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.simulation.summary import ENERGY_FLOOR

#: The acceptance criterion of tracking: position error after TRANSIENT_S below this (m).
STEADY_ERROR_M = 0.1
#: "Deviates strongly": max position error after the transient at least this factor above
#: DE-CCM's under the same learning case, and at least STRONG_DEVIATION_M (m).
STRONG_DEVIATION_FACTOR = 3.0
STRONG_DEVIATION_M = 0.3
#: Exponential decrease: E(t_end) / E(0) at most this and a positive fitted decay rate.
ENERGY_DROP = 1e-2
#: The paper's empirical estimation error bound (N): the estimator's default EEB.
PAPER_EEB = EstimatorSettings().eeb
#: "Little difference": relative spread (max - min) / min of cost J below this.
LITTLE_DIFFERENCE = 0.02
#: Spearman rank correlation above which a trend counts as reproduced.
TREND_CORRELATION = 0.7
#: ODE and MuJoCo agree when their cost J differs by less than this (relative).
BACKEND_AGREEMENT = 0.01
#: "Within about 1 cm" (--margin paper): minimum clearance below this (m).
NEAR_MISS_M = 0.03
#: The held control period of the control_dt claim (s), against the default period.
HELD_CONTROL_DT = 2e-3


def _kf(r: RunRecord) -> str:
    return kf_text(r.settings.get("filter_kf"))


# ------------------------------------------------------------------ the paper's claims
def _p1(records):
    cases = [_mj(task=t, controller="de-ccm", learning=lc)
             for t in TASK_NAMES for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    parts = [f"{r.settings['task']}/{r.settings['learning']}: "
             f"{'tracks' if tracks(r) else 'does not track'} ({status_text(r)}, final "
             f"{fmt(r.value('final_position_error_m'), 'mm')}, max after {TRANSIENT_S:g} s "
             f"{fmt(steady_error(r), 'mm')}"
             f"{', collided' if has_collided(r) else ''})" for r in found]
    return verdict_of([tracks(r) for r in found]), "; ".join(parts) + coverage_note(missing), \
        tuple(r.name for r in found)


def steady_error(r: RunRecord) -> float | None:
    """Max position error after the transient (TRANSIENT_S), else after 1 s (the summary's
    max_position_error_after_1s_m) for shorter runs (m); None for runs shorter than 1 s."""
    e = r.value("position_error_after_transient_max_m")
    if e is not None:
        return e
    simulated = r.value("simulated_s", r.value("duration_s"))
    if simulated is not None and simulated < 1.0:
        return None
    return r.value("max_position_error_after_1s_m")


def _strong_deviation(r: RunRecord, ref: RunRecord) -> bool:
    if r.status != "ok" or has_collided(r):
        return True
    e, e_ref = steady_error(r), steady_error(ref)
    return e is not None and e_ref is not None and e >= STRONG_DEVIATION_M and \
        e >= STRONG_DEVIATION_FACTOR * e_ref


def _p2(records):
    ccm = need(records, "tracking", **_mj(task="task1", controller="ccm", learning="none"))
    de = need(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="none"))
    ok = _strong_deviation(ccm, de)
    text = (f"CCM/none: {status_text(ccm)}, max error after {TRANSIENT_S:g} s "
            f"{fmt(steady_error(ccm), 'mm')}, final "
            f"{fmt(ccm.value('final_position_error_m'), 'mm')}, collided {has_collided(ccm)}; "
            f"DE-CCM/none: max error after {TRANSIENT_S:g} s {fmt(steady_error(de), 'mm')}")
    return verdict_of([ok]), text, (ccm.name, de.name)


def _p3(records):
    cases = [_mj(task="task1", controller="ccm", learning=lc) for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    not_good = [r for r in found if r.settings["learning"] != "good"]
    good = [r for r in found if r.settings["learning"] == "good"]
    checks = []
    if not_good:
        checks.append(any(has_collided(r) for r in not_good))
    if good:
        checks.append(not has_collided(good[0]))
    parts = [f"CCM/{r.settings['learning']}: collided {has_collided(r)}, min clearance "
             f"{fmt(r.value('min_clearance_m'), 'mm')} ({status_text(r)})" for r in found]
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), \
        tuple(r.name for r in found)


def _p4(records):
    ad = need(records, "tracking", **_mj(task="task1", controller="ad-ccm", learning="moderate"))
    de = need(records, "tracking", **_mj(task="task1", controller="de-ccm", learning="moderate"))
    ok = _strong_deviation(ad, de)
    text = (f"Ad-CCM/moderate: {status_text(ad)}, max error after {TRANSIENT_S:g} s "
            f"{fmt(steady_error(ad), 'mm')}, collided {has_collided(ad)}; "
            f"DE-CCM/moderate: {status_text(de)}, {fmt(steady_error(de), 'mm')}")
    return verdict_of([ok]), text, (ad.name, de.name)


def _p5(records):
    cases = [_mj(task="task1", controller="rccm", learning=lc) for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    parts = []
    for r in found:
        de = optional(records, "tracking", **_mj(task="task1", controller="de-ccm",
                                                  learning=r.settings["learning"]))
        de_txt = "" if de is None else (
            f" vs DE-CCM final {fmt(de.value('final_position_error_m'), 'mm')}")
        parts.append(f"RCCM/{r.settings['learning']}: {status_text(r)}, saturated "
                     f"{r.value('saturated_samples')} of {r.value('control_samples')} samples, "
                     f"final {fmt(r.value('final_position_error_m'), 'mm')}{de_txt}")
    return verdict_of([tracks(r) for r in found]), "; ".join(parts) + coverage_note(missing), \
        tuple(r.name for r in found)


def _decreases_exponentially(r: RunRecord) -> bool:
    e0, ef, rate = r.value("energy_initial"), r.value("energy_final"), \
        r.value("energy_decay_rate")
    return (r.status == "ok" and e0 is not None and ef is not None and rate is not None
            and e0 > 0 and ef / e0 <= ENERGY_DROP and rate > 0)


def _p6(records):
    cases = [_mj(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "poor", "good")]
    found, missing = available_runs(records, "energy", cases)
    require_runs(found, missing)
    parts = []
    for r in found:
        e0, ef = r.value("energy_initial"), r.value("energy_final")
        drop = ef / e0 if (e0 and ef is not None) else None
        parts.append(f"{r.settings['learning']}: {status_text(r)}, E(0) {fmt(e0)}, "
                     f"E(end)/E(0) {fmt(drop)}, "
                     f"fitted rate {fmt(r.value('energy_decay_rate'), '1/s')}, "
                     f"max E/(E(0)(e^(-2 lambda t)+{ENERGY_FLOOR:g})) "
                     f"{fmt(r.value('energy_bound_ratio_max'))}")
    return verdict_of([_decreases_exponentially(r) for r in found]), \
        "; ".join(parts) + coverage_note(missing), tuple(r.name for r in found)


def _p7(records):
    cases = [_mj(task="task1", controller="de-ccm", learning=lc) for lc in ("none", "good")]
    found, missing = available_runs(records, "disturbance", cases)
    require_runs(found, missing)
    checks, parts = [], []
    for r in found:
        err = r.value("d_est_error_max_N")
        checks.append(err is not None and err <= PAPER_EEB)
        parts.append(f"{r.settings['learning']}: max |d_est - d| after T_s {fmt(err, 'N')} "
                     f"(EEB {PAPER_EEB} N, violations {r.value('eeb_violations')})")
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), \
        tuple(r.name for r in found)


def _p8(records):
    none = need(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning="none"))
    good = need(records, "disturbance", **_mj(task="task1", controller="de-ccm", learning="good"))
    keys = ("d_true_norm_max_N", "d_true_norm_mean_N")
    vals = {k: (none.value(k), good.value(k)) for k in keys}
    ok = all(a is not None and b is not None and b < a for a, b in vals.values())
    text = "; ".join(f"{k}: none {fmt(a, 'N')}, good {fmt(b, 'N')}" for k, (a, b) in
                     vals.items())
    return verdict_of([ok]), text, (none.name, good.name)


def _cost_pairs(records, learning: str):
    """(task, none run, learned run) per task where both ran to the end (the cost of a run
    that ended early is not comparable), and the reasons of the other tasks."""
    pairs, missing = [], []
    for task in TASK_NAMES:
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
    require_runs(pairs, missing)
    checks = [o.value("cost_J") < b.value("cost_J") for _, b, o in pairs]
    parts = [f"{t}: J none {fmt(b.value('cost_J'))}, good {fmt(o.value('cost_J'))}"
             for t, b, o in pairs]
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), \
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
            parts.append(f"{t}/{learning}: J {fmt(o.value('cost_J'))} vs none "
                         f"{fmt(b.value('cost_J'))} ({'higher' if up else 'lower'})")
    require_runs(increases, missing_all)
    return ("reproduced" if any(increases) else "not reproduced"), \
        "; ".join(parts) + coverage_note(missing_all), tuple(dict.fromkeys(runs))


def _delay_cases(records, delays=(10.0, 30.0)):
    out, missing = [], []
    for delay in delays:
        for lc in LEARNING_CASES:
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
    require_runs(cases, missing)
    checks = [more_robust(de, rc) for _, _, de, rc in cases]
    parts = [f"{d:g} ms/{lc}: DE-CCM {robustness_text(de)} | RCCM {robustness_text(rc)}"
             for d, lc, de, rc in cases]
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), \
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
    require_runs(checks, missing)
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), tuple(runs)


def _filter_runs(records, delay_ms: float, group: str):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms)
            if r.status in FLOWN]
    return sorted(runs, key=kf_value)


def _p13(records):
    runs = _filter_runs(records, 10.0, "filter")
    if len(runs) < 3:
        raise MissingRuns(f"filter study: {len(runs)} usable runs, need >= 3")
    kfs = [min(kf_value(r), 1e9) for r in runs]
    # rank of robustness: completed runs by mean energy, then failed runs by failure time
    order = sorted(range(len(runs)), key=lambda i: robustness_key(runs[i]))
    badness = [0.0] * len(runs)
    for rank, i in enumerate(order):
        badness[i] = float(rank)
    rho = spearman(kfs, badness)
    verdict = "not checked" if math.isnan(rho) else (
        "reproduced" if rho > TREND_CORRELATION else
        "partly reproduced" if rho > 0 else "not reproduced")
    text = (f"Spearman rho(k_f, worse robustness) = {fmt(rho)}; " +
            "; ".join(f"{_kf(r)}: {robustness_text(r)}" for r in runs))
    return verdict, text, tuple(r.name for r in runs)


def _p14(records):
    runs = _filter_runs(records, 10.0, "filter")
    by_kf = {kf_value(r): r for r in runs}
    targets = [by_kf.get(200.0), by_kf.get(math.inf)]
    if any(t is None for t in targets):
        raise MissingRuns("filter study: needs k_f = 200 and no filter with a 10 ms delay")
    low = [r for k, r in by_kf.items() if k <= 100.0]
    checks = [t.status == "failed" for t in targets] + [r.status == "ok" for r in low]
    text = "; ".join(f"{_kf(r)}: {status_text(r)}" for r in runs)
    return verdict_of(checks), text, tuple(r.name for r in runs)


def _p15(records):
    runs = _filter_runs(records, 0.0, "filter-nodelay")
    if len(runs) < 2:
        raise MissingRuns(f"filter study without delay: {len(runs)} usable runs, need >= 2")
    costs = [r.value("cost_J") for r in runs]
    all_track = all(tracks(r) for r in runs)
    spread = (max(costs) - min(costs)) / min(costs) if all(c is not None for c in costs) \
        else math.inf
    ok = all_track and spread < LITTLE_DIFFERENCE
    text = (f"relative spread of J {fmt(spread)}; " + "; ".join(
        f"{_kf(r)}: J {fmt(r.value('cost_J'))}, final "
        f"{fmt(r.value('final_position_error_m'), 'mm')} ({status_text(r)})" for r in runs))
    return verdict_of([ok]), text, tuple(r.name for r in runs)


def _p16(records):
    runs = [r for r in select(records, "exploration") if r.status in FLOWN]
    skipped = [r for r in select(records, "exploration", include_skipped=True)
               if r.status not in FLOWN]
    if not runs:
        raise MissingRuns("no exploration runs")
    checks = [r.status == "ok" and not has_collided(r) for r in runs]
    text = "; ".join(f"{r.settings['task']}: {status_text(r)}, min clearance "
                     f"{fmt(r.value('min_clearance_m'), 'mm')}, final "
                     f"{fmt(r.value('final_position_error_m'), 'mm')}" for r in runs)
    if skipped:
        text += f" ({len(skipped)} not run)"
    return verdict_of(checks), text, tuple(r.name for r in runs)


# ------------------------------------------------------------------ testbed checks
def _t1(records):
    cases = [_mj(task=t, controller="de-ccm", learning="none") for t in TASK_NAMES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    checks, parts = [], []
    for r in found:
        late = r.value("position_error_after_transient_max_m")
        checks.append(tracks(r) and late is not None and late < STEADY_ERROR_M)
        parts.append(f"{r.settings['task']}: final {fmt(r.value('final_position_error_m'), 'mm')}"
                     f", max after {TRANSIENT_S:g} s {fmt(late, 'mm')}, collided "
                     f"{has_collided(r)}, energy "
                     f"ratio {fmt(r.value('energy_bound_ratio_max'))}, saturated "
                     f"{r.value('saturated_samples')}, time outside X "
                     f"{fmt(r.value('certificate.time_outside_X_s'), 's')}")
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), \
        tuple(r.name for r in found)


def _t2(records):
    runs = [r for r in select(records, "control-dt") if r.status in FLOWN]
    by_dt = {r.settings["control_dt"]: r for r in runs}
    fine, held = by_dt.get(DEFAULT_TIME_STEPS.control_dt), by_dt.get(HELD_CONTROL_DT)
    if fine is None or held is None:
        raise MissingRuns(f"control_dt study: needs control_dt = "
                          f"{DEFAULT_TIME_STEPS.control_dt * 1e3:g} ms and "
                          f"{HELD_CONTROL_DT * 1e3:g} ms")
    rf, rh = fine.value("energy_bound_ratio_max"), held.value("energy_bound_ratio_max")
    degraded = (held.status != "ok" or has_collided(held) or
                (rf is not None and rh is not None and rh > 10 * rf))
    text = "; ".join(
        f"control_dt {r.settings['control_dt'] * 1e3:g} ms (T_s "
        f"{r.settings['estimator_dt'] * 1e3:g} ms): {status_text(r)}, final "
        f"{fmt(r.value('final_position_error_m'), 'mm')}, max after {TRANSIENT_S:g} s "
        f"{fmt(r.value('position_error_after_transient_max_m'), 'mm')}, energy ratio "
        f"{fmt(r.value('energy_bound_ratio_max'))}, collided {has_collided(r)}"
        for r in sorted(runs, key=lambda r: (r.settings["control_dt"],
                                             r.settings["estimator_dt"])))
    return verdict_of([degraded]), text, tuple(r.name for r in runs)


def _t3(records):
    pairs, missing = [], []
    for r in select(records, "ode"):
        kw = {k: r.settings[k] for k in ("task", "controller", "learning")}
        try:
            pairs.append((need(records, "tracking", **_mj(**kw)), r))
        except MissingRuns as exc:
            missing.append(str(exc))
    require_runs(pairs, missing)
    checks, parts = [], []
    for mj, ode in pairs:
        jm, jo = mj.value("cost_J"), ode.value("cost_J")
        rel = abs(jo - jm) / jm if (jm and jo is not None) else math.inf
        # the same verdict; flights that flew the horizon agree in cost, crashes hit the
        # same obstacle (their costs differ with the end time)
        same = verdict(mj) == verdict(ode) and has_collided(mj) == has_collided(ode) and (
            rel < BACKEND_AGREEMENT if mj.status == "ok" else
            (mj.value("crash") or {}).get("obstacle") == (ode.value("crash") or {}).get(
                "obstacle"))
        checks.append(same)
        parts.append(f"{ode.settings['task']}/{ode.settings['controller']}/"
                     f"{ode.settings['learning']}: J {fmt(jm)} vs {fmt(jo)} "
                     f"({fmt(100 * rel)} %), final "
                     f"{fmt(mj.value('final_position_error_m'), 'mm')} vs "
                     f"{fmt(ode.value('final_position_error_m'), 'mm')}, "
                     f"{status_text(mj)} vs {status_text(ode)}")
    return verdict_of(checks), "; ".join(parts) + coverage_note(missing), \
        tuple(n for a, b in pairs for n in (a.name, b.name))


def _t4(records):
    runs = [r for r in select(records, "montecarlo", controller="de-ccm")
            if r.status in FLOWN]
    if not runs:
        raise MissingRuns("no DE-CCM Monte-Carlo runs")
    checks, parts = [], []
    for task in TASK_NAMES:
        rs = [r for r in runs if r.settings["task"] == task]
        if not rs:
            continue
        n_coll = sum(has_collided(r) for r in rs)
        n_fail = sum(r.status != "ok" for r in rs)
        checks.append(n_coll == 0 and n_fail == 0)
        finals = [r.value("final_position_error_m") for r in rs
                  if r.value("final_position_error_m") is not None]
        parts.append(f"{task}: {len(rs)} starts, {n_fail} failed, {n_coll} collided, "
                     f"max final error {fmt(max(finals) if finals else None, 'mm')}")
    return verdict_of(checks), "; ".join(parts), tuple(r.name for r in runs)


def _t5(records):
    runs = [r for r in select(records, "margin-paper") if r.status in FLOWN]
    if not runs:
        raise MissingRuns("no --margin paper runs")
    parts, clearances = [], []
    for r in runs:
        body = optional(records, "tracking", **_mj(task=r.settings["task"],
                                                    controller="de-ccm", learning="none"))
        c = r.value("min_clearance_m")
        clearances.append(c if c is not None else math.inf)
        parts.append(f"{r.settings['task']}: min clearance {fmt(c, 'mm')} (body margin "
                     f"{fmt(None if body is None else body.value('min_clearance_m'), 'mm')}), "
                     f"collided {has_collided(r)}, {status_text(r)}")
    ok = min(clearances) < NEAR_MISS_M
    return verdict_of([ok]), "; ".join(parts), tuple(r.name for r in runs)


def _t6(records):
    cases = [_mj(task=t, controller="de-ccm", learning=lc)
             for t in TASK_NAMES for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    ratios = [r.value("energy_bound_ratio_max") for r in found]
    checks = [r.status == "ok" and v is not None and v <= 1.0 for r, v in
              zip(found, ratios, strict=True)]
    parts = [f"{r.settings['task']}/{r.settings['learning']}: {fmt(v)}"
             for r, v in zip(found, ratios, strict=True)]
    head = f"max E(t)/(E(0)(e^(-2 lambda t)+{ENERGY_FLOOR:g})): "
    return verdict_of(checks), head + "; ".join(parts) + coverage_note(missing), \
        tuple(r.name for r in found)


def _certificate_text(r: RunRecord) -> str:
    block = r.value("certificate") or {}
    held = certificate_held(r)
    why = ", ".join(block.get("broken_by") or [])
    return (f"{r.settings['task']}/{r.settings['learning']}: "
            + ("n/a" if held is None else "held" if held else f"broken by {why} at "
               f"{fmt(block.get('first_break_time_s'), 's')}"))


def _t7(records):
    cases = [_mj(task=t, controller="de-ccm", learning=lc)
             for t in TASK_NAMES for lc in LEARNING_CASES]
    found, missing = available_runs(records, "tracking", cases)
    require_runs(found, missing)
    held = [certificate_held(r) for r in found]
    n_held = sum(h is True for h in held)
    broken = {}
    for r in found:
        for why in (r.value("certificate") or {}).get("broken_by") or []:
            broken[why] = broken.get(why, 0) + 1
    head = (f"held on {n_held} of {len(found)} flights"
            + (f" (broken by: {', '.join(f'{k} {v}' for k, v in sorted(broken.items()))})"
               if broken else "") + "; ")
    return verdict_of([h is True for h in held]), \
        head + "; ".join(_certificate_text(r) for r in found) + coverage_note(missing), \
        tuple(r.name for r in found)


#: The check of each claim id.
CHECKS = {
    "P1": _p1,
    "P2": _p2,
    "P3": _p3,
    "P4": _p4,
    "P5": _p5,
    "P6": _p6,
    "P7": _p7,
    "P8": _p8,
    "P9": _p9,
    "P10": _p10,
    "P11": _p11,
    "P12": _p12,
    "P13": _p13,
    "P14": _p14,
    "P15": _p15,
    "P16": _p16,
    "T1": _t1,
    "T2": _t2,
    "T3": _t3,
    "T4": _t4,
    "T5": _t5,
    "T6": _t6,
    "T7": _t7,
}

__all__ = ["BACKEND_AGREEMENT", "CHECKS", "ENERGY_DROP", "HELD_CONTROL_DT", "LITTLE_DIFFERENCE",
           "NEAR_MISS_M", "PAPER_EEB", "STEADY_ERROR_M", "STRONG_DEVIATION_FACTOR",
           "STRONG_DEVIATION_M", "TREND_CORRELATION", "steady_error"]
