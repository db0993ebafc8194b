"""The paper's experiment suite: the list, the pool machinery, derived metrics, figures,
the claim checker (both outcomes) and the report."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from decm_mj.commands.paper import paper_command
from decm_mj.experiments.paper import evidence, study
from decm_mj.experiments.paper.config import (
    FULL,
    QUICK,
    STUDIES,
    Experiment,
    SuiteConfig,
    build_experiments,
    expectation_problems,
)
from decm_mj.experiments.paper.evidence import status_text
from decm_mj.experiments.paper.flights import run_experiments, unavailable_model
from decm_mj.experiments.paper.records import (
    RunRecord,
    derived_metrics,
    energy_decay_rate,
    load_index,
    save_index,
)
from decm_mj.experiments.paper.report import FIGURES, build_tables, make_figures, write_report
from decm_mj.experiments.paper.studies import CLAIMS
from decm_mj.experiments.paper.studies.montecarlo import MonteCarloParams
from decm_mj.experiments.paper.study import Claim, Evidence, Study, StudyRegistry
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store.executors import PoolExecutor
from decm_mj.recording.figures import (
    Panel,
    PathPanel,
    PathSeries,
    Series,
    bar_chart,
    paths_figure,
    time_series_figure,
)
from decm_mj.simulation.rollout import Rollout

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
LEARNING = ("none", "poor", "moderate", "good")
TASKS = ("task1", "task2", "task3")
BASELINES = ("ccm", "rccm", "ad-ccm")


def check_claims(records, claims=CLAIMS):
    """Every claim's outcome (the suite's claims by default)."""
    return study.check_claims(records, claims)


def _groups_of(experiments, **settings):
    return [e for e in experiments
            if all(getattr(e.settings, k) == v for k, v in settings.items())]


# ------------------------------------------------------------------ experiment list
@pytest.fixture(scope="module")
def full():
    return build_experiments(FULL)


def test_full_list_has_every_study_of_the_paper(full):
    names = [e.name for e in full]
    assert len(names) == len(set(names))
    tracking = [e for e in full if "tracking" in e.groups]
    for task in ("task1", "task2", "task3"):
        for lc in LEARNING:
            assert len(_groups_of(tracking, task=task, controller="de-ccm", learning=lc,
                                  backend="mujoco")) == 1
    for ctrl in ("ccm", "rccm", "ad-ccm"):
        for lc in LEARNING:
            assert len(_groups_of(tracking, task="task1", controller=ctrl, learning=lc)) == 1
        for task in ("task2", "task3"):  # the tasks 1-3 acceptance table for the baselines
            assert [e.settings.learning for e in _groups_of(tracking, task=task,
                                                            controller=ctrl)] == ["none"]
    # DE-CCM on every task and case; each baseline on task 1 x every case and tasks 2-3 once
    assert len(tracking) == len(TASKS) * len(LEARNING) + len(BASELINES) * (len(LEARNING) + 2)
    delay = [e for e in full if "delay" in e.groups]
    assert {(e.settings.delay_ms, e.settings.controller, e.settings.learning) for e in delay} \
        == {(d, c, lc) for d in (10.0, 30.0) for c in ("de-ccm", "rccm") for lc in LEARNING}
    assert all(e.settings.filter_kf == 30.0 for e in delay)
    filt = [e for e in full if "filter" in e.groups]
    assert sorted((e.settings.filter_kf or math.inf) for e in filt) == \
        [1.0, 5.0, 10.0, 30.0, 50.0, 100.0, 200.0, math.inf]
    assert all(e.settings.delay_ms == 10.0 and e.settings.learning == "none" for e in filt)
    explore = [e for e in full if "exploration" in e.groups]
    assert sorted(e.settings.task for e in explore) == [f"explore{i}" for i in range(1, 10)]
    for g, lcs in (("disturbance", {"none", "good"}), ("energy", {"none", "poor", "good"})):
        runs = [e for e in full if g in e.groups]
        assert {e.settings.learning for e in runs} == lcs
        assert all(e.settings.task == "task1" and e.settings.controller == "de-ccm"
                   for e in runs)
    assert len([e for e in full if "cost" in e.groups]) == len(TASKS) * len(LEARNING)


def test_full_list_has_the_studies_beyond_the_paper(full):
    mc = [e for e in full if "montecarlo" in e.groups]
    for ctrl, n in FULL.params("montecarlo").runs:
        for task in ("task1", "task2", "task3"):
            seeds = sorted(e.settings.seed for e in mc
                           if e.settings.controller == ctrl and e.settings.task == task)
            assert seeds == list(range(n))
    assert all(e.settings.start_noise == 0.5 for e in mc)
    ode = [e for e in full if "ode" in e.groups]
    assert len(ode) == len([e for e in full if "tracking" in e.groups])  # each tracking run
    assert all(e.settings.backend == "ode" for e in ode)
    rob = {e.name: e.settings for e in full if "robustness" in e.groups}
    assert any(s.measurement_noise for s in rob.values())
    assert any(s.mismatch is not None and s.mismatch.mass == pytest.approx(1.1)
               for s in rob.values())
    cdt = [e.settings for e in full if "control-dt" in e.groups]
    assert {s.control_dt for s in cdt} >= {1e-4, 2e-4, 5e-4, 1e-3, 2e-3}
    for s in cdt:  # every case is a valid timing (multiples of sim_dt and control_dt)
        for a, b in ((s.control_dt, s.sim_dt), (s.log_dt, s.control_dt),
                     (s.estimator_dt, s.control_dt)):
            assert abs(a / b - round(a / b)) < 1e-9 and round(a / b) >= 1
        assert s.estimator_dt == (2e-3 if s.control_dt <= 2e-3 else s.control_dt)
    margins = [e.settings for e in full if "margin-paper" in e.groups]
    assert sorted(s.task for s in margins) == ["task1", "task2", "task3"]
    assert all(s.margin == "paper" for s in margins)
    assert all(e.recording for e in full)


def test_equal_settings_are_merged_into_one_run(full):
    base = _groups_of(full, task="task1", controller="de-ccm", learning="none",
                      backend="mujoco", delay_ms=0.0, filter_kf=None, start_noise=0.0,
                      control_dt=2e-4, sim_dt=2e-4, margin="body", measurement_noise=None,
                      mismatch=None)
    assert len(base) == 1
    assert set(base[0].groups) >= {"tracking", "disturbance", "energy", "cost", "control-dt",
                                   "filter-nodelay"}
    shared = _groups_of(full, delay_ms=10.0, filter_kf=30.0, controller="de-ccm",
                        learning="none")
    assert len(shared) == 1 and set(shared[0].groups) == {"delay", "filter"}


def test_quick_list_is_small_short_and_keeps_one_recording():
    quick = build_experiments(quick=True)
    assert 5 <= len(quick) <= 20
    assert sum(e.recording for e in quick) == 1
    assert {e.settings.learning for e in quick} == {"none"}
    assert all(e.settings.duration is not None for e in quick
               if {"delay", "filter"} & set(e.groups))
    for ctrl in ("de-ccm", "ccm", "rccm"):
        assert _groups_of(quick, controller=ctrl, task="task1", backend="mujoco")
    assert {e.settings.filter_kf for e in quick if "filter" in e.groups} >= {200.0, None}


def test_bad_suite_settings_name_the_value():
    with pytest.raises(ValueError, match="-1"):
        MonteCarloParams(runs=(("de-ccm", -1),))
    with pytest.raises(ValueError, match="start_noise"):
        MonteCarloParams(start_noise=-0.5)
    with pytest.raises(ValueError, match="unknown studies"):
        build_experiments(SuiteConfig("x", (("no-such-study", None),)))
    with pytest.raises(ValueError, match="twice"):
        SuiteConfig("x", (("ode", None), ("ode", None)))
    with pytest.raises(ValueError, match="relative"):
        Experiment("/abs/path", RunSettings(), ("tracking",))


# ------------------------------------------------------------------ derived metrics
def _synthetic_rollout(n=501, dt=0.01, rate=0.8, e0=10.0, offset=0.0, d_error=0.0):
    ro = Rollout.empty(n)
    ro.t[:] = np.arange(n) * dt
    ro.x[:, 0] = offset + np.exp(-ro.t)            # error e^{-t} in p_x
    ro.x[:, 1] = 2.0 * ro.t
    ro.x_ref[:, 0] = offset
    ro.x_ref[:, 1] = 2.0 * ro.t
    ro.energy[:] = e0 * np.exp(-2.0 * rate * ro.t)
    ro.d_true[:] = 0.3
    ro.d_est[:] = 0.3 + d_error
    ro.u[:] = 2.4
    ro.clearance[:] = 1.0
    return ro


def test_energy_decay_rate_of_an_exact_exponential():
    t = np.linspace(0.0, 5.0, 200)
    assert energy_decay_rate(t, 3.0 * np.exp(-2 * 0.8 * t)) == pytest.approx(0.8, rel=1e-12)
    assert energy_decay_rate(t, 3.0 * np.exp(+0.2 * t)) == pytest.approx(-0.1, rel=1e-12)
    assert energy_decay_rate(t[:1], np.ones(1)) is None


def test_derived_metrics_on_a_synthetic_rollout():
    ro = _synthetic_rollout(d_error=0.05)
    ro.d_est[0] = 5.0  # the first sample period is excluded from the estimation error
    d = derived_metrics(ro, {"settings": {"estimator_dt": 0.002}})
    assert d["position_error_after_transient_max_m"] == pytest.approx(math.exp(-3.0))
    e_late = ro.energy[ro.t >= 3.0 - 1e-9]
    assert d["energy_after_transient_mean"] == pytest.approx(e_late.mean())
    assert d["energy_after_transient_peak"] == pytest.approx(e_late.max())
    assert d["energy_decay_rate"] == pytest.approx(0.8, rel=1e-9)
    assert d["d_est_error_max_N"] == pytest.approx(0.05)
    assert d["d_true_norm_max_N"] == pytest.approx(0.3 * math.sqrt(2))
    assert d["simulated_s"] == pytest.approx(5.0)
    short = derived_metrics(_synthetic_rollout(n=101))  # 1 s: no steady part
    assert short["position_error_after_transient_max_m"] is None


# ------------------------------------------------------------------ the pool machinery
def test_pool_runs_two_short_flights_and_skips_a_missing_model(tmp_path, monkeypatch):
    import decm_mj.learning as learning

    monkeypatch.setattr(learning, "LEARNED_DIR", tmp_path / "no-models")
    experiments = [
        Experiment("tiny/de-ccm", RunSettings(task="task1", duration=0.5), ("tracking",)),
        Experiment("tiny/ccm", RunSettings(task="task1", controller="ccm", duration=0.5),
                   ("tracking",), recording=False),
        Experiment("tiny/good", RunSettings(task="task1", learning="good", duration=0.5),
                   ("tracking",)),
    ]
    records, _ = run_experiments(experiments, tmp_path, PoolExecutor(2), progress=False)
    assert [r.name for r in records] == [e.name for e in experiments]
    de, ccm, good = records
    assert de.status == "ok" and ccm.status == "ok"
    for r, rec in ((de, True), (ccm, False)):
        d = tmp_path / r.directory
        assert (d / "summary.json").exists() and (d / "rollout.npz").exists()
        assert (d / "recording.rrd").exists() == rec
        summary = json.loads((d / "summary.json").read_text())
        assert summary["duration_s"] == pytest.approx(0.5)
        assert r.summary["cost_J"] == pytest.approx(summary["cost_J"])
        assert r.derived["simulated_s"] == pytest.approx(0.5, abs=2e-3)
    assert good.status == "skipped"
    assert "decm-mj train --model good" in good.reason
    assert not (tmp_path / good.directory).exists()
    save_index(records, tmp_path / "index.json", {"suite": "test"})
    meta, back = load_index(tmp_path / "index.json")
    assert meta == {"suite": "test"} and [r.to_dict() for r in back] == \
        [r.to_dict() for r in records]


def test_an_unavailable_learned_model_names_the_command(tmp_path, monkeypatch):
    import decm_mj.learning as learning

    monkeypatch.setattr(learning, "LEARNED_DIR", tmp_path)
    assert unavailable_model(resolve(RunSettings(learning="none"))) is None
    reason = unavailable_model(resolve(RunSettings(learning="poor")))
    assert "learned model 'poor' unavailable" in reason
    assert "decm-mj train --model poor" in reason


# ------------------------------------------------------------------ figures
def _is_png(path: Path) -> bool:
    return path.exists() and path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 1000


def test_figure_functions_write_pngs(tmp_path):
    ro = _synthetic_rollout()
    p1 = paths_figure(tmp_path / "a.png", [PathPanel("p", (
        PathSeries("planned", ro.x_ref[:, :2], planned=True),
        PathSeries("actual", ro.x[:, :2], failed=True)))])
    p2 = time_series_figure(tmp_path / "b.png", [
        Panel("E", "E", (Series("E", ro.t, ro.energy, failed_at=5.0),), logy=True),
        Panel("u", "u", (Series("u", ro.t, ro.u[:, 0]),), xlim=(1, 2), ylim=(0, 3))],
        ncols=2, title="synthetic")
    p3 = bar_chart(tmp_path / "c.png", ["task1", "task2"], {"none": [1.0, 2.0],
                                                            "good": [0.5, None]}, ylabel="J")
    assert all(_is_png(Path(p)) for p in (p1, p2, p3))
    with pytest.raises(ValueError, match="shape"):
        PathSeries("bad", np.zeros((3, 3)))
    with pytest.raises(ValueError, match="categories"):
        bar_chart(tmp_path / "d.png", ["a"], {"x": [1.0, 2.0]}, ylabel="J")


# ------------------------------------------------------------------ synthetic records
def _record(name, groups, status="ok", derived=None, verdict=None, **summary_and_settings):
    """A record; a failed one's summary carries ``verdict`` (default flipped)."""
    setting_keys = set(RunSettings.__dataclass_fields__)
    settings = RunSettings(**{k: v for k, v in summary_and_settings.items()
                              if k in setting_keys}).to_dict()
    verdict = verdict or ("flipped" if status == "failed" else status)
    summary = {"status": verdict, "collided": False, "final_position_error_m": 0.005,
               "max_position_error_after_1s_m": 0.05, "cost_J": 150.0,
               "energy_initial": 30.0,
               "energy_bound_ratio_max": 0.9, "min_clearance_m": 0.2,
               **{k: v for k, v in summary_and_settings.items() if k not in setting_keys}}
    base = {"position_error_after_transient_max_m": 0.05, "energy_final": 1e-4,
            "energy_decay_rate": 0.7, "energy_after_transient_mean": 0.01,
            "d_est_error_max_N": 0.02, "d_true_norm_max_N": 0.5, "d_true_norm_mean_N": 0.2}
    return RunRecord(name=name, groups=tuple(groups), directory=f"runs/{name}",
                     settings=settings, status=status, summary=summary,
                     derived={**base, **(derived or {})},
                     reason=summary.get("reason"))


