"""A controller that misbehaves inside its own process, for the tests of flight isolation
(tests/test_flight_isolation.py): the fixture tracker of fixture_controller.py, which at
``at`` seconds of simulated time (default 0.02 s: after the driver's check of the first
sample) does what its option ``fault`` says:

* ``exit``: ``sys.exit(3)``;
* ``interrupt``: ``raise KeyboardInterrupt`` (no SIGINT is sent);
* ``os_exit``: ``os._exit(7)`` (the process ends at once);
* ``sleep``: ``time.sleep(3600)`` (a flight that never ends);
* ``none``: nothing.

Every flight prints ``fixture output <fault>`` on standard output and
``fixture error <fault>`` on standard error once, in reset."""

from __future__ import annotations

import os
import sys
import time

from fixture_controller import FixtureTracker

FAULTS = ("exit", "interrupt", "os_exit", "sleep", "none")


class FaultyTracker(FixtureTracker):
    def __init__(self, reference, params, fault: str, at: float) -> None:
        super().__init__(reference, params, 1.0, None)
        self.fault, self.at = fault, at

    def reset(self, t0, x0, control_dt) -> None:
        super().reset(t0, x0, control_dt)
        print(f"fixture output {self.fault}", flush=True)
        print(f"fixture error {self.fault}", file=sys.stderr, flush=True)

    def command(self, t, x):
        if t >= self.at:
            if self.fault == "exit":
                sys.exit(3)
            if self.fault == "interrupt":
                raise KeyboardInterrupt
            if self.fault == "os_exit":
                os._exit(7)
            if self.fault == "sleep":
                time.sleep(3600)
        return super().command(t, x)


def make_faulty(context) -> FaultyTracker:
    """Options: ``fault`` (one of FAULTS, default none), ``at`` (s, default 0.02)."""
    unknown = sorted(set(context.options) - {"fault", "at"})
    if unknown:
        raise ValueError(f"unknown option {unknown[0]!r}; valid: fault, at")
    fault = context.options.get("fault", "none")
    if fault not in FAULTS:
        raise ValueError(f"fault must be one of {', '.join(FAULTS)}, got {fault!r}")
    return FaultyTracker(context.reference, context.params, fault,
                         float(context.options.get("at", 0.02)))
