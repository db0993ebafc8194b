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
import difflib
import os
import re
import sys
from collections.abc import Sequence

from decm_mj.experiments.setting_kinds import Integer, Number
from decm_mj.experiments.setting_kinds import plain as _plain  # noqa: F401 (tested name)
from decm_mj.experiments.settings import (
    OUTPUTS,
    add_setting_argument,
    add_setting_arguments,
    argument_type,
)
from decm_mj.learning import TRAINED_MODEL_NAMES

#: Subcommands that fly: Ctrl-C ends their flight at the next control sample (exit 130).
FLYING_COMMANDS = ("run", "demo", "paper", "explore")


class UsageError(ValueError):
    """Bad command-line input (reported without a traceback)."""


class _Formatter(argparse.HelpFormatter):
    """argparse's help layout, wrapping only at spaces (``decm-mj``, ``k_f/(s + k_f)`` and
    ``docs/run-contract.md#glossary`` stay whole)."""

    def _split_lines(self, text, width):
        import textwrap

        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width,
                             break_on_hyphens=False, break_long_words=False)

    def _fill_text(self, text, width, indent):
        import textwrap

        return textwrap.fill(self._whitespace_matcher.sub(" ", text).strip(), width,
                             initial_indent=indent, subsequent_indent=indent,
                             break_on_hyphens=False, break_long_words=False)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors for a known flag's bad value (no usage dump); unknown
    flags and missing required ones still show the usage. A misspelled command, flag or
    choice gets a did-you-mean (:func:`suggestion`)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args=None, namespace=None):
        self._seen = list(sys.argv[1:] if args is None else args)  # for the suggestions
        return super().parse_known_args(args, namespace)

    def error(self, message: str):
        hint = self._hint(message)
        if message.startswith("argument "):
            head, _, rest = message.partition(": ")
            flag = head.removeprefix("argument ").split("/")[0]
            text = rest if rest.startswith(flag) else f"{flag}: {rest}"
            self.exit(2, f"{self.prog}: error: {text}{hint}\n")
        super().error(message + hint)

    def _flags(self) -> list[str]:
        return [s for a in self._actions for s in a.option_strings if s.startswith("--")]

    def _command_parser(self) -> argparse.ArgumentParser:
        """The parser of the subcommand named in the arguments (this one if none)."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                for token in getattr(self, "_seen", ()):
                    if token in action.choices:
                        return action.choices[token]
        return self

    def _hint(self, message: str) -> str:
        """"; did you mean ...?" for a misspelled choice (a command included) or flag."""
        if message.startswith("ambiguous option"):
            return ""  # argparse names the candidates
        choice = re.match(r".*invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:
            names = re.findall(r"'([^']*)'", choice.group(2))
            return suggestion(choice.group(1), names)
        parser = self._command_parser()
        known = set(parser._flags()) | set(self._flags())
        unknown = [t.split("=", 1)[0] for t in getattr(self, "_seen", ())
                   if t.startswith("--") and t.split("=", 1)[0] not in known]
        # a unique prefix of a flag is that flag (argparse's abbreviations)
        unknown = [t for t in unknown if sum(f.startswith(t) for f in known) != 1]
        hints = [suggestion(t, parser._flags()) for t in unknown]
        return "".join(f" ({t} is not a flag{h})" if h else f" ({t} is not a flag)"
                       for t, h in zip(unknown, hints, strict=True))


def suggestion(word: str, names) -> str:
    """"; did you mean 'x'?" naming the closest of ``names`` to a misspelled ``word``
    (difflib, similarity >= 0.6), "" when none is close."""
    close = difflib.get_close_matches(word, list(names), n=1, cutoff=0.6)
    if not close:
        return ""
    return f"; did you mean {close[0]}?" if word.startswith("-") else (
        f"; did you mean {close[0]!r}?")


def _positive_float(name: str):
    """An argparse type: a finite number > 0, the error naming the flag and the value."""
    return argument_type(Number(lo=0.0, lo_open=True), name)


def _nonnegative_float(name: str):
    """An argparse type: a finite number >= 0."""
    return argument_type(Number(lo=0.0), name)


def add_store_arguments(p: argparse.ArgumentParser) -> None:
    """``--flight-timeout``: the local pool's wall-clock limit per flight."""
    p.add_argument("--flight-timeout", type=_positive_float("--flight-timeout"), default=None,
                   metavar="S", help="stop a flight of the local pool that runs longer and "
                   "record it as timeout (flown again on the next run), wall-clock s "
                   "(default: 600 + 60 x its simulated seconds; docs/campaigns.md)")


def _positive_int(name: str):
    """An argparse type: a whole number >= 1."""
    return argument_type(Integer(lo=1), name)


_seed = argument_type(Integer(), "--seed")


