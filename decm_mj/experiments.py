"""The paper's experiments from one command: ``decm-mj paper --out results/ [--quick]``.

The experiment list (:func:`build_experiments`) is a tuple of :class:`Experiment`: a named
:class:`~decm_mj.runner.RunSettings`, its output subdirectory ``runs/<name>`` and the studies
(groups) it belongs to. Runs with equal settings are merged (one flight serves several
studies, e.g. task 1 / DE-CCM / none is a tracking, disturbance, energy and cost run).

Studies (paper section V and the appendix; DESIGN.md section 1), ``SuiteConfig`` fields:

* ``tracking``: tasks x learning cases with DE-CCM, task 1 with CCM, RCCM and Ad-CCM under
  each learning case (fig:results-diff-learning); the same runs feed ``disturbance``
  (fig:disturbance), ``energy`` (fig:energy) and ``cost`` (fig:cost_diff_learning);
* ``delay``: input delays x {DE-CCM, RCCM} x learning, k_f = 30 (fig:delays);
* ``filter``: 10 ms delay, no learning, DE-CCM, k_f sweep and no filter (fig:filters);
  ``filter-nodelay``: the same sweep without delay (the appendix's "no difference" remark);
* ``exploration``: the nine exploration flights, DE-CCM, no learning (fig:safe_explore);
* beyond the paper: ``montecarlo`` (seeded start perturbations), ``ode`` (the tracking runs
  on the ODE backend), ``robustness`` (measurement noise, 10 % mass mismatch),
  ``control-dt`` (control period study), ``margin-paper`` (the authors' 0.2 m margin).

Execution (:func:`run_experiments`): plans missing from the cache are computed first (one
job per distinct plan, so parallel flights never plan the same trajectory twice), then the
flights run in a ``ProcessPoolExecutor`` (spawned workers, ``OMP_NUM_THREADS=1``) with a
tqdm progress bar. Each flight writes summary.json, rollout.npz (and recording.rrd) into
its directory; a failed flight (status "failed") is a result. Experiments that need a
learned model that does not exist yet are recorded as "skipped" with the command that
makes it. :func:`paper_command` then writes figures, tables and ``README.md``.
"""

from __future__ import annotations

import json
import math
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .mjcf import PlantMismatch
from .params import EXPLORATION_TASKS, NAVIGATION_TASKS
from .runner import LEARNING_CASES, RunSettings

#: Environment of every worker process (one thread per BLAS / numba pool).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
#: Seconds after t0 from which the "steady" part of a run starts (the 2 m start offsets make
#: the first seconds a deliberate transient).
TRANSIENT_S = 3.0
#: Run statuses recorded in the index.
STATUSES = ("ok", "failed", "skipped", "error")