def _check(claim_id, records):
    claim = next(c for c in CLAIMS if c.claim_id == claim_id)
    return check_claims(records, [claim])[0]


def test_tracking_claim_both_outcomes():
    good = [_record(f"tracking/{t}-{lc}", ["tracking"], task=t, learning=lc)
            for t in ("task1", "task2", "task3") for lc in LEARNING]
    assert _check("P1", good).outcome == "reproduced"
    bad = [_record(r.name, r.groups, final_position_error_m=0.2, task=r.settings["task"],
                   learning=r.settings["learning"]) for r in good]
    assert _check("P1", bad).outcome == "not reproduced"
    mixed = [*good[:-1], _record("tracking/x", ["tracking"], collided=True, task="task3",
                                 learning="good")]
    res = _check("P1", mixed)
    assert res.outcome == "partly reproduced" and "does not track" in res.numbers
    assert _check("P1", []).outcome == "not checked"


def test_cost_claims_both_outcomes():
    def suite(j_good):
        return [_record(f"c/{t}-{lc}", ["cost"], task=t, learning=lc,
                        cost_J=(j_good if lc == "good" else 150.0 if lc == "none" else 160.0))
                for t in ("task1", "task2", "task3") for lc in LEARNING]
    assert _check("P9", suite(140.0)).outcome == "reproduced"
    assert _check("P9", suite(155.0)).outcome == "not reproduced"
    assert _check("P10", suite(140.0)).outcome == "reproduced"  # poor/moderate 160 > 150
    lower = [_record(r.name, r.groups, task=r.settings["task"], learning=r.settings["learning"],
                     cost_J=140.0 if r.settings["learning"] != "none" else 150.0)
             for r in suite(140.0)]
    assert _check("P10", lower).outcome == "not reproduced"
    # a run that ended early has no comparable cost: its task is not checked
    ended = [_record("c/task1-none", ["cost"], task="task1", learning="none"),
             _record("c/task1-good", ["cost"], status="failed", end_time_s=0.1,
                     cost_J=4.0, task="task1", learning="good")]
    res = _check("P9", ended)
    assert res.outcome == "not checked" and "not comparable" in res.numbers


