"""One writer per store: an exclusive ``fcntl.flock`` on ``DIR/store.lock``.

Every invocation that writes a store (:func:`~decm_mj.experiments.store.driver.fly_store`,
and ``decm-mj sweep`` for the whole campaign: flights, report, ``campaign.json``) holds the
lock while it writes. A second invocation on the same store is refused at once with one
line naming the store and the holder's process id (:class:`StoreLocked`), or, with
``wait_s`` > 0, waits up to that many seconds for the lock first. The lock is the kernel's:
it is released when the holder exits in any way (``kill -9`` included), so a stale lock
file never blocks a store; the file itself stays (it holds the last holder's pid and is
not part of any result).

Within one process the lock is taken once: :class:`StoreLock` is re-entrant (a nested
``with`` on the same object does nothing), and the driver is handed the caller's lock.
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

LOCK_FILE = "store.lock"
#: Seconds between two attempts while waiting for a store's lock.
_POLL_S = 0.2


class StoreLocked(ValueError):
    """Another process holds the store's lock (one line: the store and its pid)."""


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return text if text.isdigit() else "unknown"


class StoreLock:
    """The lock of the store ``out`` (created if missing), held inside ``with``.

    ``wait_s``: seconds to wait for a held lock (0: refuse at once; ValueError for a
    negative or non-finite value)."""

    def __init__(self, out: str | os.PathLike, wait_s: float = 0.0) -> None:
        if isinstance(wait_s, bool) or not isinstance(wait_s, int | float) or not (
                0 <= wait_s < float("inf")):
            raise ValueError(f"the store lock's wait must be a finite number of seconds "
                             f">= 0, got {wait_s!r}")
        self.out, self.wait_s = Path(out), float(wait_s)
        self.path = self.out / LOCK_FILE
        self._fd: int | None = None
        self._depth = 0

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        if self._fd is not None:
            self._depth += 1
            return
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        deadline = time.monotonic() + self.wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    os.close(fd)
                    waited = f" after waiting {self.wait_s:g} s" if self.wait_s else ""
                    raise StoreLocked(
                        f"store {self.out} is in use by process {_holder(self.path)} "
                        f"(lock {self.path}){waited}: wait for it to finish, or use "
                        f"another --out") from None
                time.sleep(_POLL_S)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd, self._depth = fd, 1

    def release(self) -> None:
        if self._fd is None:
            return
        self._depth -= 1
        if self._depth > 0:
            return
        fd, self._fd = self._fd, None
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> StoreLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


__all__ = ["LOCK_FILE", "StoreLock", "StoreLocked"]
