"""``decm-mj run``: fly one task with one controller and write the run's files.

The flags are defined by :func:`decm_mj.cli.add_run_arguments`; the flight itself is
:func:`decm_mj.experiments.flight.run_flight` (the files are listed in docs/run-contract.md).
Exit status 0 when the flight's verdict is "ok", 1 for any other verdict (crashed, flipped,
diverged, controller_failed, error; everything computed is still written), 2 for bad input
(reported by the CLI).
"""

from __future__ import annotations

from decm_mj.experiments.flight import RunSettings, run_and_write


def settings_from_args(args) -> RunSettings:
    return RunSettings(
        task=args.task, controller=args.controller, learning=args.learning,
        delay_ms=args.delay_ms, filter_kf=args.filter_kf, eeb=args.eeb, seed=args.seed,
        start_noise=args.start_noise, duration=args.duration, sim_dt=args.sim_dt,
        control_dt=args.control_dt, estimator_dt=args.estimator_dt, log_dt=args.log_dt,
        margin=args.margin, disturbance_sign=args.disturbance_sign, backend=args.backend,
        progress=not args.quiet, adaptation_gain=args.adaptation_gain, metric=args.metric)


def print_summary(summary: dict, out_dir) -> None:
    keys = ("status", "cost_J", "final_position_error_m", "max_position_error_m",
            "min_clearance_m", "collided", "energy_bound_ratio_max", "saturated_samples",
            "geodesic_failures", "realtime_factor")
    metric = f" / metric {summary['metric']}" if summary.get("metric") else ""
    print(f"{summary['task']} / {summary['controller']} / learning {summary['learning']}"
          f"{metric} -> {out_dir}")
    for k in keys:
        if k in summary:
            print(f"  {k:24s} {summary[k]}")
    block = summary.get("certificate") or {}
    if block:
        broken = ", ".join(block.get("broken_by") or [])
        print(f"  {'certificate_held':24s} {block.get('held')}"
              + (f" (broken by {broken} at t = {block.get('first_break_time_s')} s)"
                 if broken else ""))
    if summary.get("status") != "ok":
        print(f"  reason: {summary.get('reason')}")


def run_command(args) -> int:
    """``decm-mj run``: exit 0 if the verdict is "ok", 1 for any other verdict."""
    summary = run_and_write(settings_from_args(args), args.out, recording=not args.no_recording)
    print_summary(summary, args.out)
    return 0 if summary.get("status") == "ok" else 1