def test_skipped_runs_make_a_claim_not_checked_with_the_reason():
    skipped = RunRecord("c/task1-good", ("cost",), "runs/c", RunSettings(learning="good")
                        .to_dict(), "skipped", reason="learned model 'good' unavailable; "
                        "make it with `decm-mj train --model good`")
    none = _record("c/task1-none", ["cost"], task="task1", learning="none")
    res = _check("P9", [none, skipped])
    assert res.outcome == "not checked"
    assert "decm-mj train --model good" in res.numbers


def _delay(ctrl, lc, delay, status="ok", mean=0.1, t_fail=None):
    extra = {"end_time_s": t_fail, "reason": "the vehicle flipped (phi = -1.571 rad)"} \
        if status == "failed" else {}
    return _record(f"delay/{delay}-{ctrl}-{lc}", ["delay"], status=status,
                   derived={"energy_after_transient_mean": mean}, controller=ctrl,
                   learning=lc, delay_ms=delay, filter_kf=30.0, **extra)


def test_more_robust_orders_completed_and_failed_runs():
    ok_low, ok_high = _delay("de-ccm", "none", 10.0, mean=0.1), _delay("rccm", "none", 10.0,
                                                                      mean=0.5)
    early, late = (_delay("rccm", "none", 10.0, "failed", t_fail=0.1),
                   _delay("rccm", "none", 10.0, "failed", t_fail=2.0))
    assert evidence.more_robust(ok_low, ok_high) and not evidence.more_robust(ok_high, ok_low)
    assert evidence.more_robust(ok_high, late) and not evidence.more_robust(late, ok_high)
    assert not evidence.more_robust(late, early) and not evidence.more_robust(early, late)  # a tie
    assert not evidence.more_robust(ok_low, ok_low)
    key = evidence.robustness_key
    assert key(ok_high) < key(late) < key(early)


