"""The worker's jobs: fly one resolved flight, or make one plan, and return the result as
plain data (a process of the local pool, a Ray task, or the driver itself).

:func:`fly_job` returns the flight's summary and its files as bytes
(:func:`decm_mj.experiments.flight_files.flight_files`: nothing is written on the worker),
so the driver alone writes the store and no shared file system is needed. A Ray worker on
another machine gets the driver's plan files (:func:`install_plans`) and never replans.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Mapping
from pathlib import Path

from decm_mj.experiments.resolve import Flight, PlanRequest
from decm_mj.experiments.store.address import code_version
from decm_mj.experiments.store.record_modes import kept_files
from decm_mj.fileio import atomic_write


def install_plans(plan_files: Mapping[str, bytes] | None) -> None:
    """Put the driver's plan files into this machine's plan cache when missing."""
    if not plan_files:
        return
    from decm_mj.planning.cache import default_cache

    cache = default_cache()
    for name, blob in plan_files.items():
        if name.endswith(".npz") and not any((Path(d) / name).is_file()
                                             for d in cache.read_dirs):
            atomic_write(Path(cache.write_dir) / name, blob)


def error_text(exc: BaseException) -> str:
    """How a result states an exception: its type, message and the last frames."""
    return f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}"


def job_result(summary: dict | None, error: str | None, files: Mapping[str, bytes],
               tic: float) -> dict:
    """A flight's result as the driver stores it (:func:`fly_job`'s keys); ``tic``: the
    job's start (``time.perf_counter()``)."""
    return {"summary": summary, "error": error, "files": dict(files),
            "code_version": code_version(), "worker": f"{socket.gethostname()}:{os.getpid()}",
            "wall_time_s": time.perf_counter() - tic}


def result_of(run, record: str, tic: float) -> dict:
    """The result of a flown flight (a RunResult): its summary and the files of its record
    mode made in memory; an exception while making them is the flight's error."""
    from decm_mj.experiments.flight_files import flight_files

    summary, error, files = None, None, {}
    try:
        if run.error is not None:
            error = f"{type(run.error).__name__}: {run.error}"
        rollout, recording = kept_files(record, run.summary.get("status"), error)
        summary, files = flight_files(run, recording=recording, rollout=rollout)
        summary["total_wall_time_s"] = time.perf_counter() - tic
    except Exception as exc:
        summary, error = None, error_text(exc)
    return job_result(summary, error, files, tic)


def fly_job(flight: Flight, record: str, plan_files: Mapping[str, bytes] | None = None
            ) -> dict:
    """Fly one flight (``record``: a RECORD_MODES value, or ROLLOUT_ONLY) and return
    {summary (dict or None), error (str or None), files {name: bytes}, code_version, worker,
    wall_time_s}. Never raises for a failing flight: an exception becomes ``error`` (with
    the summary when the flight made one). The store's driver checked the resource limits
    before any flight."""
    from decm_mj.experiments.flight import fly

    tic = time.perf_counter()
    try:
        install_plans(plan_files)
        run = fly(flight, limits=None)
    except Exception as exc:
        return job_result(None, error_text(exc), {}, tic)
    return result_of(run, record, tic)


def crashed_result(exc: BaseException) -> dict:
    """The result of a flight whose worker died or could not be reached."""
    return {"summary": None, "error": f"the worker died or failed ({type(exc).__name__}: {exc})",
            "files": {}, "code_version": None, "worker": None, "wall_time_s": None}


def plan_job(request: PlanRequest) -> dict:
    """Make (or load) the plan and the reference of ``request``
    (:meth:`~decm_mj.experiments.resolve.PlanRequest.make`); {status, hit (the plan's),
    reference_hit, wall_time_s, reason}. An exception is recorded, never raised: the flights
    that need the plan report it too."""
    from decm_mj.simulation.interrupt import interrupt_requested

    tic = time.perf_counter()
    try:
        plan = request.make(interrupted=interrupt_requested)
        return {"status": "ok", "hit": plan.hit, "reference_hit": plan.reference_hit,
                "wall_time_s": time.perf_counter() - tic, "reason": None}
    except Exception as exc:
        return {"status": "error", "hit": False, "reference_hit": False,
                "wall_time_s": time.perf_counter() - tic,
                "reason": f"{type(exc).__name__}: {exc}"}


def crashed_plan(exc: BaseException) -> dict:
    return {"status": "error", "hit": False, "reference_hit": False, "wall_time_s": 0.0,
            "reason": f"the worker process died ({type(exc).__name__}: {exc})"}


__all__ = ["crashed_plan", "crashed_result", "error_text", "fly_job", "install_plans",
           "job_result", "plan_job", "result_of"]
