"""Running the suite: plans first, then the flights in a pool of spawned worker processes.

:func:`run_experiments` computes the plans missing from the cache first
(:func:`prepare_plans`, one job per distinct plan, so parallel flights never plan the same
trajectory twice), then flies the experiments on the campaign engine's executors (a pool of
spawned workers, one thread per BLAS / numba pool, :data:`WORKER_ENV`; or Ray) with a tqdm
progress bar. The workers return each flight's files and this process writes
summary.json, rollout.npz (and recording.rrd) with a manifest into its directory; a flight
that ended early (record status "failed": its summary's verdict is crashed, flipped,
diverged, controller_failed or error) is a result. Experiments that need a learned model
that does not exist yet are recorded as "skipped" with the command that makes it.

Resuming: a flight already finished in its folder with the same settings is not flown
again. Ctrl-C (the flag of :mod:`decm_mj.simulation.interrupt`, or a KeyboardInterrupt)
stops the executor after the flights in progress; the unflown experiments get status
"interrupted".
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from decm_mj.experiments.campaign.executors import WORKER_ENV
from decm_mj.experiments.flight import (
    RunSettings,
    learned_models,
    planner_settings,
    run_and_write,
)
from decm_mj.experiments.outputs import finished_flight, read_manifest, write_manifest
from decm_mj.experiments.records import RunRecord, derived_metrics
from decm_mj.experiments.suite import Experiment
from decm_mj.fileio import json_default
from decm_mj.params import DEFAULT_TIME_STEPS, get_task
from decm_mj.simulation.interrupt import install_handler, interrupt_requested
from decm_mj.simulation.rollout import Rollout


# ------------------------------------------------------------------ artifacts
def missing_learning_cases(cases: Iterable[str]) -> dict[str, str]:
    """{learning case: reason} for the cases whose learned model cannot be loaded."""
    from decm_mj.learning import LearnedModelError, load_learned_model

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
    as :func:`decm_mj.experiments.flight.run_flight` requests it. Returns {status, hit,
    wall_time_s, reason}."""
    tic = time.perf_counter()
    try:
        # the flight's own helpers, so the plan key is exactly the one run_flight requests
        from decm_mj.planning.cache import cached_plan

        _, planner_model, _ = learned_models(learning)
        _, _, hit = cached_plan(get_task(task), planner_model, planner_settings(margin))
        return {"status": "ok", "hit": bool(hit), "wall_time_s": time.perf_counter() - tic,
                "reason": None}
    except Exception as exc:  # recorded; the flights that need it will report it too
        return {"status": "error", "hit": False, "wall_time_s": time.perf_counter() - tic,
                "reason": f"{type(exc).__name__}: {exc}"}


def _worker_init() -> None:
    os.environ.update(WORKER_ENV)
    install_handler()  # Ctrl-C ends the worker's flight at its next control sample


def run_experiment(experiment: Experiment, results_dir: str | os.PathLike) -> RunRecord:
    """Fly one experiment into ``results_dir/runs/<name>`` and return its record (never
    raises for a failing flight: the exception becomes status "error" or, when the run
    wrote a summary, its summary's status with the reason).

    Resuming: a flight already finished in that folder (:func:`finished_flight`) is not
    flown again, its record is rebuilt from its files; after Ctrl-C no flight starts (status
    "interrupted")."""
    directory = Path("runs") / experiment.name
    out = Path(results_dir) / directory
    tic = time.perf_counter()
    summary, reason, status = None, None, None
    done = finished_flight(out)
    if done is not None and (read_manifest(out) or {}).get("settings") != json.loads(
            json.dumps(experiment.settings.to_dict(), default=json_default)):
        done = None  # another experiment's flight: fly this one (it replaces it)
    if done is None and interrupt_requested():
        return RunRecord(name=experiment.name, groups=experiment.groups,
                         directory=str(directory), settings=experiment.settings.to_dict(),
                         status="interrupted", reason="not flown: interrupted (Ctrl-C)")
    try:
        if done is not None:
            summary = done
        else:
            summary = run_and_write(experiment.settings, out, recording=experiment.recording,
                                    overwrite=True, written_by="decm-mj paper")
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
        status = summary.get("status")
        status = status if status in ("ok", "interrupted") else "failed"
        reason = summary.get("reason") or reason
        rollout_path = out / "rollout.npz"
        if rollout_path.exists():
            derived = derived_metrics(Rollout.load(rollout_path), summary)
    return RunRecord(name=experiment.name, groups=experiment.groups, directory=str(directory),
                     settings=experiment.settings.to_dict(), status=status, summary=summary,
                     derived=derived, reason=reason, wall_time_s=wall)


def skipped_record(experiment: Experiment, reason: str) -> RunRecord:
    """The record of an experiment that was not flown (``reason`` says why)."""
    return RunRecord(name=experiment.name, groups=experiment.groups,
                     directory=str(Path("runs") / experiment.name),
                     settings=experiment.settings.to_dict(), status="skipped", reason=reason)


