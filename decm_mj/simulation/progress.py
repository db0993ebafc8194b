"""Progress output that reads well both on a terminal and in a log file.

:func:`progress_bar` returns a tqdm bar when the stream (default ``sys.stderr``) is a
terminal, and otherwise a :class:`PlainProgress`: plain lines (no carriage returns, no ANSI
codes), one each time the progress crosses another tenth of the total, but at most one every
``min_interval_s`` seconds (the last pending line is written on ``close``). A 10 s flight
sent to a file thus writes at most 11 lines; a 300-flight campaign at most 11, however long.

Both objects support the subset of tqdm's interface the callers use: ``n`` (assignable),
``update(k)``, ``refresh()``, ``set_postfix_str(s, refresh=True)`` and ``close()``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

#: Seconds between two plain progress lines (at least).
DEFAULT_MIN_INTERVAL_S = 3.0
#: A plain line is due each time the progress crosses another 1/STEPS of the total.
STEPS = 10


def is_terminal(stream: TextIO | None) -> bool:
    """Whether ``stream`` is an interactive terminal (False for pipes, files, None)."""
    try:
        return stream is not None and bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or file-like without isatty
        return False


class PlainProgress:
    """Progress as plain lines ``desc: n/total unit (p %) elapsed s[, postfix]``.

    total: the amount at 100 % (> 0); desc, unit: labels; fmt: formats an amount (default
    ``{:g}``); stream: where lines go; min_interval_s: seconds between lines (at least);
    clock: a monotonic clock in seconds (for tests).
    """

    def __init__(self, total: float, *, desc: str, unit: str, stream: TextIO,
                 fmt: Callable[[float], str] = "{:g}".format,
                 min_interval_s: float = DEFAULT_MIN_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic):
        if not total > 0:
            raise ValueError(f"total must be positive, got {total!r}")
        self.total = total
        self.desc, self.unit, self.fmt = desc, unit, fmt
        self.stream = stream
        self.min_interval_s = float(min_interval_s)
        self.clock = clock
        self.n: float = 0
        self.postfix = ""
        self.lines = 0
        self._start = clock()
        self._last_line: float | None = None
        self._step_written = 0  # the tenth of the total the latest line reported
        self._closed = False

    def _step(self) -> int:
        return min(STEPS, int(STEPS * self.n / self.total + 1e-9))

    def _write(self) -> None:
        now = self.clock()
        pct = 100.0 * self.n / self.total
        text = (f"{self.desc}: {self.fmt(self.n)}/{self.fmt(self.total)} {self.unit} "
                f"({pct:.0f} %) {now - self._start:.1f} s")
        if self.postfix:
            text += f", {self.postfix}"
        self.stream.write(text + "\n")
        self.stream.flush()
        self.lines += 1
        self._last_line = now
        self._step_written = self._step()

    def refresh(self) -> None:
        """Write a line if another tenth was crossed and the interval has passed."""
        if self._closed or self._step() <= self._step_written:
            return
        if self._last_line is None or self.clock() - self._last_line >= self.min_interval_s:
            self._write()

    def update(self, k: float = 1) -> None:
        self.n += k
        self.refresh()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = str(s)
        if refresh:
            self.refresh()

    def close(self) -> None:
        """Write the pending line (progress not yet reported), once."""
        if self._closed:
            return
        if self.n > 0 and (self._step() > self._step_written or self._last_line is None):
            self._write()
        self._closed = True


class NullProgress:
    """A progress object that shows nothing (for callers that always call its methods)."""

    n: float = 0

    def update(self, k: float = 1) -> None:
        self.n += k

    def refresh(self) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: float, *, desc: str, unit: str, enabled: bool = True,
                 stream: TextIO | None = None, fmt: Callable[[float], str] = "{:g}".format,
                 min_interval_s: float = DEFAULT_MIN_INTERVAL_S, **tqdm_kwargs):
    """A tqdm bar on a terminal, a :class:`PlainProgress` elsewhere, None when disabled or
    ``total`` is not positive. stream: default ``sys.stderr`` (tqdm's); tqdm_kwargs go to
    tqdm only (bar_format, leave, dynamic_ncols, ...)."""
    if not enabled or not total > 0:
        return None
    stream = sys.stderr if stream is None else stream
    if is_terminal(stream):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=stream, **tqdm_kwargs)
    return PlainProgress(total, desc=desc, unit=unit, stream=stream, fmt=fmt,
                         min_interval_s=min_interval_s)


def simulation_bar(total_s: float):
    """The bar of one simulated flight over ``total_s`` s of simulated time."""
    return progress_bar(total_s, desc="simulate", unit="sim s", fmt="{:.2f}".format,
                        leave=False,
                        bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")



def progress_or_null(total: float, *, desc: str, unit: str, enabled: bool = True,
                     **tqdm_kwargs):
    """:func:`progress_bar`, or a :class:`NullProgress` where that gives none (disabled or
    nothing to do), for callers that always call the bar's methods."""
    bar = progress_bar(total, desc=desc, unit=unit, enabled=enabled, **tqdm_kwargs)
    return NullProgress() if bar is None else bar

__all__ = [
    "DEFAULT_MIN_INTERVAL_S",
    "NullProgress",
    "PlainProgress",
    "is_terminal",
    "progress_bar",
    "progress_or_null",
    "simulation_bar",
]
