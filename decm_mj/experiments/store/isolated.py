"""The local pool's flights, each isolated in a worker process of its own at a time.

:func:`run_isolated` keeps up to ``workers`` worker processes
(:mod:`~decm_mj.experiments.store.worker_process`), hands each one job at a time over its
own connection and so always knows which flight a worker is flying. What a flight does to
its process stays with that flight:

* ``sys.exit`` or a raised KeyboardInterrupt inside the flight: the job's result says so
  (status ``exited`` / ``error``), the worker goes on;
* the worker process dies (``os._exit``, a segmentation fault, the out-of-memory killer):
  the flight is flown again in a fresh process, and after :data:`ATTEMPTS` deaths its result
  has status ``worker_died`` with the exit status or signal; the other flights are not touched
  (each has its own process and connection);
* the flight runs past its wall-clock limit (``time_limit``; for the store's flights
  :func:`flight_time_limit` or the executor's ``flight_timeout_s``): its worker is killed
  and the result has status ``timeout`` with the limit; a fresh worker takes the next job.

None of these results has a summary, so the flight is not finished and flies again on the
next run. Each worker's standard output and error are two anonymous files of the driver
(no name on disk), emptied before each job: the flight's output comes back as the files
``stdout.txt`` and ``stderr.txt`` of its result (when not empty, at most
:data:`CAPTURE_LIMIT` bytes each), also for a flight whose worker died or was killed.

Clean exits: every worker asks the kernel to kill it when the driver dies (``kill -9``
included); on any other exit of :func:`run_isolated` (return, exception, Ctrl-C) the
workers are stopped before it returns. Nothing is left on disk.
"""

from __future__ import annotations

import fcntl
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from decm_mj.experiments.store.folders import LOG_FILES
from decm_mj.simulation.interrupt import interrupt_requested

#: Deaths of its worker after which a flight gets a worker_died result.
ATTEMPTS = 3
#: The default wall-clock limit of a flight: BASE + PER_SIMULATED_S x the flight's
#: expected cost (its simulated duration in s, 12 s when its plan decides it, times the
#: square root of the control rate against the default: the driver's scheduling key).
TIME_LIMIT_BASE_S = 600.0
TIME_LIMIT_PER_SIMULATED_S = 60.0
#: Bytes of a flight's standard output (and of its error) kept in its folder.
CAPTURE_LIMIT = 1 << 20
#: Seconds a worker gets to start (import decm_mj) before it counts as failed.
START_LIMIT_S = 300.0

Job = tuple[object, tuple]
OnResult = Callable[[object, dict], None]


def flight_time_limit(flight) -> float:
    """The default wall-clock limit (s) of a flight: ``TIME_LIMIT_BASE_S +
    TIME_LIMIT_PER_SIMULATED_S x expected_cost`` (600 s + 60 x the simulated seconds at the
    default control rate: a 12 s flight may take 20 min, far above any healthy flight's
    few seconds; the base covers a cold numba cache)."""
    from decm_mj.experiments.store.driver import expected_cost

    return TIME_LIMIT_BASE_S + TIME_LIMIT_PER_SIMULATED_S * expected_cost(flight)


def check_time_limit(seconds: float | None) -> float | None:
    """``seconds`` if None or a positive finite number (ValueError naming it)."""
    if seconds is None:
        return None
    if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not (
            0 < seconds < math.inf):
        raise ValueError(f"the flight time limit must be a positive number of seconds, got "
                         f"{seconds!r}")
    return float(seconds)


def _capture_file():
    f = tempfile.TemporaryFile()
    flags = fcntl.fcntl(f.fileno(), fcntl.F_GETFL)
    fcntl.fcntl(f.fileno(), fcntl.F_SETFL, flags | os.O_APPEND)  # the worker's writes append
    return f