# ------------------------------------------------------------------ the list
@dataclass(frozen=True)
class SuiteConfig:
    """Which cases the experiment list contains (frozen; :data:`FULL` and :data:`QUICK`).

    Durations in s (None = the plan's arrival time); delays in ms; k_f in rad/s (None = no
    filter); control_dt_cases are (control_dt, estimator_dt, sim_dt) in s; montecarlo_runs
    maps a controller to the number of seeds per task (seeds 0..N-1) with start_noise m.
    Baselines fly task 1 under every case of baseline_learning (the paper's figure) and the
    other baseline_tasks without learning (the tasks 1-3 table of issue 5).
    """

    name: str
    tracking_tasks: tuple[str, ...] = tuple(t.name for t in NAVIGATION_TASKS)
    learning: tuple[str, ...] = LEARNING_CASES
    baselines: tuple[str, ...] = ("ccm", "rccm", "ad-ccm")
    baseline_learning: tuple[str, ...] = LEARNING_CASES
    baseline_tasks: tuple[str, ...] = tuple(t.name for t in NAVIGATION_TASKS)
    tracking_duration: float | None = None
    delays_ms: tuple[float, ...] = (10.0, 30.0)
    delay_controllers: tuple[str, ...] = ("de-ccm", "rccm")
    delay_learning: tuple[str, ...] = LEARNING_CASES
    delay_filter_kf: float = 30.0
    filter_delay_ms: float = 10.0
    filter_kfs: tuple[float | None, ...] = (1.0, 5.0, 10.0, 30.0, 50.0, 100.0, 200.0, None)
    filter_nodelay_kfs: tuple[float | None, ...] = (1.0, 30.0, 200.0, None)
    study_duration: float | None = None
    exploration: bool = True
    montecarlo_tasks: tuple[str, ...] = tuple(t.name for t in NAVIGATION_TASKS)
    montecarlo_runs: tuple[tuple[str, int], ...] = (
        ("de-ccm", 20), ("ccm", 10), ("rccm", 10), ("ad-ccm", 10))
    start_noise: float = 0.5
    ode_tracking: bool = True
    ode_only_none: bool = False
    robustness: bool = True
    measurement_noise: float = 1e-3
    mass_mismatch: float = 1.1
    control_dt_cases: tuple[tuple[float, float, float], ...] = (
        (1e-4, 2e-3, 1e-4), (2e-4, 2e-3, 2e-4), (5e-4, 2e-3, 1e-4), (1e-3, 2e-3, 2e-4),
        (2e-3, 2e-3, 2e-4), (4e-3, 4e-3, 2e-4))
    margin_paper_tasks: tuple[str, ...] = tuple(t.name for t in NAVIGATION_TASKS)
    record_all: bool = True

    def __post_init__(self) -> None:
        for ctrl, n in self.montecarlo_runs:
            if not (isinstance(n, int) and n >= 0):
                raise ValueError(f"Monte-Carlo run count for {ctrl!r} must be an integer "
                                 f">= 0, got {n!r}")
        if not (math.isfinite(self.start_noise) and self.start_noise >= 0):
            raise ValueError(f"start_noise must be >= 0 m, got {self.start_noise!r}")


#: The full suite (``decm-mj paper``): sized for < 30 minutes on 2 cores.
FULL = SuiteConfig(name="full")
#: ``decm-mj paper --quick``: task 1 without learning, shorter horizons (CI, < 5 minutes).
QUICK = SuiteConfig(
    name="quick", tracking_tasks=("task1",), learning=("none",), baselines=("ccm", "rccm"),
    baseline_learning=("none",), baseline_tasks=("task1",), delays_ms=(10.0,),
    delay_learning=("none",),
    filter_kfs=(30.0, 200.0, None), filter_nodelay_kfs=(), study_duration=4.0,
    exploration=False, montecarlo_tasks=("task1",), montecarlo_runs=(("de-ccm", 2),),
    ode_only_none=True, robustness=False,
    control_dt_cases=((2e-4, 2e-3, 2e-4), (2e-3, 2e-3, 2e-4)), margin_paper_tasks=(),
    record_all=False)


@dataclass(frozen=True)
class Experiment:
    """One flight of the suite: ``name`` is its output subdirectory below ``runs/``;
    ``groups`` the studies that use it; ``recording`` whether recording.rrd is written."""

    name: str
    settings: RunSettings
    groups: tuple[str, ...]
    recording: bool = True

    def __post_init__(self) -> None:
        if not self.name or self.name.startswith("/") or ".." in self.name.split("/"):
            raise ValueError(f"experiment name must be a relative path, got {self.name!r}")


def _kf_label(kf: float | None) -> str:
    return "none" if kf is None else f"{kf:g}"


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:g}ms"


