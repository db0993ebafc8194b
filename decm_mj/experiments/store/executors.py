"""Where a store's flights run: in this process, a local process pool (default) or Ray.

An executor (:class:`InlineExecutor`, :class:`PoolExecutor`, :class:`RayExecutor`) is what
the driver (:mod:`~decm_mj.experiments.store.driver`) hands its work to, inside a ``with``
block (Ray is joined on entry, before any planning, and left on exit):

* ``fly(jobs, on_result)``: the flights, a list of ``(index, Flight, record mode)``; the
  executor calls ``on_result(index, result)`` in the driver as each flight finishes (the
  result of :func:`~decm_mj.experiments.store.worker.fly_job`: summary, files as bytes), so
  the driver writes every finished flight at once and an interrupted store keeps them. An
  executor that flies a whole list at once (a batch of flights on one simulator) implements
  ``fly`` alone and reports each flight's result the same way;
* ``run(fn, jobs, on_result, crashed)``: other jobs ``(key, args)`` for ``fn`` (the plans,
  :mod:`~decm_mj.experiments.store.plans`), on the driver's machine;
* ``workers``: how many flights run at once (the memory estimate's concurrency);
  ``flight_progress``: the flights show their own progress bars (in this process).

The functions underneath take jobs ``(key, args)`` for a job function (by default
:func:`~decm_mj.experiments.store.worker.fly_job`) and call ``on_result(key, result)``:

* :func:`run_inline`: the jobs one after another in this process (``decm-mj demo``: the
  flight's own progress bar, and Ctrl-C ends the flight at its next control sample).

* :func:`run_local`: ``jobs`` spawned worker processes with
  :data:`WORKER_ENV` (one thread per BLAS / numba pool);
  workers ignore SIGINT, so Ctrl-C reaches the driver only, which terminates its own
  workers and re-raises KeyboardInterrupt. A worker that dies breaks the pool: the
  unfinished jobs are retried in a new pool, those caught beside others one at a time, and
  a job that breaks :data:`ATTEMPTS` pools while alone in flight gets a crashed result (a
  job that happened to run beside a dying one is never blamed for it).
* :func:`run_ray`: ``--ray local`` starts a local Ray instance (stopped at the end),
  ``--ray auto`` or ``--ray HOST:PORT`` joins a running cluster (``ray start --head`` on the
  head node, ``ray start --address=HEAD:6379`` on the others). Every task gets
  WORKER_ENV through the job's runtime environment; an unreachable address is a
  :class:`RayUnavailable` error within :data:`RAY_CONNECT_TIMEOUT_S`.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import threading
from collections import Counter, deque
from collections.abc import Callable, Sequence

from decm_mj.experiments.store.batches import (
    NO_BATCHES,
    BatchOptions,
    fly_work,
    plan_work,
    split_work,
)
from decm_mj.experiments.store.worker import crashed_result, fly_job
from decm_mj.simulation.interrupt import interrupt_requested

#: Environment of every worker process (one thread per BLAS / numba pool).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}

#: Pool breaks a flight may be caught in before it gets a crashed result.
ATTEMPTS = 3
#: Seconds within which joining a Ray cluster succeeds or fails.
RAY_CONNECT_TIMEOUT_S = 25.0

Job = tuple[object, tuple]
OnResult = Callable[[object, dict], None]
#: The result of a job whose worker died (the exception in, a result out).
OnCrash = Callable[[BaseException], dict]
#: The smaller jobs that replace a job whose worker died (None: the job itself again).
OnSplit = Callable[[object, tuple], "list[Job] | None"]


class RayUnavailable(ConnectionError):
    """Ray cannot be used: not installed, or the cluster cannot be reached (one line)."""


def worker_env() -> dict[str, str]:
    """WORKER_ENV plus the driver's PYTHONPATH (a plugin on it is importable by every Ray
    worker of this machine; on other nodes the plugin must be installed, or be on the same
    path there)."""
    env = dict(WORKER_ENV)
    if os.environ.get("PYTHONPATH"):
        env["PYTHONPATH"] = os.environ["PYTHONPATH"]
    return env


#: What the driver sets in its own environment for its spawned workers to inherit: the BLAS
#: pools' sizes, read when a library loads, so the running driver is not affected. numba's
#: pool size is not among them: numba re-reads NUMBA_NUM_THREADS at every compilation and
#: refuses a new value once its threads run, so changing it in a process that may have run
#: a parallel kernel breaks its next compilation. Workers set it in their initializer.
INHERITED_ENV = {k: v for k, v in WORKER_ENV.items() if k != "NUMBA_NUM_THREADS"}


def _local_worker_init() -> None:
    from decm_mj.experiments.store.worker_process import die_with_parent

    os.environ.update(WORKER_ENV)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported while the initializer was unpickled: no thread yet
        numba.core.config.reload_config()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()  # a plan worker ends with the driver (kill -9 included)


def _terminate(pool) -> None:
    for process in list(getattr(pool, "_processes", {}).values()):
        if process.is_alive():
            process.terminate()
    for process in list(getattr(pool, "_processes", {}).values()):
        process.join(timeout=5)


def run_inline(jobs: Sequence[Job], on_result: OnResult, fn: Callable = fly_job) -> None:
    """Run the jobs in this process, in order (its environment is left as it is); after
    Ctrl-C (the flag of :mod:`decm_mj.simulation.interrupt`) no further job starts
    (KeyboardInterrupt)."""
    for key, args in jobs:
        if interrupt_requested():
            raise KeyboardInterrupt
        on_result(key, fn(*args))


def run_local(jobs: Sequence[Job], workers: int, on_result: OnResult, fn: Callable = fly_job,
              crashed: OnCrash = crashed_result, split: OnSplit | None = None) -> None:
    """Run the jobs ``fn(*args)`` in ``workers`` spawned processes (see the module
    docstring). A pool break takes down every job in flight and does not say whose process
    died, so the jobs caught in a break beside others are suspects: each flies again alone
    (nothing else in flight), and only a break with one job in flight counts against it;
    after :data:`ATTEMPTS` such breaks it gets ``crashed(exc)``. A job that
    ``split(key, args)`` cuts into smaller jobs (a batch of flights) is replaced by them,
    suspects each, at its first break."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    os.environ.update(INHERITED_ENV)  # inherited by the spawned workers
    ctx = multiprocessing.get_context("spawn")
    pending: deque[Job] = deque(jobs)
    breaks: Counter = Counter()
    suspects: set = set()  # keys caught in a break beside other jobs: they fly alone

    def requeue(key, args, exc: BaseException, alone: bool) -> None:
        parts = None if split is None else split(key, args)
        if parts:  # a batch caught in a break: its flights again, one job each
            suspects.update(part_key for part_key, _ in parts)
            pending.extendleft(reversed(parts))
            return
        if alone:  # its process broke the pool with nothing else in flight
            breaks[key] += 1
            if breaks[key] >= ATTEMPTS:
                on_result(key, crashed(exc))
                return
        suspects.add(key)
        pending.appendleft((key, args))

    while pending:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                   initializer=_local_worker_init)
        futures: dict = {}
        broken: BaseException | None = None
        try:
            while (pending or futures) and broken is None:
                while (pending and len(futures) < 2 * workers
                       and not any(k in suspects for k, _ in futures.values())
                       and not (futures and pending[0][0] in suspects)):
                    key, args = pending.popleft()
                    futures[pool.submit(fn, *args)] = (key, args)
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                alone = len(futures) == 1
                for future in done:
                    key, args = futures.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool as exc:
                        broken = exc
                        requeue(key, args, exc, alone)
                    else:
                        suspects.discard(key)
                        on_result(key, result)
            if broken is not None:  # the rest of the in-flight jobs went down with the pool
                for key, args in futures.values():
                    requeue(key, args, broken, False)
        except BaseException:
            _terminate(pool)
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def _ray():
    try:
        import ray
    except ImportError as exc:  # pinned with the project; a stripped install lacks it
        raise RayUnavailable(f"Ray is not installed ({exc}); pip install ray") from None
    return ray