def _read_capture(f) -> bytes:
    size = os.fstat(f.fileno()).st_size
    blob = os.pread(f.fileno(), min(size, CAPTURE_LIMIT), 0)
    if size > CAPTURE_LIMIT:
        blob += f"\n[{size - CAPTURE_LIMIT} more bytes not kept]\n".encode()
    return blob


@dataclass
class _Worker:
    process: subprocess.Popen
    conn: object
    out: object
    err: object
    spawned: float = field(default_factory=time.monotonic)
    ready: bool = False
    job: Job | None = None
    deadline: float = math.inf
    limit: float = math.inf

    def captured(self) -> dict[str, bytes]:
        files = {}
        for name, f in zip(LOG_FILES, (self.out, self.err), strict=True):
            blob = _read_capture(f)
            if blob:
                files[name] = blob
        return files

    def start(self, job: Job, fn: Callable, limit: float) -> None:
        for f in (self.out, self.err):
            os.ftruncate(f.fileno(), 0)
        self.job, self.limit = job, limit
        self.deadline = time.monotonic() + limit
        self.conn.send((job[0], fn, job[1]))

    def stop(self, kill: bool = False) -> None:
        if self.process.poll() is None:
            if not kill:
                try:
                    self.conn.send(None)
                    self.process.wait(timeout=5)
                except (OSError, ValueError, subprocess.TimeoutExpired):
                    pass
            if self.process.poll() is None:
                self.process.kill()
                self.process.wait()
        for closable in (self.conn, self.out, self.err):
            try:
                closable.close()
            except OSError:
                pass


def _spawn(env: dict[str, str]) -> _Worker:
    from multiprocessing.connection import Connection

    mine, theirs = socket.socketpair()
    out, err = _capture_file(), _capture_file()
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "decm_mj.experiments.store.worker_process",
             str(theirs.fileno()), str(os.getpid())],
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, stdout=out, stderr=err,
            env=env)
    except BaseException:
        for f in (mine, theirs, out, err):
            f.close()
        raise
    theirs.close()
    return _Worker(process, Connection(mine.detach()), out, err)


def _death(returncode: int | None) -> str:
    if returncode is None:
        return "it stopped answering"
    if returncode < 0:
        try:
            return f"killed by signal {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


def stopped_result(status: str, error: str, files: dict[str, bytes]) -> dict:
    """The result of a flight the pool stopped (``timeout``) or whose worker died
    (``worker_died``): no summary, the reason, its captured output."""
    return {"summary": None, "error": error, "status": status, "files": files,
            "code_version": None, "worker": None, "wall_time_s": None}


def worker_environment(extra: Mapping[str, str]) -> dict[str, str]:
    """This process's environment with ``extra`` (the executors' WORKER_ENV) and unbuffered
    Python output (a flight's prints reach its capture file before a crash)."""
    return {**os.environ, **extra, "PYTHONUNBUFFERED": "1"}