def test_delay_claims_both_outcomes():
    de_better = [_delay(c, lc, d, mean=(0.1 if c == "de-ccm" else 0.4) * (0.5 if lc == "good"
                                                                          else 1.0))
                 for d in (10.0, 30.0) for c in ("de-ccm", "rccm") for lc in LEARNING]
    assert _check("P11", de_better).outcome == "reproduced"
    assert _check("P12", de_better).outcome == "reproduced"
    rccm_better = [_delay(c, lc, d, mean=0.4 if c == "de-ccm" else 0.1)
                   for d in (10.0, 30.0) for c in ("de-ccm", "rccm") for lc in LEARNING]
    assert _check("P11", rccm_better).outcome == "not reproduced"
    assert _check("P12", rccm_better).outcome == "not reproduced"  # equal: not more robust
    res = _check("P11", [_delay("de-ccm", "none", 10.0),
                         _delay("rccm", "none", 10.0, "failed", t_fail=0.02)])
    # one pair of the eight flew: it supports the claim, which stays open
    assert res.outcome == "undecided" and "flipped at 0.02 s" in res.numbers
    assert res.outcome_text == "undecided (1 of 8 cases flew)"
    both_fail = [_delay("de-ccm", "none", 10.0, "failed", t_fail=6.6),
                 _delay("rccm", "none", 10.0, "failed", t_fail=0.02)]
    assert _check("P11", both_fail).outcome == "not reproduced"


