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
import os
import sys
from collections.abc import Sequence

from decm_mj.controllers import CONTROLLER_NAMES, DEFAULT_ADAPTATION_GAIN
from decm_mj.estimation.estimator import DEFAULT_EEB
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import ALL_TASKS, DEFAULT_TIME_STEPS
from decm_mj.simulation.config import BACKENDS

#: Subcommands that fly: Ctrl-C ends their flight at the next control sample (exit 130).
FLYING_COMMANDS = ("run", "demo", "paper", "explore")


class UsageError(ValueError):
    """Bad command-line input (reported without a traceback)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors for a known flag's bad value (no usage dump); unknown
    flags and missing required ones still show the usage."""

    def error(self, message: str):
        if message.startswith("argument "):
            head, _, rest = message.partition(": ")
            flag = head.removeprefix("argument ").split("/")[0]
            text = rest if rest.startswith(flag) else f"{flag}: {rest}"
            self.exit(2, f"{self.prog}: error: {text}\n")
        super().error(message)


def _numeric(parse):
    parse.numeric = True  # tested: every numeric flag's help states a default and a unit
    return parse


def _plain(value) -> str:
    """A number as the user typed it: plain float (never np.float64(...)), ints as ints."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    return repr(float(value)) if isinstance(value, float) or not float(value).is_integer() \
        else str(int(value))


def _float_parser(name: str, *, allow_zero: bool):
    """An argparse type: a finite number > 0 (or >= 0), the error naming the flag and value."""
    bound = ">= 0" if allow_zero else "positive"

    @_numeric
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and (value >= 0 if allow_zero else value > 0)):
            raise argparse.ArgumentTypeError(f"{name} must be {bound}, got {text}")
        return value
    return parse


def _positive_float(name: str):
    return _float_parser(name, allow_zero=False)


def _nonnegative_float(name: str):
    return _float_parser(name, allow_zero=True)


def _positive_int(name: str):
    @_numeric
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be a whole number, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be at least 1, got {text}")
        return value
    return parse


@_numeric
def _seed(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be a whole number, got {text!r}") from None


@_numeric
def _filter_kf(text: str) -> float | None:
    if text.lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f"--filter-kf accepts none or a bandwidth in rad/s > 0, got {text!r}")
    return value


@_numeric
def _margin(text: str) -> str | float:
    if text in ("body", "paper"):
        return text
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(
            f"--margin accepts body, paper or a distance in metres >= 0, got {text!r}")
    return value


@_numeric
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
    if text not in ALL_TASKS:
        raise argparse.ArgumentTypeError(
            f"unknown task {text!r}; valid tasks: {', '.join(ALL_TASKS)}")
    return text


#: One line per controller for ``--help`` (docs/run-contract.md).
CONTROLLER_HELP = ("de-ccm (the paper's method: CCM with disturbance estimation), ccm, rccm, "
                   "ad-ccm (the paper's baselines), lqr (a simple baseline: LQR about hover "
                   "along the plan, no metric, no disturbance compensation)")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``decm-mj run`` (docs/run-contract.md)."""
    steps = DEFAULT_TIME_STEPS
    p.add_argument("--task", type=_task_name, default="task1", metavar="TASK",
                   help=f"one of {', '.join(ALL_TASKS)} (default: task1)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="de-ccm",
                   help=f"{CONTROLLER_HELP} (default: de-ccm)")
    p.add_argument("--learning", default="none", metavar="NAME|PATH",
                   help=f"learned disturbance model: {', '.join(LEARNING_CASES)} or the path "
                        "of a learned-model file written by `decm-mj train --out` "
                        "(default: none)")
    p.add_argument("--metric", default="own", metavar="NAME|PATH",
                   help="contraction metric: own (the project's synthesized metric), authors "
                        "(the paper authors' published metric) or the path of a metric file "
                        "written by `decm-mj synth-ccm` (default: own)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="results folder (required); refused if it holds another flight "
                        "unless --overwrite")
    p.add_argument("--delay-ms", type=_nonnegative_float("--delay-ms"), default=0.0,
                   metavar="MS", help="input delay, ms (default: 0)")
    p.add_argument("--filter-kf", type=_filter_kf, default=None, metavar="K|none",
                   help="bandwidth k_f of the estimate's low-pass filter k_f/(s + k_f), "
                        "rad/s, or none (default: none)")
    p.add_argument("--eeb", type=_nonnegative_float("--eeb"), default=DEFAULT_EEB,
                   metavar="N", help="estimation error bound used after the first "
                                     f"estimator period, N (default: {_plain(DEFAULT_EEB)})")
    p.add_argument("--seed", type=_seed, default=0,
                   help="random seed of --start-noise and measurement noise, integer "
                        "(default: 0)")
    p.add_argument("--start-noise", type=_nonnegative_float("--start-noise"), default=0.0,
                   metavar="M", help="half-width of the uniform perturbation of the start "
                                     "position, m (default: 0)")
    p.add_argument("--duration", type=_positive_float("--duration"), default=None,
                   metavar="S", help="simulated time, s (default: the plan's arrival time)")
    p.add_argument("--sim-dt", type=_positive_float("--sim-dt"), default=steps.sim_dt,
                   metavar="S", help=f"physics step, s (default: {_plain(steps.sim_dt)})")
    p.add_argument("--control-dt", type=_positive_float("--control-dt"),
                   default=steps.control_dt, metavar="S",
                   help="control period (zero-order hold), a multiple of --sim-dt, s "
                        f"(default: {_plain(steps.control_dt)})")
    p.add_argument("--estimator-dt", type=_positive_float("--estimator-dt"),
                   default=steps.estimator_dt, metavar="S",
                   help="estimator period T_s (de-ccm), a multiple of --control-dt, s "
                        f"(default: {_plain(steps.estimator_dt)})")
    p.add_argument("--log-dt", type=_positive_float("--log-dt"), default=steps.log_dt,
                   metavar="S", help="logging period of rollout.npz and the recording, a "
                                     f"multiple of --control-dt, s (default: "
                                     f"{_plain(steps.log_dt)})")
    p.add_argument("--margin", type=_margin, default="body", metavar="body|paper|M",
                   help="planner clearance beyond each obstacle radius: body (the vehicle's "
                        "extent plus a tube, 0.4018 m), paper (0.2 m) or a distance in m "
                        "(default: body)")
    p.add_argument("--disturbance-sign", type=_sign, default=-1.0, metavar="-1|1",
                   help="sign of the paper's disturbance field, dimensionless: -1 (the "
                        "authors' code) or 1 (the paper's text) (default: -1)")
    p.add_argument("--backend", choices=BACKENDS, default="mujoco",
                   help="mujoco (mj_step) or ode (RK4 on the analytic model) "
                        "(default: mujoco)")
    p.add_argument("--adaptation-gain", type=_positive_float("--adaptation-gain"),
                   default=DEFAULT_ADAPTATION_GAIN, metavar="G",
                   help="Ad-CCM's Gamma (times I), dimensionless (default: "
                        f"{_plain(DEFAULT_ADAPTATION_GAIN)})")
    p.add_argument("--law", default="min-norm", metavar="min-norm|cancel",
                   help="control law of the contraction controllers: min-norm (the paper's) "
                        "or cancel (docs/control-laws.md) (default: min-norm)")
    p.add_argument("--motor-tau", type=_nonnegative_float("--motor-tau"), default=0.0,
                   metavar="S",
                   help="first-order thrust lag of each rotor, s (default: 0 = ideal thrust)")
    # -- predictor feedback and the actuation preset ---------------------------------
    p.add_argument("--predictor", default="none", metavar="none|model",
                   help="the contraction controllers' delay compensation: none, or model "
                        "(predict the state the assumed delay ahead with the controller's "
                        "model; docs/control-laws.md) (default: none)")
    p.add_argument("--assumed-delay-ms", type=_nonnegative_float("--assumed-delay-ms"),
                   default=None, metavar="MS",
                   help="the delay the predictor assumes, ms (default: --delay-ms)")
    p.add_argument("--assumed-motor-tau", type=_nonnegative_float("--assumed-motor-tau"),
                   default=0.0, metavar="S",
                   help="the motor lag the predictor models (needs --predictor model), s "
                        "(default: 0 = none)")
    p.add_argument("--actuation", default=None, metavar="PRESET",
                   help="a named actuation preset that sets --motor-tau and --delay-ms: "
                        "slow-motors (72 ms motor lag, 20 ms input latency) "
                        "(default: none)")
    p.add_argument("--measurement-noise", default=None, metavar="STD[,STD...]",
                   help="std of the Gaussian noise on the measured state: one value or 6 "
                        "comma-separated, in state units (m, rad, m/s, rad/s), seeded by "
                        "--seed (default: none)")
    p.add_argument("--mass-scale", type=_positive_float("--mass-scale"), default=1.0,
                   metavar="F",
                   help="plant mass / the controller's model mass, dimensionless (default: 1)")
    p.add_argument("--inertia-scale", type=_positive_float("--inertia-scale"), default=1.0,
                   metavar="F",
                   help="plant inertia / the controller's model inertia, dimensionless "
                        "(default: 1)")
    p.add_argument("--arm-scale", type=_positive_float("--arm-scale"), default=1.0,
                   metavar="F",
                   help="plant arm length / the controller's model arm length, "
                        "dimensionless (default: 1)")
    p.add_argument("--disturbance-scale", type=_positive_float("--disturbance-scale"),
                   default=1.0, metavar="F",
                   help="factor on the paper's disturbance field, dimensionless (default: 1)")
    p.add_argument("--no-recording", action="store_true",
                   help="write no recording.rrd (default: write it)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the flight already in --out (only the files its "
                        "manifest.json lists are removed) (default: refuse)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (default: show it)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="decm-mj", description="MuJoCo testbed for DE-CCM under learned dynamics. "
        "What each command writes: docs/run-contract.md.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    add_run_arguments(sub.add_parser("run", help="fly one task with one controller"))

    p = sub.add_parser("plan", help="plan a trajectory with the (learned) dynamics")
    p.add_argument("--task", type=_task_name, default="task1", metavar="TASK",
                   help=f"one of {', '.join(ALL_TASKS)} (default: task1)")
    p.add_argument("--learning", choices=LEARNING_CASES, default="none",
                   help="learned model in the planning dynamics (default: none)")
    p.add_argument("--margin", type=_margin, default="body", metavar="body|paper|M",
                   help="clearance beyond each obstacle radius: body (0.4018 m), paper "
                        "(0.2 m) or a distance in m (default: body)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for plan.npz, trajectory.npz, plan.json, plan.png (required)")

    from decm_mj.commands.synth_ccm import add_arguments as add_synth_arguments

    add_synth_arguments(sub.add_parser(
        "synth-ccm", help="synthesize and verify the contraction metric"))

    sub.add_parser("bounds", help="print the paper's bounds for the reference setup")

    p = sub.add_parser("train", help="train a learned disturbance model")
    p.add_argument("--model", choices=("poor", "moderate", "good"), required=True,
                   help="which model (required)")
    p.add_argument("--seed", type=_seed, default=0, help="training seed, integer (default: 0)")
    p.add_argument("--out", default=None, metavar="PATH.npz",
                   help="artifact path (default: models/MODEL.npz in the user cache, "
                        "$DECM_MJ_CACHE_DIR or ~/.cache/decm-mj)")
    p.add_argument("--dataset", default=None, metavar="PATH.npz",
                   help="exploration dataset for poor / moderate (default: the shipped one)")
    p.add_argument("--max-epochs", type=_positive_int("--max-epochs"), default=None,
                   metavar="N", help="cap on training epochs, count (default: the recipe's, "
                                     "150)")
    p.add_argument("--to-package", action="store_true",
                   help="developer only: replace the shipped model in decm_mj/data/models")

    p = sub.add_parser("explore", help="fly the nine exploration tasks and write a dataset")
    p.add_argument("--out", default=None, metavar="PATH.npz",
                   help="dataset path (default: datasets/exploration.npz in the user cache, "
                        "$DECM_MJ_CACHE_DIR or ~/.cache/decm-mj)")
    p.add_argument("--duration", type=_positive_float("--duration"), default=None,
                   metavar="S", help="simulated time per flight, s (default: each plan's "
                                     "arrival time)")
    p.add_argument("--to-package", action="store_true",
                   help="developer only: replace the shipped dataset in decm_mj/data/datasets")

    p = sub.add_parser("demo", help="fly tasks 1-3 with DE-CCM and write recordings")
    p.add_argument("--out", default="recordings", metavar="DIR",
                   help="folder the demo owns and resumes in (default: recordings)")
    p.add_argument("--learning", choices=LEARNING_CASES, default="none",
                   help="learned model (default: none)")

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
    p.add_argument("--out", default="results", metavar="DIR",
                   help="folder the suite owns and resumes in (default: results)")
    p.add_argument("--quick", action="store_true",
                   help="the short suite: task 1 without learning, a few minutes "
                        "(default: the full suite)")
    p.add_argument("--jobs", type=_positive_int("--jobs"), default=None, metavar="N",
                   help="worker processes, count (default: the number of CPUs)")
    p.add_argument("--ray", default=None, metavar="local|auto|ADDRESS",
                   help="run the flights on Ray: a local instance, or join a cluster "
                        "(default: the local process pool)")
    return parser


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "run":
        from decm_mj.commands.run import run_command

        return run_command(args)
    if args.command == "plan":
        from decm_mj.commands.plan import plan_command

        result, hit = plan_command(args.task, args.learning, args.out, margin=args.margin,
                                   with_hit=True)
        source = ("from the plan cache (solved earlier in "
                  f"{result.solve_time_s:.2f} s)" if hit else
                  f"solved in {result.solve_time_s:.2f} s")
        print(f"{args.task} / learning {args.learning}: J = {result.cost_J:.2f}, "
              f"T_a = {result.arrival_time_s:.3f} s, status {result.status}, {source} "
              f"-> {args.out}/plan.npz, plan.json, plan.png")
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

        train_command(args.model, args.out, seed=args.seed, dataset=args.dataset,
                      max_epochs=args.max_epochs, to_package=args.to_package)
        return 0
    if args.command == "explore":
        from decm_mj.commands.explore import explore_command
        from decm_mj.experiments.exploration import ExplorationSettings

        return explore_command(args.out, ExplorationSettings(duration=args.duration),
                               to_package=args.to_package)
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
    from contextlib import nullcontext

    from decm_mj.simulation.interrupt import deferred_interrupts

    parser = build_parser()
    args = parser.parse_args(argv)
    # in the commands that fly, Ctrl-C stops a flight at its next control sample and the
    # results are kept; elsewhere it stops the command at once
    flies = args.command in FLYING_COMMANDS
    try:
        with deferred_interrupts() if flies else nullcontext():
            code = _dispatch(args)
            sys.stdout.flush()  # a closed pipe shows here, not at the interpreter's exit
            return code
    except BrokenPipeError:
        # the reader of the output went away (e.g. `decm-mj run ... | head`): stop quietly;
        # files written so far stay, stdout is pointed at /dev/null for the interpreter's exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (UsageError, ValueError, FileNotFoundError, ConnectionError) as exc:
        # Bad input and invalid settings: one clear line, no traceback.
        print(f"decm-mj {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        from decm_mj.planning.planner import PlanningError

        if not isinstance(exc, PlanningError):
            raise
        # no plan for these settings (e.g. a margin that closes the way): nothing was flown
        print(f"decm-mj {args.command}: error: {exc}; nothing was flown or written "
              "(a smaller --margin may help)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside a flight
        print(f"decm-mj {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