def _study_entries(cfg: SuiteConfig) -> list[tuple[str, str, RunSettings]]:
    """(group, name, settings) for every study, in presentation order (duplicates kept)."""
    out: list[tuple[str, str, RunSettings]] = []
    dur = cfg.tracking_duration
    for task in cfg.tracking_tasks:
        for learning in cfg.learning:
            s = RunSettings(task=task, controller="de-ccm", learning=learning, duration=dur)
            out.append(("tracking", f"tracking/{task}-de-ccm-{learning}", s))
    for ctrl in cfg.baselines:
        for task in cfg.baseline_tasks:
            # task 1 under every learning case (the paper's figure), the others without
            cases = cfg.baseline_learning if task == "task1" else ("none",)
            for learning in cases:
                s = RunSettings(task=task, controller=ctrl, learning=learning, duration=dur)
                out.append(("tracking", f"tracking/{task}-{ctrl}-{learning}", s))
    for learning in ("none", "good"):
        if learning in cfg.learning:
            s = RunSettings(task="task1", learning=learning, duration=dur)
            out.append(("disturbance", f"tracking/task1-de-ccm-{learning}", s))
    for learning in ("none", "poor", "good"):
        if learning in cfg.learning:
            s = RunSettings(task="task1", learning=learning, duration=dur)
            out.append(("energy", f"tracking/task1-de-ccm-{learning}", s))
    for task in cfg.tracking_tasks:
        for learning in cfg.learning:
            s = RunSettings(task=task, learning=learning, duration=dur)
            out.append(("cost", f"tracking/{task}-de-ccm-{learning}", s))
    sdur = cfg.study_duration
    for delay in cfg.delays_ms:
        for ctrl in cfg.delay_controllers:
            for learning in cfg.delay_learning:
                s = RunSettings(task="task1", controller=ctrl, learning=learning,
                                delay_ms=delay, filter_kf=cfg.delay_filter_kf, duration=sdur)
                out.append(("delay", f"delay/{delay:g}ms-{ctrl}-{learning}", s))
    for kf in cfg.filter_kfs:
        s = RunSettings(task="task1", delay_ms=cfg.filter_delay_ms, filter_kf=kf, duration=sdur)
        out.append(("filter", f"filter/{cfg.filter_delay_ms:g}ms-kf-{_kf_label(kf)}", s))
    for kf in cfg.filter_nodelay_kfs:
        s = RunSettings(task="task1", filter_kf=kf, duration=sdur)
        out.append(("filter-nodelay", f"filter/0ms-kf-{_kf_label(kf)}", s))
    if cfg.exploration:
        for spec in EXPLORATION_TASKS:
            s = RunSettings(task=spec.name)
            out.append(("exploration", f"exploration/{spec.name}", s))
    for ctrl, n in cfg.montecarlo_runs:
        for task in cfg.montecarlo_tasks:
            for seed in range(n):
                s = RunSettings(task=task, controller=ctrl, seed=seed,
                                start_noise=cfg.start_noise, duration=dur)
                out.append(("montecarlo", f"montecarlo/{task}-{ctrl}-seed{seed}", s))
    if cfg.ode_tracking:
        for group, name, s in list(out):
            if group == "tracking" and not (cfg.ode_only_none and s.learning != "none"):
                out.append(("ode", name.replace("tracking/", "ode/", 1),
                            replace(s, backend="ode")))
    if cfg.robustness:
        out.append(("robustness", "robustness/task1-measurement-noise",
                    RunSettings(task="task1", measurement_noise=cfg.measurement_noise,
                                duration=dur)))
        out.append(("robustness", "robustness/task1-mass-mismatch",
                    RunSettings(task="task1", mismatch=PlantMismatch(mass=cfg.mass_mismatch),
                                duration=dur)))
    for control_dt, estimator_dt, sim_dt in cfg.control_dt_cases:
        log_dt = max(2e-3, control_dt)  # a multiple of control_dt for every case
        s = RunSettings(task="task1", control_dt=control_dt, estimator_dt=estimator_dt,
                        sim_dt=sim_dt, log_dt=log_dt, duration=dur)
        name = f"control-dt/{_ms(control_dt)}-Ts{_ms(estimator_dt)}-sim{_ms(sim_dt)}"
        out.append(("control-dt", name, s))
    for task in cfg.margin_paper_tasks:
        out.append(("margin-paper", f"margin-paper/{task}-de-ccm-none",
                    RunSettings(task=task, margin="paper", duration=dur)))
    return out