def _filter(kf, status="ok", mean=0.1, t_fail=None, delay=10.0, group="filter", cost=150.0):
    extra = {"end_time_s": t_fail} if status == "failed" else {}
    return _record(f"f/{delay}-{kf}", [group], status=status, cost_J=cost,
                   derived={"energy_after_transient_mean": mean}, delay_ms=delay,
                   filter_kf=kf, **extra)


def test_filter_claims_both_outcomes():
    paper_like = [_filter(1.0, mean=0.1), _filter(30.0, mean=0.2), _filter(100.0, mean=0.3),
                  _filter(200.0, "failed", t_fail=2.0), _filter(None, "failed", t_fail=0.5)]
    assert _check("P13", paper_like).outcome == "reproduced"
    assert _check("P14", paper_like).outcome == "reproduced"
    reversed_ = [_filter(1.0, "failed", t_fail=0.5), _filter(30.0, "failed", t_fail=1.0),
                 _filter(100.0, "failed", t_fail=2.0), _filter(200.0, mean=0.1),
                 _filter(None, mean=0.05)]
    assert _check("P13", reversed_).outcome == "not reproduced"
    assert _check("P14", reversed_).outcome == "not reproduced"
    assert evidence.spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    nodelay = [_filter(k, delay=0.0, group="filter-nodelay", cost=c)
               for k, c in ((1.0, 150.0), (30.0, 150.5), (None, 151.0))]
    assert _check("P15", nodelay).outcome == "reproduced"
    spread = [*nodelay[:2], _filter(None, delay=0.0, group="filter-nodelay", cost=170.0)]
    assert _check("P15", spread).outcome == "not reproduced"


def test_energy_and_estimation_claims_both_outcomes():
    runs = [_record(f"e/{lc}", ["energy", "disturbance"], learning=lc)
            for lc in ("none", "poor", "good")]
    assert _check("P6", runs).outcome == "reproduced"
    assert _check("P7", runs).outcome == "reproduced"
    flat = [_record(r.name, r.groups, learning=r.settings["learning"],
                    derived={"energy_final": 29.0, "d_est_error_max_N": 0.3}) for r in runs]
    assert _check("P6", flat).outcome == "not reproduced"
    assert _check("P7", flat).outcome == "not reproduced"
    tracking = [_record(f"t/{t}-{lc}", ["tracking"], task=t, learning=lc,
                        energy_bound_ratio_max=0.9) for t in TASKS for lc in LEARNING]
    assert _check("T6", tracking).outcome == "reproduced"
    one = _check("T6", tracking[:1])
    assert one.outcome == "undecided" and one.outcome_text == "undecided (1 of 12 cases flew)"
    assert _check("T6", [_record("t", ["tracking"], energy_bound_ratio_max=6.2)]).outcome \
        == "not reproduced"


