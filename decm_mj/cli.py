"""Command line ``decm-mj``: this module only defines the flags and wires each subcommand to
its module in :mod:`decm_mj.commands` (the contract: docs/run-contract.md).

Subcommands: ``run`` (one closed-loop flight), ``plan`` (a trajectory), ``synth-ccm`` (the
metric), ``bounds`` (the paper's bound calculator), ``train`` (a learned model), ``explore``
(the nine exploration flights), ``demo`` (the three tasks with DE-CCM), ``sweep`` (a
campaign from a TOML SPEC), ``paper`` (all experiments). Heavy modules are imported inside
each command so ``--help`` is instant.
Errors in the user's input end with a one-line message and exit status 2; a run that
fails part-way exits with status 1 after writing what it computed.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from decm_mj.controllers import CONTROLLER_NAMES
from decm_mj.estimation.estimator import DEFAULT_EEB
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.simulation.config import BACKENDS


class UsageError(ValueError):
    """Bad command-line input (reported without a traceback)."""


def _float_parser(name: str, *, allow_zero: bool):
    """An argparse type: a finite number > 0 (or >= 0), the error naming the flag and value."""
    bound = ">= 0" if allow_zero else "positive"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and (value >= 0 if allow_zero else value > 0)):
            raise argparse.ArgumentTypeError(f"{name} must be {bound}, got {text!r}")
        return value
    return parse


def _positive_float(name: str):
    return _float_parser(name, allow_zero=False)


def _nonnegative_float(name: str):
    return _float_parser(name, allow_zero=True)


def _filter_kf(text: str) -> float | None:
    if text.lower() == "none":
        return None
    return _positive_float("--filter-kf")(text)


def _margin(text: str) -> str | float:
    if text in ("body", "paper"):
        return text
    return _nonnegative_float("--margin")(text)


def _sign(text: str) -> float:
    message = f"--disturbance-sign must be -1 or 1, got {text!r}"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(message) from None
    if value not in (-1.0, 1.0):
        raise argparse.ArgumentTypeError(message)
    return value


def _task_name(text: str) -> str:
    from decm_mj.params import ALL_TASKS

    if text not in ALL_TASKS:
        raise argparse.ArgumentTypeError(
            f"unknown task {text!r}; valid tasks: {', '.join(ALL_TASKS)}")
    return text


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``decm-mj run`` (docs/run-contract.md)."""
    p.add_argument("--task", type=_task_name, default="task1")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="de-ccm")
    p.add_argument("--learning", choices=LEARNING_CASES, default="none")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--delay-ms", type=_nonnegative_float("--delay-ms"), default=0.0)
    p.add_argument("--filter-kf", type=_filter_kf, default=None,
                   help="low-pass filter bandwidth k_f (rad/s) or 'none'")
    p.add_argument("--eeb", type=_nonnegative_float("--eeb"), default=DEFAULT_EEB,
                   help="estimation error bound (N) used after the first sample period")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start-noise", type=_nonnegative_float("--start-noise"), default=0.0,
                   help="uniform perturbation of the actual start position, up to M metres")
    p.add_argument("--duration", type=_positive_float("--duration"), default=None,
                   help="simulated seconds (default: the plan's arrival time)")
    steps = DEFAULT_TIME_STEPS
    p.add_argument("--sim-dt", type=_positive_float("--sim-dt"), default=steps.sim_dt)
    p.add_argument("--control-dt", type=_positive_float("--control-dt"),
                   default=steps.control_dt)
    p.add_argument("--estimator-dt", type=_positive_float("--estimator-dt"),
                   default=steps.estimator_dt)
    p.add_argument("--log-dt", type=_positive_float("--log-dt"), default=steps.log_dt)
    p.add_argument("--margin", type=_margin, default="body",
                   help="planner clearance: body (default), paper (0.2 m) or metres")
    p.add_argument("--disturbance-sign", type=_sign, default=-1.0)
    p.add_argument("--backend", choices=BACKENDS, default="mujoco")
    p.add_argument("--adaptation-gain", type=_positive_float("--adaptation-gain"),
                   default=100.0, help="Ad-CCM's Gamma (times I)")
    p.add_argument("--failure-phidot", type=_positive_float("--failure-phidot"),
                   default=2 * math.pi / 3,
                   help="roll-rate bound (rad/s) of the failure rule (default 2 pi/3)")
    p.add_argument("--no-recording", action="store_true", help="skip recording.rrd")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="decm-mj", description="MuJoCo testbed for DE-CCM under learned dynamics")
    sub = parser.add_subparsers(dest="command", required=True)

    add_run_arguments(sub.add_parser("run", help="fly one task with one controller"))

    p = sub.add_parser("plan", help="plan a trajectory with the (learned) dynamics")
    p.add_argument("--task", type=_task_name, default="task1")
    p.add_argument("--learning", choices=LEARNING_CASES, default="none")
    p.add_argument("--margin", type=_margin, default="body")
    p.add_argument("--out", required=True)

    from decm_mj.commands.synth_ccm import add_arguments as add_synth_arguments

    add_synth_arguments(sub.add_parser(
        "synth-ccm", help="synthesize and verify the contraction metric"))

    sub.add_parser("bounds", help="print the paper's bounds for the reference setup")

    p = sub.add_parser("train", help="train a learned disturbance model")
    p.add_argument("--model", choices=("poor", "moderate", "good"), required=True)
    p.add_argument("--seed", type=int, default=0)

    p = sub.add_parser("explore", help="fly the nine exploration tasks and write a dataset")
    p.add_argument("--out", default=None)

    p = sub.add_parser("demo", help="fly tasks 1-3 with DE-CCM and write recordings")
    p.add_argument("--out", default="recordings")
    p.add_argument("--learning", choices=LEARNING_CASES, default="none")

    p = sub.add_parser("sweep", help="run a campaign of flights from a TOML SPEC")
    p.add_argument("spec", metavar="SPEC.toml")
    p.add_argument("--out", required=True, help="campaign directory")
    p.add_argument("--jobs", type=int, default=None,
                   help="local worker processes (default: the CPU count)")
    p.add_argument("--ray", default=None, metavar="local|auto|ADDRESS",
                   help="run on Ray: a local instance, or join a cluster")
    p.add_argument("--record", choices=("none", "failed", "all"), default="failed",
                   help="which flights keep rollout.npz and recording.rrd")
    p.add_argument("--max-runs", type=int, default=10_000)
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("paper", help="run the paper's experiments")
    p.add_argument("--out", default="results")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--jobs", type=int, default=None)
    p.add_argument("--ray", default=None, metavar="local|auto|ADDRESS",
                   help="run the flights on Ray: a local instance, or join a cluster")
    return parser


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "run":
        from decm_mj.commands.run import run_command

        return run_command(args)
    if args.command == "plan":
        from decm_mj.commands.plan import plan_command

        result = plan_command(args.task, args.learning, args.out, margin=args.margin)
        print(f"{args.task} / learning {args.learning}: J = {result.cost_J:.2f}, "
              f"T_a = {result.arrival_time_s:.3f} s, status {result.status}, "
              f"solve {result.solve_time_s:.2f} s -> {args.out}/plan.npz, plan.json, plan.png")
        return 0
    if args.command == "synth-ccm":
        from decm_mj.commands.synth_ccm import run as synth_ccm_run

        return synth_ccm_run(args)
    if args.command == "bounds":
        from decm_mj.commands.bounds import print_reference_bounds

        print_reference_bounds()
        return 0
    if args.command == "train":
        from decm_mj.commands.train import train_command

        train_command(args.model, seed=args.seed)
        return 0
    if args.command == "explore":
        from decm_mj.commands.explore import explore_command

        explore_command(args.out)
        return 0
    if args.command == "demo":
        from decm_mj.commands.demo import demo_command

        return demo_command(args.out, learning=args.learning)
    if args.command == "sweep":
        from decm_mj.commands.sweep import sweep_command

        return sweep_command(args.spec, args.out, jobs=args.jobs, ray=args.ray,
                             record=args.record, max_runs=args.max_runs,
                             progress=not args.quiet)
    if args.command == "paper":
        from decm_mj.commands.paper import paper_command

        return paper_command(args.out, quick=args.quick, jobs=args.jobs, ray=args.ray)
    raise UsageError(f"unknown command {args.command!r}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _dispatch(args)
    except (UsageError, ValueError, FileNotFoundError, ConnectionError) as exc:
        # Bad input and invalid settings: one clear line, no traceback.
        print(f"decm-mj {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