def _check_reachable(address: str) -> None:
    text = address.removeprefix("ray://")
    host, _, port = text.rpartition(":")
    if not host:
        host, port = text, "10001" if address.startswith("ray://") else "6379"
    try:
        port_number = int(port)
    except ValueError:
        raise RayUnavailable(f"bad Ray address {address!r} (expected HOST:PORT, auto or "
                             f"local)") from None
    try:
        with socket.create_connection((host, port_number), timeout=5.0):
            pass
    except OSError as exc:
        raise RayUnavailable(f"cannot reach the Ray cluster at {address} ({exc}); start it "
                             f"with `ray start --head` or pass --ray local") from None


def connect_ray(address: str, num_cpus: int | None = None) -> bool:
    """Start (``local``) or join (``auto`` / an address) Ray; True when this call started a
    local instance (the caller shuts it down)."""
    ray = _ray()
    runtime_env = {"env_vars": worker_env()}
    if ray.is_initialized():
        return False
    if address == "local":
        # Ray renices its workers by +15 by default: on a shared machine they would then
        # starve behind every other process, so the local instance's workers keep the
        # driver's priority, like the pool's
        ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                 runtime_env=runtime_env, log_to_driver=False, configure_logging=False,
                 _system_config={"worker_niceness": 0})
        return True
    if address != "auto":
        _check_reachable(address)
    outcome: dict = {}

    def join() -> None:
        # ray.init off the main thread warns that it cannot set its SIGTERM handler: the
        # driver keeps its own, so the warning is noise
        quiet = logging.getLogger("ray._private.worker")
        level = quiet.level
        quiet.setLevel(logging.ERROR)
        try:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=False,
                     configure_logging=False)
            outcome["ok"] = True
        except Exception as exc:
            outcome["error"] = exc
        finally:
            quiet.setLevel(level)

    thread = threading.Thread(target=join, daemon=True)
    thread.start()
    thread.join(RAY_CONNECT_TIMEOUT_S)
    if "ok" in outcome:
        return False
    reason = outcome.get("error") or f"no answer within {RAY_CONNECT_TIMEOUT_S:.0f} s"
    first = str(reason).strip().splitlines()[0] if str(reason).strip() else type(reason).__name__
    raise RayUnavailable(f"cannot join the Ray cluster at {address}: {first}")


