"""``decm-mj run``: fly one task with one controller and write the run's files.

The flags are defined by :func:`decm_mj.cli.add_run_arguments`; the flight is resolved once
(:func:`decm_mj.experiments.resolve.resolve`), flown (:func:`decm_mj.experiments.flight.fly`)
and written by the flight folder's writer (:func:`decm_mj.experiments.flight_files.
run_and_write`; the files are listed in docs/run-contract.md).
Exit status 0 when the flight's verdict is "ok", 1 for any other verdict (crashed, flipped,
diverged, controller_failed, error; everything computed is still written), 130 when
interrupted with Ctrl-C (the flight stops at its next control sample and its files are
written, status "interrupted"), 2 for bad input (reported by the CLI, before anything is
flown: a bad ``--out`` too).
"""

from __future__ import annotations

import sys

from decm_mj.commands.summary_line import detail_lines, summary_line
from decm_mj.experiments.budget import ResourceLimits
from decm_mj.experiments.flight_files import run_and_write
from decm_mj.experiments.settings import RunSettings, flag, settings_from_namespace

#: Exit status of an interrupted command (128 + SIGINT).
EXIT_INTERRUPTED = 130


def settings_from_args(args) -> RunSettings:
    """RunSettings from the parsed flags (the run settings' own flags; ``--quiet`` turns
    the progress bar off); ValueError naming a bad value."""
    return settings_from_namespace(args, progress=not args.quiet)


def limits_from_args(args) -> ResourceLimits:
    """The resource limits of ``--max-memory-gb`` and ``--max-hours``."""
    return ResourceLimits(max_memory_gb=args.max_memory_gb, max_hours=args.max_hours)


def print_summary(summary: dict, out_dir) -> None:
    """The flight's verdict in one line (:func:`decm_mj.commands.summary_line.summary_line`),
    where its files are, then the details."""
    print(summary_line(summary))
    metric = f", metric {summary['metric']}" if summary.get("metric") else ""
    print(f"  learning {summary.get('learning')}{metric} -> {out_dir}")
    for line in detail_lines(summary):
        print(line)


def run_command(args) -> int:
    """``decm-mj run``: exit 0 if the verdict is "ok", 1 for any other verdict, 130 if
    interrupted."""
    try:
        summary = run_and_write(settings_from_args(args), args.out,
                                recording=not args.no_recording, overwrite=args.overwrite,
                                limits=limits_from_args(args))
    except Exception as exc:
        if getattr(exc, "partial_rollout", None) is None:
            setting = getattr(exc, "setting", None)
            if isinstance(exc, ValueError) and setting is not None:  # a name resolve refused
                raise ValueError(f"{flag(setting)}: {exc}") from None
            raise  # not raised inside the flight: bad input (exit 2) or a bug
        # raised inside the flight (status "error"): the files are written; not bad input
        print(f"decm-mj run: the flight raised {type(exc).__name__}: {exc}; its partial "
              f"results are in {args.out} (status error)", file=sys.stderr)
        return 1
    if summary.get("status") == "interrupted":
        print(f"decm-mj run: interrupted at t = {summary.get('end_time_s', 0.0):.3f} s; "
              f"the partial flight is in {args.out} (status interrupted)", file=sys.stderr)
        return EXIT_INTERRUPTED
    print_summary(summary, args.out)
    return 0 if summary.get("status") == "ok" else 1