#: Where the help sends a reader for its terms (EEB, k_f, RRE, T_s, X, ...).
GLOSSARY = ("Glossary of the terms (EEB, k_f, RRE, T_s, X, U, E, ...): docs/run-contract.md"
            "#glossary; every field of summary.json: docs/run-contract.md#summaryjson.")

#: The output flags of ``decm-mj run``: how the run is written and shown, not what is flown
#: (the run settings' flags come from :class:`decm_mj.experiments.settings.RunSettings`).
OUTPUT_FLAGS = ("--out", "--no-recording", "--overwrite", "--quiet")
#: The resource-limit flags of ``decm-mj run`` and ``sweep``: what is refused before
#: anything is allocated (decm_mj.experiments.budget), not what is flown.
LIMIT_FLAGS = ("--max-memory-gb", "--max-hours")


def add_limit_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """``--max-memory-gb`` and ``--max-hours`` (docs/run-contract.md, Resource limits)."""
    from decm_mj.experiments.budget import DEFAULT_MAX_HOURS, DEFAULT_MAX_MEMORY_GB

    p.add_argument("--max-memory-gb", type=_positive_float("--max-memory-gb"),
                   default=DEFAULT_MAX_MEMORY_GB, metavar="GB",
                   help=f"refuse {what} whose estimated memory is larger, before anything "
                        f"is allocated, GB (default: {DEFAULT_MAX_MEMORY_GB:g})")
    p.add_argument("--max-hours", type=_positive_float("--max-hours"),
                   default=DEFAULT_MAX_HOURS, metavar="H",
                   help=f"refuse {what} whose estimated compute time is longer, h "
                        f"(default: {DEFAULT_MAX_HOURS:g})")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``decm-mj run`` (docs/run-contract.md): one per run setting, generated
    from the settings' declarations in their groups, then the output flags."""
    out = add_setting_arguments(p)[OUTPUTS]
    out.add_argument("--out", required=True, metavar="DIR",
                     help="results folder (required); refused if it holds another flight "
                          "unless --overwrite")
    out.add_argument("--no-recording", action="store_true",
                     help="write no recording.rrd (default: write it)")
    out.add_argument("--overwrite", action="store_true",
                     help="replace the flight already in --out (only the files its "
                          "manifest.json lists are removed) (default: refuse)")
    out.add_argument("--quiet", action="store_true",
                     help="no progress bar (default: show it)")
    add_limit_arguments(out, "a flight")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="decm-mj", description="MuJoCo testbed for DE-CCM under learned dynamics. "
        "What each command writes: docs/run-contract.md.", epilog=GLOSSARY)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_run(sub)
    add_data_commands(sub)  # results as data: the block at the end of this module
    _add_plan(sub)
    _add_synth_ccm(sub)
    sub.add_parser("bounds", help="print the paper's bounds for the reference setup")
    _add_train(sub)
    _add_explore(sub)
    _add_demo(sub)
    _add_sweep(sub)
    add_plugins_command(sub)
    _add_paper(sub)
    return parser


def _add_run(sub) -> None:
    """``decm-mj run``."""
    add_run_arguments(sub.add_parser(
        "run", help="fly one task with one controller",
        usage="%(prog)s --out DIR [FLAG ...]  (decm-mj run --help: every flag, grouped)",
        description="Fly one task with one controller and write summary.json, rollout.npz, "
                    "recording.rrd and manifest.json into --out (docs/run-contract.md). "
                    "Exit status 0 for a flight that ends ok, 1 for another verdict, 2 for bad "
                    "input, 130 when interrupted.", epilog=GLOSSARY))


def _add_plan(sub) -> None:
    """``decm-mj plan``."""
    p = sub.add_parser("plan", help="plan a trajectory with the (learned) dynamics")
    add_setting_argument(p, "task")
    add_setting_argument(p, "learning", help="learned model in the planning dynamics: "
                         "{choices} or the path of a learned-model file written by "
                         "`decm-mj train --out`")
    add_setting_argument(p, "margin", help="clearance beyond each obstacle radius: body "
                         "(0.4018 m), paper (0.2 m) or a distance in m")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for plan.npz, trajectory.npz, plan.json, plan.png (required)")


def _add_synth_ccm(sub) -> None:
    """``decm-mj synth-ccm``."""
    from decm_mj.commands.synth_ccm import add_arguments as add_synth_arguments

    add_synth_arguments(sub.add_parser(
        "synth-ccm", help="synthesize and verify the contraction metric"))