def shutdown_ray() -> None:
    """Stop the Ray instance this process started (or leave the cluster it joined)."""
    _ray().shutdown()


def run_ray(jobs: Sequence[Job], address: str, on_result: OnResult, *,
            num_cpus: int | None = None, plan_files: dict | None = None,
            fn: Callable = fly_job, crashed: OnCrash = crashed_result,
            split: OnSplit | None = None, cpus: Callable[[tuple], int] | None = None) -> None:
    """Run the jobs ``fn(*args, plan_files)`` as Ray tasks (``cpus(args)`` CPUs each, one
    by default); ``plan_files`` (the driver's plans, bytes) go to every task once through
    the object store. A task whose worker died is retried up to :data:`ATTEMPTS` times,
    then gets ``crashed(exc)``; a job that ``split(key, args)`` cuts into smaller jobs (a
    batch of flights) is not retried but replaced by them."""
    ray = _ray()
    started = connect_ray(address, num_cpus)
    in_flight: dict = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=ATTEMPTS - 1)(fn)
        plans_ref = ray.put(plan_files or {})
        limit = max(2, 2 * int(ray.cluster_resources().get("CPU", 1)))
        pending: deque[Job] = deque(jobs)
        while pending or in_flight:
            while pending and len(in_flight) < limit:
                key, args = pending.popleft()
                options = {}
                if split is not None and split(key, args):
                    options["max_retries"] = 0
                if cpus is not None:
                    options["num_cpus"] = cpus(args)
                task = remote.options(**options) if options else remote
                in_flight[task.remote(*args, plans_ref)] = (key, args)
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in ready:
                key, args = in_flight.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a task whose worker died
                    parts = None if split is None else split(key, args)
                    if parts:
                        pending.extendleft(reversed(parts))
                        continue
                    result = crashed(exc)
                on_result(key, result)
    except BaseException:
        for ref in in_flight:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


#: One flight for an executor: (its index in the driver's list, the Flight, its record mode).
FlightJob = tuple[int, object, str]


def _flight_jobs(jobs: Sequence[FlightJob]) -> list[Job]:
    return [(i, (flight, record)) for i, flight, record in jobs]


def _per_flight(on_result: OnResult) -> OnResult:
    """on_result of a work (:mod:`~decm_mj.experiments.store.batches`): one call per flight
    (a crashed work's one result for each of its flights)."""
    def deliver(key: tuple[int, ...], result) -> None:
        if isinstance(result, dict):
            for i in key:
                on_result(i, result)
        else:
            for i, r in result:
                on_result(i, r)
    return deliver


def _work_cpus(args) -> int:
    batch, threads = args
    return threads if len(batch) > 1 else 1


class InlineExecutor:
    """Every job in this process, one after another (``decm-mj demo``: each flight's own
    progress bar, and Ctrl-C ends the flight at its next control sample); ``batch``: the
    flights that can share a batch fly in batches
    (:class:`~decm_mj.experiments.store.batches.BatchOptions`; default: none)."""

    workers = 1
    label = "this process"
    #: the flights show their own progress bars (the driver shows none)
    flight_progress = True

    def __init__(self, batch: BatchOptions = NO_BATCHES) -> None:
        self.batch = batch
        self.label = self._label("this process")

    def __enter__(self) -> InlineExecutor:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def _label(self, base: str) -> str:
        if not self.batch.enabled:
            return base
        return (f"{base}, batches of up to {self.batch.size} flights "
                f"({self.batch.threads} thread(s) each)")

    def run(self, fn: Callable, jobs: Sequence[Job], on_result: OnResult,
            crashed: OnCrash = crashed_result) -> None:
        run_inline(jobs, on_result, fn=fn)

    def fly(self, jobs: Sequence[FlightJob], on_result: OnResult) -> None:
        if not self.batch.enabled:
            self.run(fly_job, _flight_jobs(jobs), on_result)
            return
        run_inline(plan_work(jobs, self.batch, self.workers), _per_flight(on_result),
                   fn=fly_work)