def build_experiments(config: SuiteConfig | None = None, *, quick: bool = False
                      ) -> tuple[Experiment, ...]:
    """The experiment list of ``config`` (default :data:`QUICK` if quick else :data:`FULL`).

    Entries with equal settings are merged into the first one (its name, union of groups).
    Recording: every run when ``config.record_all``, otherwise only the first.
    """
    cfg = config or (QUICK if quick else FULL)
    merged: dict[RunSettings, tuple[str, list[str]]] = {}
    names: dict[str, RunSettings] = {}
    for group, name, settings in _study_entries(cfg):
        if settings in merged:
            groups = merged[settings][1]
            if group not in groups:
                groups.append(group)
            continue
        if name in names:
            raise ValueError(f"experiment name {name!r} used for two different settings")
        names[name] = settings
        merged[settings] = (name, [group])
    return tuple(Experiment(name, settings, tuple(groups), cfg.record_all or i == 0)
                 for i, (settings, (name, groups)) in enumerate(merged.items()))


# ------------------------------------------------------------------ run records
@dataclass(frozen=True)
class RunRecord:
    """The outcome of one experiment as stored in ``index.json``.

    status: "ok" / "failed" (the run's own status), "skipped" (a required artifact is
    missing; ``reason`` names the command that makes it) or "error" (an exception without a
    summary). ``settings`` is RunSettings.to_dict(); ``summary`` the run's summary.json (or
    None); ``derived`` the metrics of :func:`derived_metrics`; ``directory`` relative to the
    results directory; wall_time_s measured around the whole run (plan load, flight, files).
    """

    name: str
    groups: tuple[str, ...]
    directory: str
    settings: dict
    status: str
    summary: dict | None = None
    derived: dict = field(default_factory=dict)
    reason: str | None = None
    wall_time_s: float = 0.0

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"unknown run status {self.status!r}; valid: {STATUSES}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["groups"] = list(self.groups)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> RunRecord:
        kw = dict(data)
        kw["groups"] = tuple(kw["groups"])
        return cls(**kw)

    def value(self, key: str, default=None):
        """A field from derived, else from summary, else ``default``."""
        if key in self.derived and self.derived[key] is not None:
            return self.derived[key]
        if self.summary is not None and self.summary.get(key) is not None:
            return self.summary[key]
        return default