def test_the_certificate_claim_counts_the_flights_whose_promise_held():
    def run(task, lc, held, first=None, ratio=None, failed=None, code=None, causes=()):
        hypotheses = {"H_U": {"share": 1.0, "first_failure_s": None},
                      "H_EEB": {"share": 1.0, "first_failure_s": failed}}
        episodes = [{"start_s": first, "explained_by": list(causes)}] if first else []
        block = {"held": held, "hypotheses": hypotheses, "reason_code": code,
                 "conclusion": {"first_violation_s": first, "first_violation_ratio": ratio,
                                "violation_episodes": episodes}}
        return _record(f"t/{task}-{lc}", ["tracking"], task=task, learning=lc,
                       certificate=block)

    all_held = [run(t, lc, True) for t in ("task1", "task2", "task3") for lc in LEARNING]
    res = _check("T7", all_held)
    assert res.outcome == "reproduced" and res.numbers.startswith("held on 12 of 12 flights")
    some = [*all_held[:-2], run("task3", "moderate", False, first=3.9, ratio=12.6,
                                code="conclusion_violated", causes=["end_of_hold"]),
            run("task3", "good", None, failed=0.0002, code="too_little_checked")]
    res = _check("T7", some)
    assert res.outcome == "partly reproduced"
    assert "held on 10 of 12 flights, conclusion violated on 1, n/a on 1" in res.numbers
    assert "task3/moderate: violated at 3.9 s (ratio 12.6; end_of_hold)" in res.numbers
    assert "task3/good: n/a (too_little_checked)" in res.numbers


def test_backend_agreement_compares_verdicts_and_crash_obstacles():
    def pair(mj_crash, ode_crash, status="failed"):
        kw = dict(task="task1", controller="ccm", learning="none")
        crash = {"time_s": 6.8, "obstacle": mj_crash, "impact_speed_m_s": 1.3}
        mj = _record("t/ccm", ["tracking"], status=status, verdict="crashed", crash=crash,
                     collided=True, cost_J=128.4, **kw)
        ode = _record("o/ccm", ["ode"], status=status, verdict="crashed", backend="ode",
                      crash={**crash, "obstacle": ode_crash}, collided=True, cost_J=127.0, **kw)
        return [mj, ode]

    assert _check("T3", pair("obstacle2", "obstacle2")).outcome == "reproduced"
    assert _check("T3", pair("obstacle2", "obstacle3")).outcome == "not reproduced"


def test_ccm_deviation_claim_both_outcomes():
    de = _record("t/de", ["tracking"], controller="de-ccm")
    far = _record("t/ccm", ["tracking"], controller="ccm",
                  derived={"position_error_after_transient_max_m": 1.0})
    near = _record("t/ccm", ["tracking"], controller="ccm",
                   derived={"position_error_after_transient_max_m": 0.06})
    crashed = _record("t/ccm", ["tracking"], controller="ccm", status="failed",
                      end_time_s=3.0)
    assert _check("P2", [de, far]).outcome == "reproduced"
    assert _check("P2", [de, crashed]).outcome == "reproduced"
    assert _check("P2", [de, near]).outcome == "not reproduced"


def test_a_raising_check_is_reported_as_error():
    def broken(records):
        raise ZeroDivisionError("bug")
    res = check_claims([], [study.Claim("X", "x", "text", "s", "c", broken)])[0]
    assert res.outcome == "error" and "ZeroDivisionError" in res.numbers
    with pytest.raises(ValueError, match="outcome"):
        study.ClaimResult("X", "x", "s", "c", "maybe", "")
    with pytest.raises(ValueError, match="threshold"):
        study.Claim("X", "x", "text", "s", "below {limit} m", broken)


# ------------------------------------------------------------------ outcomes and the registry
def test_an_outcome_says_when_cases_did_not_fly():
    assert study.outcome_of([True, True]) == "reproduced"
    assert study.outcome_of([True], ["task2 (not in this suite)"]) == "undecided"
    assert study.outcome_of([True, False], ["task3 (skipped)"]) == "partly reproduced"
    assert study.outcome_of([False], ["task3 (skipped)"]) == "not reproduced"
    assert study.outcome_of([]) == "not checked"
    # no claim of the suite reads "reproduced" from a subset of its cases
    runs = [_record("tracking/task1-de-ccm-none", ["tracking", "energy", "disturbance",
                                                   "cost"], task="task1", learning="none")]
    for res in check_claims(runs):
        if res.cases_total is not None and res.cases_flown < res.cases_total:
            assert res.outcome != "reproduced", res
            assert f"({res.cases_flown} of {res.cases_total} cases flew)" in res.outcome_text