def _progress(total: int, desc: str, enabled: bool):
    from decm_mj.simulation.progress import NullProgress, progress_bar

    bar = progress_bar(total, desc=desc, unit="run", enabled=enabled, dynamic_ncols=True)
    return NullProgress() if bar is None else bar


#: Attempts per job when a worker process dies. Rounds 1 and 2 share a pool among the
#: unfinished jobs; from round 3 each job runs in a pool of its own, so a job that kills
#: its worker no longer takes the others down with it.
POOL_ATTEMPTS = 3


def _pool_map(fn: Callable, jobs_args: Sequence[tuple], jobs: int, desc: str,
              progress: bool, on_result: Callable | None = None,
              on_crash: Callable | None = None, on_cancel: Callable | None = None) -> list:
    """fn(*args) for each args tuple, in a spawned process pool of ``jobs`` workers (in this
    process when jobs == 1); results in input order.

    A worker that dies (segfault, killed) breaks the pool and every unfinished job with it:
    those are retried (see POOL_ATTEMPTS); a job that still breaks its pool gets
    ``on_crash(args, exc)`` as its result (or the exception propagates when on_crash is
    None). After Ctrl-C no queued job starts: each gets ``on_cancel(args)`` as its result
    (default: ``fn(*args)`` in this process, for an ``fn`` that returns at once then).
    Callers from a script must guard their entry point with ``if __name__ == "__main__":``
    (spawned workers import it).
    """
    results: list = [None] * len(jobs_args)
    bar = _progress(len(jobs_args), desc, progress)
    on_cancel = on_cancel or (lambda args: fn(*args))

    def done(i: int, result) -> None:
        results[i] = result
        if on_result:
            on_result(result, bar)
        bar.update(1)

    try:
        if jobs == 1:
            os.environ.update(WORKER_ENV)
            for i, args in enumerate(jobs_args):
                done(i, fn(*args))  # after Ctrl-C, fn returns at once (see run_experiment)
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
                    if interrupt_requested():  # Ctrl-C: start no queued job
                        for f in futures:
                            f.cancel()
                    if future.cancelled():
                        done(futures[future], on_cancel(jobs_args[futures[future]]))
                        continue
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


def _crashed_plan(args: tuple, exc: BaseException) -> dict:
    return {"status": "error", "hit": False, "wall_time_s": 0.0,
            "reason": f"the worker process died ({type(exc).__name__}: {exc})"}


def _cancelled_plan(args: tuple) -> dict:
    return {"status": "error", "hit": False, "wall_time_s": 0.0,
            "reason": "not planned: interrupted (Ctrl-C)"}


def check_jobs(jobs: int | None) -> int:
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
    return duration * (DEFAULT_TIME_STEPS.control_dt / s.control_dt) ** 0.5


def prepare_plans(experiments: Sequence[Experiment | RunSettings], *, jobs: int | None = None,
                  progress: bool = True) -> list[dict]:
    """Load or compute every plan the runnable experiments (or run settings) need, one job
    per distinct (task, learning, margin), so that parallel flights never plan the same
    trajectory at the same time. Returns one dict per plan (:func:`ensure_plan` plus task, learning,
    margin)."""
    jobs = check_jobs(jobs)
    os.environ.update(WORKER_ENV)
    settings = [getattr(e, "settings", e) for e in experiments]
    missing = missing_learning_cases(s.learning for s in settings)
    plans = sorted({(s.task, s.learning, s.margin)
                    for s in settings if s.learning not in missing}, key=str)
    results = _pool_map(ensure_plan, plans, min(jobs, max(1, len(plans))), "plans", progress,
                        on_crash=_crashed_plan, on_cancel=_cancelled_plan)
    return [{"task": t, "learning": lc, "margin": m, **r}
            for (t, lc, m), r in zip(plans, results, strict=True)]


def store_experiment(results_dir: str | os.PathLike, experiment: Experiment, result: dict,
                     ) -> RunRecord:
    """Write a worker's result (:func:`decm_mj.experiments.campaign.flights.fly`) into
    ``results_dir/runs/<name>`` and return the experiment's record (status "ok" or "failed"
    from its summary, "error" when the flight produced none)."""
    directory = Path("runs") / experiment.name
    out = Path(results_dir) / directory
    out.mkdir(parents=True, exist_ok=True)
    files = dict(result.get("files") or {})
    for name, blob in files.items():
        if name != "summary.json":
            (out / name).write_bytes(blob)
    summary, reason = result.get("summary"), result.get("error")
    derived: dict = {}
    if summary is None:
        status = "error"
    else:
        summary = dict(summary)
        summary["recording"] = (str(out / "recording.rrd") if "recording.rrd" in files
                                else None)
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default))
        write_manifest(out, ["summary.json", *(n for n in files if n != "summary.json")],
                       "decm-mj paper", settings=_settings_json(experiment))
        status = summary.get("status")
        status = status if status in ("ok", "interrupted") else "failed"
        reason = summary.get("reason") or reason
        if "rollout.npz" in files:
            derived = derived_metrics(Rollout.load(out / "rollout.npz"), summary)
    return RunRecord(name=experiment.name, groups=experiment.groups, directory=str(directory),
                     settings=experiment.settings.to_dict(), status=status, summary=summary,
                     derived=derived, reason=reason, wall_time_s=result.get("wall_time_s") or 0.0)