def _finite(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return values[np.isfinite(values)]


def _max_or_none(values: np.ndarray) -> float | None:
    v = _finite(values)
    return float(v.max()) if v.size else None


def _mean_or_none(values: np.ndarray) -> float | None:
    v = _finite(values)
    return float(v.mean()) if v.size else None


def energy_decay_rate(t: np.ndarray, energy: np.ndarray) -> float | None:
    """The exponential rate r of a least-squares fit E ~ c e^{-2 r t} (1/s, comparable to
    lambda), over the samples with finite positive energy; None with fewer than 2."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(energy, dtype=float)
    use = np.isfinite(e) & (e > 0)
    if np.count_nonzero(use) < 2 or np.ptp(t[use]) <= 0:
        return None
    slope = np.polyfit(t[use], np.log(e[use]), 1)[0]
    return float(-slope / 2.0)


def derived_metrics(rollout, summary: dict | None = None, transient_s: float = TRANSIENT_S
                    ) -> dict:
    """Metrics computed from a rollout's arrays (units: m, N, energy units, s).

    position_error_after_transient_max_m: max ||p - p*|| for t - t0 >= transient_s (None if
    the run is shorter); energy_after_transient_mean/peak; energy_final; energy_decay_rate
    (:func:`energy_decay_rate` over the whole run); d_est_error_max_N: max over components
    of |d_est - d_true| for t - t0 >= T_s (the estimator's first sample period, from the
    summary's estimator_dt, default 2 ms); u_diff_std_after_transient_N: standard deviation
    of the commanded differential thrust u1 - u2 after the transient (N; at the log rate, so
    chatter faster than log_dt / 2 is aliased but keeps its amplitude);
    d_true_norm_max_N / d_true_norm_mean_N; simulated_s; transient_s.
    """
    n = len(rollout)
    out: dict = {"transient_s": float(transient_s), "samples": int(n)}
    if n == 0:
        return out
    t_rel = rollout.t - rollout.t[0]
    err = np.linalg.norm(rollout.x[:, :2] - rollout.x_ref[:, :2], axis=1)
    late = t_rel >= transient_s - 1e-9
    out["simulated_s"] = float(t_rel[-1])
    out["position_error_after_transient_max_m"] = _max_or_none(err[late]) if late.any() else None
    out["energy_after_transient_mean"] = _mean_or_none(rollout.energy[late]) if late.any() \
        else None
    out["energy_after_transient_peak"] = _max_or_none(rollout.energy[late]) if late.any() \
        else None
    out["energy_final"] = float(rollout.energy[-1]) if math.isfinite(rollout.energy[-1]) \
        else None
    out["energy_decay_rate"] = energy_decay_rate(t_rel, rollout.energy)
    t_s = (summary or {}).get("settings", {}).get("estimator_dt") or 2e-3
    after_first = t_rel >= float(t_s) - 1e-9
    d_err = np.abs(rollout.d_est - rollout.d_true).max(axis=1)
    out["d_est_error_max_N"] = _max_or_none(d_err[after_first]) if after_first.any() else None
    u_diff = rollout.u_cmd[:, 0] - rollout.u_cmd[:, 1]
    late_diff = _finite(u_diff[late])
    out["u_diff_std_after_transient_N"] = float(np.std(late_diff)) if late_diff.size else None
    d_norm = np.linalg.norm(rollout.d_true, axis=1)
    out["d_true_norm_max_N"] = _max_or_none(d_norm)
    out["d_true_norm_mean_N"] = _mean_or_none(d_norm)
    return out


# ------------------------------------------------------------------ artifacts
def missing_learning_cases(cases: Iterable[str]) -> dict[str, str]:
    """{learning case: reason} for the cases whose learned model cannot be loaded."""
    from .learning import LearnedModelError, load_learned_model

    missing: dict[str, str] = {}
    for case in sorted(set(cases)):
        if case == "none":
            continue
        try:
            load_learned_model(case)
        except LearnedModelError as exc:  # includes ModelArtifactMissingError
            missing[case] = (f"learned model {case!r} unavailable ({exc}); make it with "
                             f"`decm-mj train --model {case}`")
    return missing


def ensure_plan(task: str, learning: str, margin) -> dict:
    """Load or compute (and cache) the plan a run of (task, learning, margin) uses, exactly
    as :func:`decm_mj.runner.run_flight` requests it. Returns {status, hit, wall_time_s,
    reason}."""
    tic = time.perf_counter()
    try:
        # the runner's own helpers, so the plan key is exactly the one run_flight requests
        from .params import get_task
        from .plan_cache import cached_plan
        from .runner import learned_models, planner_settings

        _, planner_model, _ = learned_models(learning)
        _, _, hit = cached_plan(get_task(task), planner_model, planner_settings(margin))
        return {"status": "ok", "hit": bool(hit), "wall_time_s": time.perf_counter() - tic,
                "reason": None}
    except Exception as exc:  # recorded; the flights that need it will report it too
        return {"status": "error", "hit": False, "wall_time_s": time.perf_counter() - tic,
                "reason": f"{type(exc).__name__}: {exc}"}


def _worker_init() -> None:
    os.environ.update(WORKER_ENV)


def run_experiment(experiment: Experiment, results_dir: str | os.PathLike) -> RunRecord:
    """Fly one experiment into ``results_dir/runs/<name>`` and return its record (never
    raises for a failing flight: the exception becomes status "error" or, when the run
    wrote a summary, its summary's status with the reason)."""
    from .rollout import Rollout
    from .runner import run_and_write

    directory = Path("runs") / experiment.name
    out = Path(results_dir) / directory
    tic = time.perf_counter()
    summary, reason, status = None, None, None
    try:
        summary = run_and_write(experiment.settings, out, recording=experiment.recording)
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}"
        summary_path = out / "summary.json"
        if summary_path.exists():
            summary = json.loads(summary_path.read_text())
        else:
            status = "error"
            reason = reason + "\n" + traceback.format_exc(limit=6)
    wall = time.perf_counter() - tic
    derived: dict = {}
    if summary is not None:
        status = "ok" if summary.get("status") == "ok" else "failed"
        reason = summary.get("reason") or reason
        rollout_path = out / "rollout.npz"
        if rollout_path.exists():
            derived = derived_metrics(Rollout.load(rollout_path), summary)
    return RunRecord(name=experiment.name, groups=experiment.groups, directory=str(directory),
                     settings=experiment.settings.to_dict(), status=status, summary=summary,
                     derived=derived, reason=reason, wall_time_s=wall)


def skipped_record(experiment: Experiment, reason: str) -> RunRecord:
    return RunRecord(name=experiment.name, groups=experiment.groups,
                     directory=str(Path("runs") / experiment.name),
                     settings=experiment.settings.to_dict(), status="skipped", reason=reason)


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run", disable=not enabled or total == 0,
                dynamic_ncols=True)


#: Attempts per job when a worker process dies. Rounds 1 and 2 share a pool among the
#: unfinished jobs; from round 3 each job runs in a pool of its own, so a job that kills
#: its worker no longer takes the others down with it.
POOL_ATTEMPTS = 3


def _pool_map(fn: Callable, jobs_args: Sequence[tuple], jobs: int, desc: str,
              progress: bool, on_result: Callable | None = None,
              on_crash: Callable | None = None) -> list:
    """fn(*args) for each args tuple, in a spawned process pool of ``jobs`` workers (in this
    process when jobs == 1); results in input order.

    A worker that dies (segfault, killed) breaks the pool and every unfinished job with it:
    those are retried (see POOL_ATTEMPTS); a job that still breaks its pool gets
    ``on_crash(args, exc)`` as its result (or the exception propagates when on_crash is
    None). Callers from a script must guard their entry point with
    ``if __name__ == "__main__":`` (spawned workers import it).
    """
    results: list = [None] * len(jobs_args)
    bar = _progress(len(jobs_args), desc, progress)

    def done(i: int, result) -> None:
        results[i] = result
        if on_result:
            on_result(result, bar)
        bar.update(1)

    try:
        if jobs == 1:
            _worker_init()
            for i, args in enumerate(jobs_args):
                done(i, fn(*args))
            return results
        import multiprocessing
        from concurrent.futures.process import BrokenProcessPool

        ctx = multiprocessing.get_context("spawn")

        def run_round(indices: list[int], workers: int) -> list[tuple[int, BaseException]]:
            broken = []
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                     initializer=_worker_init) as pool:
                futures = {pool.submit(fn, *jobs_args[i]): i for i in indices}
                for future in as_completed(futures):
                    try:
                        done(futures[future], future.result())
                    except BrokenProcessPool as exc:
                        broken.append((futures[future], exc))
            return sorted(broken, key=lambda b: b[0])

        pending = list(range(len(jobs_args)))
        for attempt in range(1, POOL_ATTEMPTS + 1):
            if attempt < 3:
                broken = run_round(pending, jobs)
            else:
                broken = [b for i in pending for b in run_round([i], 1)]
            if not broken:
                break
            if attempt == POOL_ATTEMPTS:
                for i, exc in broken:
                    if on_crash is None:
                        raise exc
                    done(i, on_crash(jobs_args[i], exc))
            pending = [i for i, _ in broken]
        return results
    finally:
        bar.close()