def _two_flights(params, earlier):
    for kf in params:
        yield f"extra/kf-{kf:g}", RunSettings(task="task1", filter_kf=kf, duration=1.0)


def _lower_kf_lower_cost(records, *, margin):
    runs = sorted(evidence.select(records, "extra"), key=lambda r: r.settings["filter_kf"])
    costs = [r.value("cost_J") for r in runs]
    return Evidence([a + margin < b for a, b in itertools.pairwise(costs)], f"J {costs}",
                    [r.name for r in runs])


def test_a_study_and_its_claim_are_one_definition():
    extra = Study("extra", "An extra study", _two_flights, full=(10.0, 30.0), quick=(10.0,),
                  tags=("beyond-paper", "test"),
                  claims=(Claim("T99", "lower-kf-lower-cost", "A lower k_f costs less",
                                "a test", "J(k_f) + {margin:g} < J(next k_f)",
                                _lower_kf_lower_cost, {"margin": 1.0}),))
    registry = STUDIES.add(extra)
    assert registry.tagged("test") == (extra,) and registry["extra"] is extra
    assert registry.claim("lower-kf-lower-cost") is registry.claim("T99")
    assert registry.claims()[-1].claim_id == "T99"  # after T7: ordered by number
    from decm_mj.experiments.paper.config import suite_config

    names = [e.name for e in build_experiments(suite_config("full", registry),
                                               studies=registry)]
    assert names[-2:] == ["extra/kf-10", "extra/kf-30"]
    quick_cfg = suite_config("quick", registry, quick=True)
    quick = build_experiments(quick_cfg, studies=registry)
    assert [e.name for e in quick if "extra" in e.groups] == ["extra/kf-10"]
    wider = build_experiments(quick_cfg.with_params("extra", (5.0,)), studies=registry)
    assert [e.name for e in wider if "extra" in e.groups] == ["extra/kf-5"]
    assert "extra" not in {g for e in build_experiments(quick_cfg.with_params("extra", None),
                                                        studies=registry) for g in e.groups}
    records = [_record(f"extra/kf-{kf:g}", ["extra"], filter_kf=kf, cost_J=j)
               for kf, j in ((10.0, 150.0), (30.0, 160.0))]
    res = check_claims(records, [registry.claim("T99")])[0]
    assert res.outcome == "reproduced" and res.criterion == "J(k_f) + 1 < J(next k_f)"
    with pytest.raises(ValueError, match="T99"):
        registry.add(Study("extra2", "dup", _two_flights, full=(1.0,),
                           claims=(registry.claim("T99"),)))
    with pytest.raises(ValueError, match="twice"):
        StudyRegistry((extra, extra))


def test_quick_expectations_catch_flights_that_fail():
    """The quick suite's expectations fail when its DE-CCM flights do not fly (every flight
    failing used to pass)."""
    failing = [_record(e.name, e.groups, status="failed", verdict="crashed", end_time_s=0.5,
                       **{k: v for k, v in e.settings.to_dict().items()
                          if k in ("task", "controller", "learning", "delay_ms",
                                   "filter_kf", "seed", "start_noise", "backend")})
               for e in build_experiments(QUICK)]
    problems = expectation_problems(failing, check_claims(failing))
    assert any("tracking/task1-de-ccm-none" in p and "'ok'" in p for p in problems)
    assert any(p.startswith("claim T4") for p in problems)


# ------------------------------------------------------------------ the report
def test_report_from_synthetic_runs(tmp_path):
    records = []
    for lc in ("none", "good"):
        r = _record(f"tracking/task1-de-ccm-{lc}", ["tracking", "energy", "disturbance",
                                                    "cost"], learning=lc)
        _synthetic_rollout().save(tmp_path / r.directory / "rollout.npz")
        records.append(r)
    records.append(RunRecord("tracking/task1-de-ccm-poor", ("tracking",), "runs/x",
                             RunSettings(learning="poor").to_dict(), "skipped",
                             reason="make it with `decm-mj train --model poor`"))
    figures = make_figures(tmp_path, records, rate=0.8)
    assert set(figures) == {f.file for f in FIGURES}
    for name in ("tracking_tasks.png", "energy.png", "disturbance.png", "cost.png"):
        assert figures[name] is not None and _is_png(tmp_path / figures[name])
    assert figures["delays.png"] is None  # no delay runs
    tables = {t.name: t for t in build_tables(records)}
    assert len(tables["tracking"].rows) == 3
    assert tables["cost"].rows[0][0] == "task1"
    claims = check_claims(records)
    total = write_report(tmp_path, records, claims, {"suite": "test", "jobs": 1},
                         rate=0.8, total_wall_s=12.5)
    readme = (tmp_path / "README.md").read_text()
    assert total == 12.5 and "Total wall time: 12.5 s" in readme
    for c in claims:
        assert f"| {c.claim_id} |" in readme
    assert "decm-mj train --model poor" in readme
    assert (tmp_path / "tables" / "cost.csv").read_text().startswith("task,none")
    assert len(json.loads((tmp_path / "claims.json").read_text())) == len(claims)