def _add_train(sub) -> None:
    """``decm-mj train``."""
    p = sub.add_parser("train", help="train a learned disturbance model")
    p.add_argument("--model", choices=TRAINED_MODEL_NAMES, required=True,
                   help="which model (required)")
    p.add_argument("--seed", type=_seed, default=0, help="training seed, integer (default: 0)")
    p.add_argument("--out", default=None, metavar="PATH.npz",
                   help="artifact path (default: learned/MODEL.npz in the user cache, "
                        "$DECM_MJ_CACHE_DIR or ~/.cache/decm-mj)")
    p.add_argument("--dataset", default=None, metavar="PATH.npz",
                   help="exploration dataset for poor / moderate (default: the shipped one)")
    p.add_argument("--max-epochs", type=_positive_int("--max-epochs"), default=None,
                   metavar="N", help="cap on training epochs, count (default: the recipe's, "
                                     "150)")
    p.add_argument("--to-package", action="store_true",
                   help="developer only: replace the shipped model in decm_mj/data/learned")


def _add_explore(sub) -> None:
    """``decm-mj explore``."""
    p = sub.add_parser("explore", help="fly the nine exploration tasks and write a dataset")
    p.add_argument("--out", default=None, metavar="PATH.npz",
                   help="dataset path (default: datasets/exploration.npz in the user cache, "
                        "$DECM_MJ_CACHE_DIR or ~/.cache/decm-mj)")
    p.add_argument("--duration", type=_positive_float("--duration"), default=None,
                   metavar="S", help="simulated time per flight, s (default: each plan's "
                                     "arrival time)")
    p.add_argument("--to-package", action="store_true",
                   help="developer only: replace the shipped dataset in decm_mj/data/datasets")


def add_batch_arguments(p, what: str) -> None:
    """--batch-size and --batch-threads (the executor's batches, never a flight's setting)."""
    p.add_argument("--batch-size", type=_positive_int("--batch-size"), default=1, metavar="N",
                   help="fly up to N flights that can share a batch together in one worker, "
                        "on the batched closed loop (docs/batched-loop.md); the others fly "
                        f"alone in the same {what}; count (default: 1, no batches)")
    p.add_argument("--batch-threads", type=_positive_int("--batch-threads"), default=1,
                   metavar="T", help="MuJoCo batches flown at once in each worker, one "
                                     "thread each, count (default: 1)")


def _add_demo(sub) -> None:
    """``decm-mj demo``."""
    p = sub.add_parser("demo", help="fly tasks 1-3 with DE-CCM and write recordings")
    p.add_argument("--out", default="recordings", metavar="DIR",
                   help="folder the demo owns and resumes in (default: recordings)")
    add_setting_argument(p, "learning")
    add_setting_argument(p, "metric")
    add_batch_arguments(p, "demo")