def _crashed_record(args: tuple, exc: BaseException) -> RunRecord:
    experiment = args[0]
    return RunRecord(name=experiment.name, groups=experiment.groups,
                     directory=str(Path("runs") / experiment.name),
                     settings=experiment.settings.to_dict(), status="error",
                     reason=f"the worker process died ({type(exc).__name__}: {exc})")


def _crashed_plan(args: tuple, exc: BaseException) -> dict:
    return {"status": "error", "hit": False, "wall_time_s": 0.0,
            "reason": f"the worker process died ({type(exc).__name__}: {exc})"}


def _check_jobs(jobs: int | None) -> int:
    if jobs is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    return jobs


def _expected_cost(experiment: Experiment) -> float:
    """A sort key for scheduling (longest first): the simulated duration (s) per control
    sample rate, 12 s when the plan decides the duration."""
    s = experiment.settings
    duration = s.duration if s.duration is not None else 12.0
    return duration * (2e-4 / s.control_dt) ** 0.5


def prepare_plans(experiments: Sequence[Experiment], *, jobs: int | None = None,
                  progress: bool = True) -> list[dict]:
    """Load or compute every plan the runnable experiments need, one job per distinct
    (task, learning, margin), so that parallel flights never plan the same trajectory at
    the same time. Returns one dict per plan (:func:`ensure_plan` plus task, learning,
    margin)."""
    jobs = _check_jobs(jobs)
    os.environ.update(WORKER_ENV)
    missing = missing_learning_cases(e.settings.learning for e in experiments)
    plans = sorted({(e.settings.task, e.settings.learning, e.settings.margin)
                    for e in experiments if e.settings.learning not in missing}, key=str)
    results = _pool_map(ensure_plan, plans, min(jobs, max(1, len(plans))), "plans", progress,
                        on_crash=_crashed_plan)
    return [{"task": t, "learning": lc, "margin": m, **r}
            for (t, lc, m), r in zip(plans, results, strict=True)]


