"""Ctrl-C as a request: a flight stops at its next control sample and keeps its results.

While :func:`deferred_interrupts` is active (the ``decm-mj`` commands and the paper's
worker processes install it), SIGINT does not raise KeyboardInterrupt: it sets a flag.
:func:`decm_mj.simulate` checks the flag once per control sample and ends the flight with
status ``"interrupted"``; the commands then write what was computed and exit with 130,
and commands that run several flights start no new one. A second Ctrl-C raises
KeyboardInterrupt at once (for a command stuck outside a flight).

Without the handler (plain Python use of the API) Ctrl-C raises KeyboardInterrupt as
usual; :func:`decm_mj.simulate` then attaches the partial rollout to the exception.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: One-element list read by the simulation loop (a list: cheap to test in the hot loop).
INTERRUPT_FLAG = [False]


def interrupt_requested() -> bool:
    """True once Ctrl-C was pressed while the handler was installed."""
    return INTERRUPT_FLAG[0]


def request_interrupt() -> None:
    """Set the flag (what the SIGINT handler does; also for tests)."""
    INTERRUPT_FLAG[0] = True


def clear_interrupt() -> None:
    INTERRUPT_FLAG[0] = False


def _handler(signum, frame) -> None:
    if INTERRUPT_FLAG[0]:
        raise KeyboardInterrupt
    INTERRUPT_FLAG[0] = True


def install_handler() -> bool:
    """Install the flag-setting SIGINT handler (main thread only); True if installed."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, _handler)
    return True


@contextmanager
def deferred_interrupts() -> Iterator[None]:
    """SIGINT sets the flag inside the block; the previous handler is restored after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    clear_interrupt()
    signal.signal(signal.SIGINT, _handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


__all__ = ["INTERRUPT_FLAG", "clear_interrupt", "deferred_interrupts", "install_handler",
           "interrupt_requested", "request_interrupt"]
