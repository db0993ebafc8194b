"""Run a long computation (a plan) in a forked child process that Ctrl-C and a time limit stop
at once.

casadi builds the NLP's derivatives and runs Ipopt in C++ without returning to Python: the
construction alone takes 113 s for 1,000 obstacles, one Ipopt iteration up to 9 s, so neither
a KeyboardInterrupt nor Ipopt's own intermediate callback can stop it within a second.
:func:`run_isolated` therefore forks: the child computes and sends its pickled result back
through a pipe; the parent waits in short slices, and on Ctrl-C (a KeyboardInterrupt, or
``interrupted()`` turning true: the commands that fly pass the flag of
:func:`decm_mj.simulation.interrupt.deferred_interrupts`) or when the time limit passes it
kills the child (SIGKILL: its memory is freed at once) and
raises. The child ignores SIGINT (the parent decides) and dies with its parent (Linux:
``PR_SET_PDEATHSIG``).

Where ``os.fork`` does not exist the function runs in this process (only Ipopt's own time
limit then applies).
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import sys
import time
import traceback
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
#: Seconds between two looks of the parent at the child, the clock and the Ctrl-C flag.
POLL_S = 0.05


class TimeLimitExceeded(RuntimeError):
    """The child did not finish within its time limit (it was killed)."""


def _die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies; exit if it already has."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux: the child ends with its computation
        pass
    if os.getppid() != parent:
        os._exit(1)


def _child(fn: Callable[[], object], write_fd: int, parent: int) -> None:
    """The child's whole life: compute, send ("ok", value) or ("raise", exception), exit."""
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        _die_with_parent(parent)
        try:
            payload = ("ok", fn())
        except BaseException as exc:  # sent to the parent, raised there
            exc.add_note("raised in the planner's process:\n" + traceback.format_exc(limit=6))
            payload = ("raise", exc)
        try:
            data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # an unpicklable result or exception
            data = pickle.dumps(("raise", RuntimeError(
                f"the planner's process could not send its result ({type(exc).__name__}: "
                f"{exc})")))
        with os.fdopen(write_fd, "wb") as pipe:
            pipe.write(data)
    except BaseException:  # nothing may unwind into the parent's code
        code = 1
    finally:
        os._exit(code)


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    os.waitpid(pid, 0)


def run_isolated(fn: Callable[[], T], *, time_limit_s: float,
                 interrupted: Callable[[], bool] | None = None) -> T:
    """``fn()`` computed in a forked child (see the module docstring) and returned here; an
    exception it raised is raised here. KeyboardInterrupt on Ctrl-C or when ``interrupted()``
    turns true, TimeLimitExceeded after ``time_limit_s`` seconds (the child killed in each
    case, within :data:`POLL_S`)."""
    if not hasattr(os, "fork"):
        return fn()
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover (the child; coverage does not follow it)
        os.close(read_fd)
        _child(fn, write_fd, parent)
    os.close(write_fd)
    deadline = time.monotonic() + time_limit_s
    chunks: list[bytes] = []
    try:
        while True:
            if interrupted is not None and interrupted():
                raise KeyboardInterrupt
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeLimitExceeded(f"stopped after its time limit of {time_limit_s:g} s")
            ready, _, _ = select.select([read_fd], [], [], min(POLL_S, left))
            if ready:
                chunk = os.read(read_fd, 1 << 20)
                if not chunk:  # the child closed the pipe: it is done
                    break
                chunks.append(chunk)
    except BaseException:
        _kill(pid)
        raise
    finally:
        os.close(read_fd)
    _, status = os.waitpid(pid, 0)
    if not chunks:
        raise RuntimeError(f"the planner's process ended without a result (wait status "
                           f"{status}; killed by the system for want of memory?)")
    kind, value = pickle.loads(b"".join(chunks))
    if kind == "raise":
        raise value
    return value


__all__ = ["POLL_S", "TimeLimitExceeded", "run_isolated"]