def _add_sweep(sub) -> None:
    """``decm-mj sweep``."""
    from decm_mj.experiments.campaign.spec import DEFAULT_MAX_RUNS
    from decm_mj.experiments.store.record_modes import RECORD_MODES

    p = sub.add_parser("sweep", help="run a campaign of flights from a TOML SPEC")
    p.add_argument("spec", metavar="SPEC.toml")
    p.add_argument("--out", required=True, help="campaign directory")
    p.add_argument("--jobs", type=int, default=None,
                   help="local worker processes (default: the CPU count)")
    p.add_argument("--ray", default=None, metavar="local|auto|ADDRESS",
                   help="run on Ray: a local instance, or join a cluster")
    p.add_argument("--record", choices=RECORD_MODES, default="failed",
                   help="which flights keep rollout.npz and recording.rrd (default: failed)")
    p.add_argument("--max-runs", type=_positive_int("--max-runs"), default=DEFAULT_MAX_RUNS,
                   metavar="N", help="refuse a campaign of more flights, count (default: "
                                     f"{DEFAULT_MAX_RUNS})")
    add_batch_arguments(p, "campaign")
    add_limit_arguments(p, "a campaign")
    add_store_arguments(p)
    p.add_argument("--merge", action="store_true",
                   help="fly this SPEC into a store that holds another SPEC's campaign "
                        "(default: refuse)")
    p.add_argument("--lock-wait", type=_nonnegative_float("--lock-wait"), default=0.0,
                   metavar="S", help="wait up to S seconds for another process writing the "
                                     "same --out to finish, s (default: 0, refuse at once)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_paper(sub) -> None:
    """``decm-mj paper``."""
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
    add_batch_arguments(p, "suite")
    add_store_arguments(p)


def add_plugins_command(sub) -> None:
    """``decm-mj plugins`` (the listing) and ``decm-mj plugins new controller NAME``."""
    p = sub.add_parser("plugins", help="list the controllers, disturbance fields and tasks "
                                       "a flight can name, and where each comes from; "
                                       "`plugins new controller NAME` starts a new one",
                       epilog="How to write each kind: docs/plugins.md.")
    p.add_argument("--kind", choices=("controller", "disturbance", "task"), default=None,
                   help="list one kind only (default: all three)")
    actions = p.add_subparsers(dest="plugins_action", metavar="ACTION")
    new = actions.add_parser(
        "new", help="write a working plugin package to start from",
        description="Write a controller plugin package into a new folder: its module (a PD "
                    "tracker of the plan), its tests and its entry point in a pyproject.toml; "
                    "it flies as written (see the README.md it writes).")
    new.add_argument("new_kind", metavar="KIND", choices=("controller",),
                     help="what the plugin is: controller")
    new.add_argument("name", metavar="NAME", help="the plugin's name: lower-case letters, "
                     "digits, '-' and '_' (its module: NAME with '-' as '_')")
    new.add_argument("--out", metavar="DIR", default=None,
                     help="the new folder (default: ./NAME); refused if it exists")


def _plan(args: argparse.Namespace) -> int:
    """``decm-mj plan``: the plan and one line about it."""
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


def _dispatch(args: argparse.Namespace) -> int:
    if args.command in DATA_COMMANDS:  # the block at the end of this module
        return _dispatch_data(args)
    if args.command == "run":
        from decm_mj.commands.run import run_command

        return run_command(args)
    if args.command == "plan":
        return _plan(args)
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

        return demo_command(args.out, learning=args.learning, metric=args.metric,
                            batch_size=args.batch_size, batch_threads=args.batch_threads)
    if args.command == "sweep":
        from decm_mj.commands.sweep import sweep_command
        from decm_mj.experiments.budget import ResourceLimits

        return sweep_command(args.spec, args.out, jobs=args.jobs, ray=args.ray,
                             record=args.record, max_runs=args.max_runs,
                             progress=not args.quiet,
                             limits=ResourceLimits(args.max_memory_gb, args.max_hours),
                             batch_size=args.batch_size, batch_threads=args.batch_threads,
                             merge=args.merge, lock_wait_s=args.lock_wait,
                             flight_timeout_s=args.flight_timeout)
    if args.command == "plugins":
        if args.plugins_action == "new":
            from decm_mj.commands.plugins import new_plugin_command

            return new_plugin_command(args.new_kind, args.name, args.out)
        from decm_mj.commands.plugins import plugins_command

        return plugins_command(args.kind)
    if args.command == "paper":
        from decm_mj.commands.paper import paper_command

        return paper_command(args.out, quick=args.quick, jobs=args.jobs, ray=args.ray,
                             flight_timeout_s=args.flight_timeout,
                             batch_size=args.batch_size, batch_threads=args.batch_threads)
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


# ---------------------------------------------------------------------------------------
# Results as data: `timeseries` (rollouts as one Parquet table) and `recordings` (the
# recordings as one Rerun dataset on a loopback catalog server, queried to Arrow).
DATA_COMMANDS = ("timeseries", "recordings")
_WHERE_HELP = ("one boolean expression over the results table's columns selecting the "
               "flights, e.g. \"status = 'crashed' AND seed < 3\" (comparisons, AND/OR/NOT, "
               "IN, BETWEEN, LIKE, IS NULL, a few scalar functions; docs/results-as-data.md) "
               "(default: every flight)")


def add_data_commands(sub) -> None:
    p = sub.add_parser("timeseries", help="the logged series of a campaign or run folder as "
                       "one Parquet table (one row per sample per flight)")
    p.add_argument("folder", metavar="DIR", help="a campaign folder (results.parquet) or a run "
                   "folder (summary.json)")
    p.add_argument("--out", help="the Parquet file (default: DIR/timeseries.parquet)")
    p.add_argument("--where", help=_WHERE_HELP)
    p = sub.add_parser("recordings", help="serve a folder's recordings as one Rerun dataset "
                       "and query it")
    p.add_argument("folder", metavar="DIR", help="a campaign folder (results.parquet) or a run "
                   "folder (summary.json)")
    p.add_argument("--entity", action="append", metavar="PATH",
                   help="entity path or expression, repeatable (default: /energy/E)")
    p.add_argument("--component", default="Scalars:scalars",
                   help="component to keep, or 'all' (default: Scalars:scalars)")
    p.add_argument("--time", metavar="T0:T1", help="time range on sim_time, s, both ends "
                   "included (default: the whole flight)")
    p.add_argument("--where", help=_WHERE_HELP)
    p.add_argument("--out", metavar="FILE", help="write the result (.parquet or .csv) "
                   "(default: print the rows per flight)")
    p.add_argument("--serve", action="store_true", help="keep the server running after the "
                   "query until Ctrl-C (default: stop)")


def _dispatch_data(args: argparse.Namespace) -> int:
    from decm_mj.commands.data import recordings_command, timeseries_command

    if args.command == "timeseries":
        return timeseries_command(args.folder, args.out, args.where)
    return recordings_command(args.folder, args.entity or ["/energy/E"],
                              None if args.component == "all" else args.component,
                              args.time, args.where, args.out, args.serve)


if __name__ == "__main__":
    sys.exit(main())
