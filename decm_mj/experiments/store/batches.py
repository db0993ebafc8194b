"""A store's flights in batches: which flights an executor hands to one worker together, and
the worker's job that flies them on the batched closed loop
(:mod:`decm_mj.experiments.batch_flights`).

:class:`BatchOptions` (``size`` flights per batch, ``threads`` MuJoCo batches at once in a
worker) is an option of the executor (:mod:`~decm_mj.experiments.store.executors`), never a
run setting: it enters no flight's settings, address or row. ``size`` 1 (the default) is no
batching: every flight is a job of its own (:func:`~decm_mj.experiments.store.worker.
fly_job`), today's path.

With batching, :func:`plan_work` cuts the driver's flights into *works*: the flights
:func:`~decm_mj.experiments.batch_flights.batch_obstacle` accepts, grouped by
:func:`~decm_mj.experiments.batch_flights.batch_group` (scene, clocks, motor lag, metric,
learned model) in the driver's order (longest first), in batches of at most ``size``, as
many as a multiple of the workers so that no worker idles while another flies two; every
other flight (and a group of one) is a work of one flight. A worker flies a work with
:func:`fly_work` and returns one result per flight, each the result
:func:`~decm_mj.experiments.store.worker.fly_job` returns: the driver stores, resumes,
counts and reports every flight on its own. A flight that fails its set-up (a plan that
failed, a bad file) gets its own error; when the batch as a whole raises, its flights fly
again one by one in that worker; when the worker dies, the executor flies the batch's
flights again one per job (:func:`split_work`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from decm_mj.experiments.store.worker import (
    error_text,
    fly_job,
    install_plans,
    job_result,
    result_of,
)

#: One flight for an executor: (its index in the driver's list, the Flight, its record mode).
FlightJob = tuple[int, object, str]
#: A worker's job: (the flights' indices, (their FlightJobs, the batch threads)).
Work = tuple[tuple[int, ...], tuple[list[FlightJob], int]]


@dataclass(frozen=True)
class BatchOptions:
    """How an executor batches a store's flights: at most ``size`` flights per batch (1:
    no batching) and ``threads`` MuJoCo batches flown at once inside one worker (each on a
    thread of its own)."""

    size: int = 1
    threads: int = 1

    def __post_init__(self) -> None:
        for flag, value in (("--batch-size", self.size), ("--batch-threads", self.threads)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{flag} must be a whole number >= 1, got {value!r}")

    @property
    def enabled(self) -> bool:
        return self.size > 1

    def flights_at_once(self, workers: int) -> int:
        """How many flights are in memory at once on ``workers`` workers (the memory
        estimate's concurrency): a batch's flights are set up before it flies."""
        return workers * self.size


#: The end of a batched flight's ``worker`` (host:pid): it flew in a batch.
BATCHED = "(batched)"
#: No batching: every flight a job of its own.
NO_BATCHES = BatchOptions()


def _batchable(flight) -> bool:
    from decm_mj.experiments.batch_flights import batch_obstacle

    try:
        return batch_obstacle(flight) is None
    except Exception:  # not the batch's to report: the flight flies alone and says why
        return False


def plan_work(jobs: Sequence[FlightJob], options: BatchOptions, workers: int) -> list[Work]:
    """The works of the driver's flights (module docstring): the batches first, in the
    order of their first flight, then the flights that fly alone, in the driver's order."""
    from decm_mj.experiments.batch_flights import batch_group, even_chunks

    groups: dict[tuple, list[FlightJob]] = {}
    alone: list[FlightJob] = []
    for job in jobs:
        if options.enabled and _batchable(job[1]):
            groups.setdefault(batch_group(job[1]), []).append(job)
        else:
            alone.append(job)
    works: list[Work] = []
    for members in groups.values():
        if len(members) == 1:
            alone.append(members[0])
            continue
        for chunk in even_chunks(list(range(len(members))), options.size, workers):
            batch = [members[k] for k in chunk]
            works.append((tuple(j[0] for j in batch), (batch, options.threads)))
    order = {job[0]: k for k, job in enumerate(jobs)}
    alone.sort(key=lambda job: order[job[0]])
    return works + [((job[0],), ([job], options.threads)) for job in alone]


def split_work(key: tuple[int, ...], args) -> list[Work] | None:
    """The works of one flight each that replace a batch whose worker died (None for a work
    of one flight: it is retried or gets a crashed result)."""
    batch, threads = args
    if len(batch) < 2:
        return None
    return [((job[0],), ([job], threads)) for job in batch]


def fly_work(batch: Sequence[FlightJob], threads: int,
             plan_files: Mapping[str, bytes] | None = None) -> list[tuple[int, dict]]:
    """Fly a work in this worker and return [(index, result)] in its order: one flight
    through :func:`~decm_mj.experiments.store.worker.fly_job`, more as one batched job
    (:func:`fly_batch_job`)."""
    if len(batch) == 1:
        i, flight, record = batch[0]
        return [(i, fly_job(flight, record, plan_files))]
    return fly_batch_job(batch, threads, plan_files)


def fly_batch_job(batch: Sequence[FlightJob], threads: int,
                  plan_files: Mapping[str, bytes] | None = None) -> list[tuple[int, dict]]:
    """Set every flight of ``batch`` up (:func:`~decm_mj.experiments.flight.set_up`; a
    flight that fails gets its error; flights of one plan identity share the plan once it
    was loaded from the cache, as loading it again would give), fly them together
    (:func:`~decm_mj.experiments.batch_flights.fly_set_up`, ``threads`` MuJoCo batches at
    once) and return each flight's result (its files made here). A flight's
    ``total_wall_time_s`` and ``wall_time_s`` are its share of the job's wall time by
    physics steps, and its ``worker`` ends in :data:`BATCHED` when it flew in the batch.
    When the batched flight raises as a whole, each flight flies again
    alone, one after another (``fly_job``)."""
    from decm_mj.experiments.batch_flights import fly_set_up
    from decm_mj.experiments.flight import set_up
    from decm_mj.simulation import batch_loop

    tic = time.perf_counter()
    install_plans(plan_files)
    out: dict[int, dict] = {}
    setups, members = [], []
    loaded: dict[tuple, object] = {}  # plan identity -> a Plan loaded from the cache
    for i, flight, record in batch:
        try:
            setup = set_up(flight, None, warm=False,
                           plan=loaded.get(flight.plan_request.identity))
            if setup.plan.hit and setup.plan.reference_hit:  # what a load again would give
                loaded[flight.plan_request.identity] = setup.plan
            setups.append(setup)
            members.append((i, flight, record))
        except Exception as exc:
            out[i] = job_result(None, error_text(exc), {}, tic)
    try:
        runs = fly_set_up(setups, batch_size=max(1, len(setups)), threads=threads)
    except Exception:  # the batch as a whole: its flights alone, each reporting its own
        for i, flight, record in members:
            out[i] = fly_job(flight, record)
        return [(job[0], out[job[0]]) for job in batch]
    results = [result_of(run, record, tic) for run, (_, _, record) in zip(
        runs, members, strict=True)]
    _share_wall_time(results, runs, time.perf_counter() - tic)
    for result, setup in zip(results, setups, strict=True):
        if batch_loop.batch_obstacle(setup.controller, setup.config, setup.options) is None:
            result["worker"] = f"{result['worker']} {BATCHED}"
    out.update((i, r) for (i, _, _), r in zip(members, results, strict=True))
    return [(job[0], out[job[0]]) for job in batch]


def _share_wall_time(results: list[dict], runs, wall: float) -> None:
    steps = [float(r.summary.get("physics_steps") or 0) for r in runs]
    total = sum(steps) or float(len(runs))
    for result, n in zip(results, steps, strict=True):
        share = wall * (n if sum(steps) else 1.0) / total
        result["wall_time_s"] = share
        if result.get("summary") is not None:
            result["summary"]["total_wall_time_s"] = share


__all__ = ["BATCHED", "NO_BATCHES", "BatchOptions", "FlightJob", "Work", "fly_batch_job",
           "fly_work", "plan_work", "split_work"]