def test_paper_quick_end_to_end(tmp_path):
    """`decm-mj paper --quick` runs in CI (about a minute on one core) with the flights'
    verdicts and the claims' outcomes the paper predicts for the cases it flies (the
    studies' quick_statuses and the claims' quick_outcome, each with its source)."""
    status = paper_command(tmp_path, quick=True, progress=False)
    assert status == 0
    meta, records = load_index(tmp_path / "index.json")
    assert meta["suite"] == "quick" and len(records) == len(build_experiments(QUICK))
    assert all(r.status in ("ok", "failed") for r in records)
    assert sum((tmp_path / r.directory / "recording.rrd").exists() for r in records) >= 1
    claims = json.loads((tmp_path / "claims.json").read_text())
    assert {c["outcome"] for c in claims} <= set(study.OUTCOMES) - {"error"}
    results = check_claims(records)
    assert expectation_problems(records, results) == []
    # DE-CCM without input delay flies to the end (sec. V-B): tracking, Monte Carlo, ODE
    for r in records:
        if r.settings["controller"] == "de-ccm" and r.settings["delay_ms"] == 0.0 \
                and r.settings["control_dt"] == 2e-4:
            assert r.summary["status"] == "ok", r.name
    assert (tmp_path / "README.md").exists() and _is_png(tmp_path / "figures" / "energy.png")


def test_every_full_experiment_resolves_to_valid_simulation_timing(full):
    """Each experiment resolves, and its simulation's clocks nest: a whole number of physics
    steps per control period and of control periods per log period (and per estimator
    period, for a controller with an estimator); a delay is a whole number of physics
    steps."""
    for e in full:
        config, _ = resolve(e.settings).simulation(1.0)
        for fine, coarse in ((config.sim_dt, config.control_dt),
                             (config.control_dt, config.log_dt),
                             (config.control_dt, config.estimator_dt or config.control_dt)):
            ratio = coarse / fine
            assert ratio >= 1 and abs(ratio - round(ratio)) < 1e-9, (e.name, fine, coarse)
        steps = config.delay / config.sim_dt
        assert abs(steps - round(steps)) < 1e-9, e.name


def test_diagnosis_of_failed_runs_reads_the_verdict_fields():
    crash = _record("c", ["tracking"], status="failed", verdict="crashed", end_time_s=6.8,
                    reason="crashed into obstacle2 at t = 6.8000 s at 2.1 m/s (MuJoCo contact)",
                    collided=True, saturated_samples=34, control_samples=38,
                    crash={"time_s": 6.8, "obstacle": "obstacle2", "impact_speed_m_s": 2.1})
    assert evidence.diagnosis(crash) == ("crashed into obstacle2 at 6.8 s at 2.1 m/s (saturated 34 "
                                   "of 38 control samples)")
    assert status_text(crash) == "crashed at 6.8 s (into obstacle2 at 2.1 m/s)"
    flipped = _record("f", ["tracking"], status="failed", end_time_s=0.35,
                      reason="the vehicle flipped (phi = 1.571 rad) at t = 0.3500 s")
    raised = _record("e", ["tracking"], status="failed", verdict="controller_failed",
                     end_time_s=2.2, reason="the controller failed: metric W is not positive "
                     "definite")
    assert [evidence.failure_class(r) for r in (crash, flipped, raised)] == \
        ["crashed", "flipped", "controller_failed"]
    assert evidence.failure_class(_record("ok", ["tracking"])) is None
    assert evidence.diagnosis(_record("ok", ["tracking"])) == ""
    assert evidence.diagnosis(raised) == "the controller failed: metric W is not positive definite"
    assert status_text(flipped).startswith("flipped at 0.35 s (the vehicle flipped")


def test_nominal_plans_of_the_full_suite_are_committed(full):
    from decm_mj.experiments.store.worker import plan_job

    requests = {resolve(e.settings).plan_request for e in full
                if e.settings.learning == "none"}
    keys = {(r.task, r.margin) for r in requests}
    assert len(keys) == 12 + 3  # 3 tasks + 9 exploration flights (body), 3 tasks (paper)
    for request in sorted(requests, key=lambda r: str(r.identity)):
        result = plan_job(request)
        assert result["status"] == "ok" and result["hit"], (request.identity, result)