def run_experiments(experiments: Sequence[Experiment], results_dir: str | os.PathLike, *,
                    jobs: int | None = None, progress: bool = True, prepare: bool = True,
                    ray: str | None = None) -> list[RunRecord]:
    """Run every experiment (after :func:`prepare_plans` unless ``prepare`` is False) and
    return the records in list order. Experiments needing an unavailable learned model are
    "skipped" (the reason names the command that makes it).

    The flights run on the campaign engine's executors
    (:mod:`decm_mj.experiments.campaign.executors`): ``jobs`` local worker processes, or Ray
    when ``ray`` is "local", "auto" or a cluster address (then ``jobs`` is the CPU count of a
    local instance); the workers return each flight's files and this process writes them."""
    from decm_mj.experiments.campaign.executors import run_local, run_ray
    from decm_mj.experiments.campaign.flights import ROLLOUT_ONLY, driver_plan_files

    workers = check_jobs(jobs)
    os.environ.update(WORKER_ENV)  # inherited by the spawned workers
    results_dir = Path(results_dir)
    if prepare:
        prepare_plans(experiments, jobs=workers, progress=progress)
    missing = missing_learning_cases(e.settings.learning for e in experiments)
    runnable = [e for e in experiments if e.settings.learning not in missing]
    order = sorted(range(len(runnable)), key=lambda i: -_expected_cost(runnable[i]))
    by_name: dict[str, RunRecord] = {}
    todo = []
    for i in order:  # resume: a flight finished with the same settings is not flown again
        record = resumed_record(results_dir, runnable[i])
        if record is None:
            todo.append(i)
        else:
            by_name[record.name] = record
    bar = _progress(len(todo), "flights", progress)

    def on_result(i: int, result: dict) -> None:
        record = store_experiment(results_dir, runnable[i], result)
        by_name[record.name] = record
        bar.set_postfix_str(f"{record.name}: {record.status}", refresh=False)
        bar.update(1)
        if interrupt_requested():  # Ctrl-C: stop the executor (it keeps what finished)
            raise KeyboardInterrupt

    jobs_ = [(i, (runnable[i].settings.to_dict(), "all" if runnable[i].recording
                  else ROLLOUT_ONLY)) for i in todo]
    try:
        if not jobs_ or interrupt_requested():
            pass
        elif ray is None:
            run_local(jobs_, max(1, min(workers, len(jobs_))), on_result)
        else:
            run_ray(jobs_, ray, on_result, num_cpus=jobs,
                    plan_files=driver_plan_files([e.settings for e in runnable]))
    except KeyboardInterrupt:
        if not interrupt_requested():
            raise  # a Ctrl-C outside the deferred-interrupt scope: the caller decides
    finally:
        bar.close()

    def record_of(e: Experiment) -> RunRecord:
        if e.name in by_name:
            return by_name[e.name]
        if e.settings.learning in missing:
            return skipped_record(e, missing[e.settings.learning])
        return RunRecord(name=e.name, groups=e.groups, directory=str(Path("runs") / e.name),
                         settings=e.settings.to_dict(), status="interrupted",
                         reason="not flown: interrupted (Ctrl-C)")

    return [record_of(e) for e in experiments]


def _settings_json(experiment: Experiment) -> dict:
    return json.loads(json.dumps(experiment.settings.to_dict(), default=json_default))


def resumed_record(results_dir: str | os.PathLike, experiment: Experiment) -> RunRecord | None:
    """The record of ``experiment`` rebuilt from its folder when a flight with the same
    settings finished there (its manifest and files complete), else None."""
    directory = Path("runs") / experiment.name
    out = Path(results_dir) / directory
    summary = finished_flight(out)
    if summary is None or (read_manifest(out) or {}).get("settings") != _settings_json(
            experiment):
        return None
    status = summary.get("status")
    rollout_path = out / "rollout.npz"
    derived = (derived_metrics(Rollout.load(rollout_path), summary)
               if rollout_path.exists() else {})
    return RunRecord(name=experiment.name, groups=experiment.groups, directory=str(directory),
                     settings=experiment.settings.to_dict(),
                     status=status if status in ("ok", "interrupted") else "failed",
                     summary=summary, derived=derived, reason=summary.get("reason"),
                     wall_time_s=0.0)


__all__ = ["POOL_ATTEMPTS", "WORKER_ENV", "check_jobs", "ensure_plan", "missing_learning_cases",
           "prepare_plans", "resumed_record", "run_experiment", "run_experiments",
           "skipped_record", "store_experiment"]
