"""The process a flight of the local pool flies in (:mod:`~decm_mj.experiments.store.
isolated`): ``python -m decm_mj.experiments.store.worker_process FD DRIVER_PID``.

It asks the kernel to kill it when the driver dies (Linux: ``prctl(PR_SET_PDEATHSIG,
SIGKILL)``, :func:`die_with_parent`; it also exits at once when the driver is already
gone), ignores SIGINT (Ctrl-C reaches the driver, which stops its workers), then serves
jobs ``(key, fn, args)`` received on the connection FD one at a time and answers each with
``(key, result)``. Its standard output and error are the driver's capture files of the
flight it flies. A job that raises SystemExit (``sys.exit`` in a plugin) or
KeyboardInterrupt (raised by user code: no Ctrl-C reaches a worker) ends that job only,
with a result naming it (:func:`guarded`); the worker goes on with the next job.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import traceback

#: linux/prctl.h
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux); False
    where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _stopped_result(status: str, error: str) -> dict:
    return {"summary": None, "error": error, "status": status, "files": {},
            "code_version": None, "worker": f"{os.uname().nodename}:{os.getpid()}",
            "wall_time_s": None}


def guarded(fn, args) -> dict:
    """``fn(*args)``; SystemExit and KeyboardInterrupt raised inside it become a result
    with status "exited" / "error" and the reason (with where it was raised)."""
    try:
        return fn(*args)
    except SystemExit as exc:
        where = traceback.format_exc(limit=-3)
        return _stopped_result("exited", f"the flight called sys.exit({exc.code!r}) (SystemExit "
                                         f"raised inside the flight; its worker went on)\n"
                                         f"{where}")
    except KeyboardInterrupt:
        where = traceback.format_exc(limit=-3)
        return _stopped_result("error", "KeyboardInterrupt raised inside the flight (no "
                                        "Ctrl-C reaches a worker: user code raised it)\n"
                                        f"{where}")


def serve(fd: int, driver_pid: int) -> None:
    """Serve jobs on the connection ``fd`` until it closes (see the module docstring)."""
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()
    if os.getppid() != driver_pid:  # the driver died before the request took effect
        os._exit(0)
    import decm_mj.experiments.flight
    import decm_mj.experiments.store.worker  # noqa: F401 (both before the first job's clock)

    conn = Connection(fd)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            break
        if message is None:
            break
        key, fn, args = message
        result = guarded(fn, args)
        sys.stdout.flush()
        sys.stderr.flush()
        conn.send((key, result))
    conn.close()


if __name__ == "__main__":
    serve(int(sys.argv[1]), int(sys.argv[2]))