def run_experiments(experiments: Sequence[Experiment], results_dir: str | os.PathLike, *,
                    jobs: int | None = None, progress: bool = True, prepare: bool = True
                    ) -> list[RunRecord]:
    """Run every experiment (after :func:`prepare_plans` unless ``prepare`` is False) and
    return the records in list order. Experiments needing an unavailable learned model are
    "skipped" (the reason names the command that makes it)."""
    jobs = _check_jobs(jobs)
    os.environ.update(WORKER_ENV)  # inherited by the spawned workers
    results_dir = Path(results_dir)
    if prepare:
        prepare_plans(experiments, jobs=jobs, progress=progress)
    missing = missing_learning_cases(e.settings.learning for e in experiments)
    runnable = [e for e in experiments if e.settings.learning not in missing]
    order = sorted(range(len(runnable)), key=lambda i: -_expected_cost(runnable[i]))

    def note(record: RunRecord, bar) -> None:
        bar.set_postfix_str(f"{record.name}: {record.status}", refresh=False)

    args = [(runnable[i], str(results_dir)) for i in order]
    done = _pool_map(run_experiment, args, jobs, "flights", progress, note,
                     on_crash=_crashed_record)
    by_name = {r.name: r for r in done}
    return [by_name[e.name] if e.name in by_name
            else skipped_record(e, missing[e.settings.learning]) for e in experiments]