class PoolExecutor(InlineExecutor):
    """``workers`` local processes: the plans on a spawned pool (:func:`run_local`; one
    worker: in this process), the flights each isolated in a worker process of its own
    (:func:`~decm_mj.experiments.store.isolated.run_isolated`) with the wall-clock limit
    ``flight_timeout_s`` per flight (None: :func:`~decm_mj.experiments.store.isolated.
    flight_time_limit` of each flight). With ``batch``, each worker gets a batch of flights
    at a time on the spawned pool (not isolated; a batch whose worker dies flies again one
    flight per job)."""

    flight_progress = False

    def __init__(self, workers: int, batch: BatchOptions = NO_BATCHES,
                 flight_timeout_s: float | None = None) -> None:
        from decm_mj.experiments.store.isolated import check_time_limit

        super().__init__(batch)
        self.workers = workers
        self.flight_timeout_s = check_time_limit(flight_timeout_s)
        self.label = self._label(f"{workers} local worker(s)")

    def run(self, fn: Callable, jobs: Sequence[Job], on_result: OnResult,
            crashed: OnCrash = crashed_result) -> None:
        if self.workers == 1 and fn is not fly_job:
            run_inline(jobs, on_result, fn=fn)
        elif jobs:
            run_local(jobs, min(self.workers, len(jobs)), on_result, fn=fn, crashed=crashed)

    def fly(self, jobs: Sequence[FlightJob], on_result: OnResult) -> None:
        if not self.batch.enabled:
            from decm_mj.experiments.store.isolated import fly_isolated

            fly_isolated(_flight_jobs(jobs), min(self.workers, max(1, len(jobs))), on_result,
                         self.flight_timeout_s, env=WORKER_ENV)
            return
        works = plan_work(jobs, self.batch, self.workers)
        if works:
            run_local(works, min(self.workers, len(works)), _per_flight(on_result),
                      fn=fly_work, split=split_work)


class RayExecutor(PoolExecutor):
    """The flights as Ray tasks at ``address`` (:func:`run_ray`; ``num_cpus``: the CPUs of a
    local instance), the plans on ``workers`` local processes (plans are made on the
    driver's machine; each task gets the driver's plan files). With ``batch``, a task flies
    a batch of flights on as many CPUs as its threads (a batch whose worker dies is not
    retried: its flights fly again one per task)."""

    def __init__(self, address: str, workers: int, num_cpus: int | None = None,
                 batch: BatchOptions = NO_BATCHES) -> None:
        super().__init__(workers, batch)
        self.address, self.num_cpus, self._started = address, num_cpus, False
        self.label = self._label(f"Ray ({address})")

    def __enter__(self) -> RayExecutor:
        self._started = connect_ray(self.address, self.num_cpus)
        return self

    def __exit__(self, *exc) -> None:
        if self._started:
            shutdown_ray()
            self._started = False

    def fly(self, jobs: Sequence[FlightJob], on_result: OnResult) -> None:
        from decm_mj.experiments.store.plans import driver_plan_files

        plan_files = driver_plan_files([flight for _, flight, _ in jobs])
        if not self.batch.enabled:
            run_ray(_flight_jobs(jobs), self.address, on_result, num_cpus=self.num_cpus,
                    plan_files=plan_files)
            return
        run_ray(plan_work(jobs, self.batch, self._ray_workers()), self.address,
                _per_flight(on_result), num_cpus=self.num_cpus, plan_files=plan_files,
                fn=fly_work, split=split_work, cpus=_work_cpus)

    def _ray_workers(self) -> int:
        """How many batches fly at once: the cluster's CPUs over the threads per batch."""
        import ray

        return max(1, int(ray.cluster_resources().get("CPU", 1)) // self.batch.threads)


def executor_for(workers: int, ray: str | None = None, *, inline: bool = False,
                 num_cpus: int | None = None, batch: BatchOptions = NO_BATCHES,
                 flight_timeout_s: float | None = None):
    """The executor of the commands' flags: this process (``inline``), Ray at ``ray``, or
    ``workers`` local processes; ``batch``: how flights are batched (default: not);
    ``flight_timeout_s``: the local pool's wall-clock limit per flight."""
    if inline:
        return InlineExecutor(batch)
    if ray is not None:
        return RayExecutor(ray, workers, num_cpus, batch)
    return PoolExecutor(workers, batch, flight_timeout_s)


__all__ = ["ATTEMPTS", "RAY_CONNECT_TIMEOUT_S", "WORKER_ENV", "FlightJob", "InlineExecutor",
           "PoolExecutor", "RayExecutor", "RayUnavailable", "connect_ray", "executor_for",
           "run_inline", "run_local", "run_ray", "shutdown_ray"]
