"""``decm-mj run``: fly one task with one controller and write the run's files.

The flags are defined by :func:`decm_mj.cli.add_run_arguments`; the flight itself is
:func:`decm_mj.experiments.flight.run_flight` (the files are listed in docs/run-contract.md).
Exit status 0 when the flight's verdict is "ok", 1 for any other verdict (crashed, flipped,
diverged, controller_failed, error; everything computed is still written), 130 when
interrupted with Ctrl-C (the flight stops at its next control sample and its files are
written, status "interrupted"), 2 for bad input (reported by the CLI, before anything is
flown: a bad ``--out`` too).
"""

from __future__ import annotations

import sys

from decm_mj.experiments.flight import RunSettings, run_and_write
from decm_mj.simulation.mjcf import PlantMismatch


def _number(flag: str, text: str) -> float:
    """A float from the command line; ValueError naming the flag and the text otherwise."""
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{flag} must be a number, got {text!r}") from None


def _mismatch_factor(flag: str, text: str) -> float:
    value = _number(flag, text)
    if not (value > 0 and value != float("inf")):
        raise ValueError(f"{flag} must be a positive finite factor, got {text!r}")
    return value


def _noise(text: str | None) -> float | tuple[float, ...] | None:
    if text is None:
        return None
    values = [_number("--measurement-noise", v) for v in text.split(",")]
    if len(values) not in (1, 6):
        raise ValueError(f"--measurement-noise takes one value or 6, got {text!r}")
    if not all(v >= 0 and v != float("inf") for v in values):
        raise ValueError(f"--measurement-noise std must be >= 0 and finite, got {text!r}")
    return values[0] if len(values) == 1 else tuple(values)

#: Exit status of an interrupted command (128 + SIGINT).
EXIT_INTERRUPTED = 130


def settings_from_args(args) -> RunSettings:
    """RunSettings from the parsed flags; ValueError naming a bad value."""
    motor_tau = _number("--motor-tau", args.motor_tau)
    if not (motor_tau >= 0 and motor_tau != float("inf")):
        raise ValueError(f"--motor-tau must be a finite number of seconds >= 0, got "
                         f"{args.motor_tau!r}")
    factors = {name: _mismatch_factor(f"--{name}-scale", getattr(args, f"{name}_scale"))
               for name in ("mass", "inertia", "arm")}
    mismatch = PlantMismatch(**factors)
    disturbance_scale = _mismatch_factor("--disturbance-scale", args.disturbance_scale)
    delay_ms = args.delay_ms
    if getattr(args, "actuation", None) is not None:
        from decm_mj.simulation.delay import actuation_preset

        preset = actuation_preset(args.actuation)
        if delay_ms != 0.0 or motor_tau != 0.0:
            raise ValueError(f"--actuation {args.actuation} sets --delay-ms and --motor-tau; "
                             "give either the preset or those flags")
        motor_tau, delay_ms = preset.motor_tau_s, preset.delay_ms
    predictor = {"predictor": getattr(args, "predictor", "none"),
                 "assumed_delay_ms": getattr(args, "assumed_delay_ms", None),
                 "assumed_motor_tau": getattr(args, "assumed_motor_tau", 0.0)}
    return RunSettings(
        **predictor,
        task=args.task, controller=args.controller, learning=args.learning,
        delay_ms=delay_ms, filter_kf=args.filter_kf, eeb=args.eeb, seed=args.seed,
        start_noise=args.start_noise, duration=args.duration, sim_dt=args.sim_dt,
        control_dt=args.control_dt, estimator_dt=args.estimator_dt, log_dt=args.log_dt,
        margin=args.margin, disturbance_sign=args.disturbance_sign, backend=args.backend,
        progress=not args.quiet, adaptation_gain=args.adaptation_gain, metric=args.metric,
        law=args.law, motor_tau=motor_tau,
        measurement_noise=_noise(args.measurement_noise),
        mismatch=None if mismatch.is_nominal else mismatch,
        disturbance_scale=disturbance_scale)


#: The fields ``decm-mj run`` prints (summary.json has them at full precision).
PRINTED_FIELDS = ("status", "cost_J", "final_position_error_m",
                  "max_position_error_after_1s_m", "min_clearance_m", "collided",
                  "energy_bound_ratio_max", "saturated_samples", "geodesic_failures",
                  "wall_time_s", "realtime_factor")


def format_value(value, digits: int = 4) -> str:
    """A summary value for the terminal: floats with ``digits`` significant digits (times in
    s to the millisecond), ``null`` as "n/a", everything else as is."""
    if value is None:
        return "n/a"
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    return f"{value:.{digits}g}"


def print_summary(summary: dict, out_dir) -> None:
    metric = f" / metric {summary['metric']}" if summary.get("metric") else ""
    print(f"{summary['task']} / {summary['controller']} / learning {summary['learning']}"
          f"{metric} -> {out_dir}")
    for k in PRINTED_FIELDS:
        if k in summary:
            print(f"  {k:30s} {format_value(summary[k])}")
    block = summary.get("certificate") or {}
    if block:
        broken = ", ".join(block.get("broken_by") or [])
        first = block.get("first_break_time_s")
        at = f" at t = {format_value(first)} s" if first is not None else ""
        print(f"  {'certificate_held':30s} {block.get('held')}"
              + (f" (broken by {broken}{at})" if broken else ""))
    warmup = summary.get("hot_path_warmup_s")
    if warmup is not None and warmup >= 1.0:
        print(f"  {'hot_path_warmup_s':30s} {warmup:.1f}  (compilation, not in wall_time_s)")
    if summary.get("status") not in ("ok", "interrupted"):
        print(f"  reason: {summary.get('reason')}")


def run_command(args) -> int:
    """``decm-mj run``: exit 0 if the verdict is "ok", 1 for any other verdict, 130 if
    interrupted."""
    try:
        summary = run_and_write(settings_from_args(args), args.out,
                                recording=not args.no_recording, overwrite=args.overwrite)
    except Exception as exc:
        if getattr(exc, "partial_rollout", None) is None:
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
