"""``decm-mj run``: fly one task with one controller and write the run's files.

The flags are defined by :func:`decm_mj.cli.add_run_arguments`; the flight itself is
:func:`decm_mj.experiments.flight.run_flight` (the files are listed in docs/run-contract.md).
Exit status 0 when the run completed, 1 when it ended early (everything computed is still
written), 2 for bad input (reported by the CLI).
"""

from __future__ import annotations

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
    return RunSettings(
        task=args.task, controller=args.controller, learning=args.learning,
        delay_ms=args.delay_ms, filter_kf=args.filter_kf, eeb=args.eeb, seed=args.seed,
        start_noise=args.start_noise, duration=args.duration, sim_dt=args.sim_dt,
        control_dt=args.control_dt, estimator_dt=args.estimator_dt, log_dt=args.log_dt,
        margin=args.margin, disturbance_sign=args.disturbance_sign, backend=args.backend,
        progress=not args.quiet, adaptation_gain=args.adaptation_gain,
        failure_phidot=args.failure_phidot, law=args.law, motor_tau=motor_tau,
        measurement_noise=_noise(args.measurement_noise),
        mismatch=None if mismatch.is_nominal else mismatch,
        disturbance_scale=disturbance_scale)


def print_summary(summary: dict, out_dir) -> None:
    keys = ("status", "cost_J", "final_position_error_m", "max_position_error_m",
            "min_clearance_m", "collided", "energy_bound_ratio_max", "saturated_samples",
            "geodesic_failures", "realtime_factor")
    print(f"{summary['task']} / {summary['controller']} / learning {summary['learning']} "
          f"-> {out_dir}")
    for k in keys:
        if k in summary:
            print(f"  {k:24s} {summary[k]}")
    if summary.get("status") == "failed":
        print(f"  reason: {summary.get('reason')} at t = {summary.get('failure_time_s')} s")


def run_command(args) -> int:
    """``decm-mj run``: exit 0 if the run completed, 1 if it failed part-way."""
    summary = run_and_write(settings_from_args(args), args.out, recording=not args.no_recording)
    print_summary(summary, args.out)
    return 0 if summary.get("status") == "ok" else 1