def run_isolated(jobs: Sequence[Job], workers: int, on_result: OnResult, fn: Callable, *,
                 time_limit: Callable[[tuple], float] = lambda args: math.inf,
                 attempts: int = ATTEMPTS, env: Mapping[str, str] | None = None) -> None:
    """Run the jobs ``fn(*args)`` on up to ``workers`` isolated worker processes (module
    docstring), calling ``on_result(key, result)`` in this process as each ends (with its
    captured output among the result's ``files``). ``time_limit(args)``: the job's
    wall-clock limit in s; ``env``: set in the workers' environment. Ctrl-C
    (KeyboardInterrupt, or the flag of :mod:`decm_mj.simulation.interrupt`) stops every
    worker and raises KeyboardInterrupt."""
    from multiprocessing.connection import wait

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    env = worker_environment(env or {})
    pending: deque[Job] = deque(jobs)
    deaths: Counter = Counter()
    failed_starts = 0
    pool: list[_Worker] = []
    try:
        while pending or any(w.job is not None for w in pool):
            if interrupt_requested():
                raise KeyboardInterrupt
            busy = sum(w.job is not None for w in pool)
            while len(pool) < min(workers, busy + len(pending)):
                pool.append(_spawn(env))
            for w in pool:
                if w.ready and w.job is None and pending:
                    job = pending.popleft()
                    try:
                        w.start(job, fn, time_limit(job[1]))
                    except OSError:  # died while idle: its death is read below, the job
                        w.job = None  # goes back to the others
                        pending.appendleft(job)
            now = time.monotonic()
            deadlines = [w.deadline if w.ready else w.spawned + START_LIMIT_S for w in pool]
            timeout = max(0.0, min([1.0, *(d - now for d in deadlines)]))
            for conn in wait([w.conn for w in pool], timeout=timeout):
                w = next(w for w in pool if w.conn is conn)
                try:
                    message = conn.recv()
                except (EOFError, OSError):  # the worker process died
                    pool.remove(w)
                    try:
                        w.process.wait(timeout=5)
                    except subprocess.TimeoutExpired:  # a closed connection, still alive
                        w.process.kill()
                        w.process.wait()
                    how = _death(w.process.returncode)
                    files = w.captured()
                    w.stop(kill=True)
                    if w.job is None:
                        failed_starts += 1
                        if failed_starts >= attempts:
                            text = files.get("stderr.txt", b"").decode(errors="replace")
                            raise RuntimeError(f"the flight worker processes fail to start "
                                               f"({how}): {text.strip()[-500:]}") from None
                        continue
                    key = w.job[0]
                    deaths[key] += 1
                    if deaths[key] < attempts:
                        pending.appendleft(w.job)  # flown again in a fresh process
                    else:
                        on_result(key, stopped_result(
                            "worker_died", f"the worker process flying it died ({how}) in each of "
                                       f"{attempts} attempts", files))
                    continue
                if message[0] == "ready" and w.job is None and not w.ready:
                    w.ready, failed_starts = True, 0
                    continue
                key, result = message
                result = {**result, "files": {**(result.get("files") or {}), **w.captured()}}
                w.job, w.deadline = None, math.inf
                on_result(key, result)
            now = time.monotonic()
            for w in list(pool):
                if w.job is not None and now > w.deadline:
                    pool.remove(w)
                    files = w.captured()
                    w.stop(kill=True)
                    on_result(w.job[0], stopped_result(
                        "timeout", f"the flight ran past its wall-clock limit of {w.limit:g} s "
                                   f"and its worker was killed (the executor's flight time "
                                   f"limit)", files))
                elif not w.ready and now > w.spawned + START_LIMIT_S:
                    pool.remove(w)
                    w.stop(kill=True)
                    raise RuntimeError(f"a flight worker process did not start within "
                                       f"{START_LIMIT_S:g} s")
    except BaseException:
        for w in pool:
            w.stop(kill=True)
        pool.clear()
        raise
    finally:
        for w in pool:
            w.stop()


def fly_isolated(jobs: Sequence[Job], workers: int, on_result: OnResult,
                 flight_timeout_s: float | None = None,
                 env: Mapping[str, str] | None = None) -> None:
    """The store's flights ``(index, (Flight, record))`` on :func:`run_isolated`, each with
    the limit ``flight_timeout_s`` or its own :func:`flight_time_limit`."""
    from decm_mj.experiments.store.worker import fly_job

    def limit(args: tuple) -> float:
        return flight_timeout_s if flight_timeout_s is not None else flight_time_limit(args[0])

    run_isolated(jobs, workers, on_result, fly_job, time_limit=limit, env=env)


__all__ = ["ATTEMPTS", "CAPTURE_LIMIT", "LOG_FILES", "TIME_LIMIT_BASE_S",
           "TIME_LIMIT_PER_SIMULATED_S", "check_time_limit", "flight_time_limit", "fly_isolated",
           "run_isolated", "stopped_result"]