def save_index(records: Sequence[RunRecord], path: str | os.PathLike, meta: dict) -> Path:
    """Write ``index.json``: {meta, runs: [record, ...]}."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"meta": meta, "runs": [r.to_dict() for r in records]}
    path.write_text(json.dumps(data, indent=1, default=_json_default))
    return path


def load_index(path: str | os.PathLike) -> tuple[dict, list[RunRecord]]:
    data = json.loads(Path(path).read_text())
    return data["meta"], [RunRecord.from_dict(r) for r in data["runs"]]


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


# ------------------------------------------------------------------ the command
def paper_command(out_dir: str | os.PathLike = "results", quick: bool = False,
                  jobs: int | None = None, *, config: SuiteConfig | None = None,
                  progress: bool = True) -> int:
    """``decm-mj paper``: run the suite, write figures, tables, claims and README.md.

    Returns 0, or 1 if a run raised without writing a summary (status "error") or a claim's
    computation failed (a claim that is "not reproduced" is a finding, not a failure).
    The workers are spawned processes: a script calling this must guard its entry point with
    ``if __name__ == "__main__":``.
    """
    from .claims import check_claims
    from .metric import load_metric
    from .results_report import write_report

    tic = time.perf_counter()
    jobs = _check_jobs(jobs)
    cfg = config or (QUICK if quick else FULL)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    experiments = build_experiments(cfg)
    print(f"decm-mj paper ({cfg.name}): {len(experiments)} runs on {jobs} worker(s) -> "
          f"{out.resolve()}", flush=True)
    plans = prepare_plans(experiments, jobs=jobs, progress=progress)
    plans_wall = time.perf_counter() - tic
    records = run_experiments(experiments, out, jobs=jobs, progress=progress, prepare=False)
    runs_wall = time.perf_counter() - tic
    claims = check_claims(records)
    meta = {"suite": cfg.name, "jobs": jobs, "cpu_count": os.cpu_count(),
            "runs_wall_time_s": runs_wall, "plans_wall_time_s": plans_wall, "plans": plans,
            "config": asdict(cfg),
            "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(time.time() - runs_wall))}
    save_index(records, out / "index.json", meta)
    rate = load_metric().rate
    total_wall = write_report(out, records, claims, meta, rate=rate, started_at=tic)
    meta["total_wall_time_s"] = total_wall
    save_index(records, out / "index.json", meta)
    counts = {s: sum(r.status == s for r in records) for s in STATUSES}
    print(f"runs: {counts['ok']} ok, {counts['failed']} failed, {counts['skipped']} skipped, "
          f"{counts['error']} error")
    for c in claims:
        print(f"  [{c.verdict:>16s}] {c.claim_id}: {c.text}")
    print(f"total wall time {total_wall:.1f} s ({total_wall / 60:.1f} min); "
          f"see {out / 'README.md'}")
    failed_claims = [c for c in claims if c.verdict == "error"]
    errors = [r for r in records if r.status == "error"]
    for r in errors:
        print(f"error in run {r.name}: {r.reason}")
    for c in failed_claims:
        print(f"error computing claim {c.claim_id}: {c.numbers}")
    return 1 if (failed_claims or errors) else 0


def rebuild_report(results_dir: str | os.PathLike) -> list:
    """Recompute derived metrics, claims, figures, tables and README.md of an existing
    results directory from its index.json and rollouts (no flight is re-run). Returns the
    claim results."""
    from dataclasses import replace as dc_replace

    from .claims import check_claims
    from .metric import load_metric
    from .results_report import write_report
    from .rollout import Rollout

    root = Path(results_dir)
    meta, records = load_index(root / "index.json")
    fresh = []
    for r in records:
        path = root / r.directory / "rollout.npz"
        if r.status in ("ok", "failed") and path.exists():
            r = dc_replace(r, derived=derived_metrics(Rollout.load(path), r.summary))
        fresh.append(r)
    claims = check_claims(fresh)
    save_index(fresh, root / "index.json", meta)
    write_report(root, fresh, claims, meta, rate=load_metric().rate, started_at=None,
                 total_wall_s=meta.get("total_wall_time_s"))
    return claims


__all__ = [
    "FULL", "QUICK", "STATUSES", "TRANSIENT_S", "Experiment", "RunRecord", "SuiteConfig",
    "build_experiments", "derived_metrics", "energy_decay_rate", "ensure_plan", "load_index",
    "missing_learning_cases", "paper_command", "prepare_plans", "rebuild_report", "run_experiment",
    "run_experiments",
    "save_index", "skipped_record",
]
