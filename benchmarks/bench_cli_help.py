"""Wall time of ``decm-mj --help`` and ``decm-mj run --help``, and of ``import decm_mj``.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_cli_help.py [--runs N]

Each command runs N times (default 7) in a fresh interpreter, as a user's shell starts it
(``python -m decm_mj.cli ...``); the table gives the median and the slowest run, s, and the
heavy libraries the command imported (none expected: numba, mujoco, torch, casadi, cvxpy,
dm_control, gymnasium).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("numba", "mujoco", "torch", "casadi", "cvxpy", "dm_control", "gymnasium")
COMMANDS = {
    "decm-mj --help": ["-m", "decm_mj.cli", "--help"],
    "decm-mj run --help": ["-m", "decm_mj.cli", "run", "--help"],
    "import decm_mj": ["-c", "import decm_mj"],
}
#: What each command imported, checked in one extra run per command.
_PROBE = ("import sys, runpy\nsys.argv = {argv!r}\ntry:\n    runpy.run_module('decm_mj.cli', "
          "run_name='__main__')\nexcept SystemExit:\n    pass\n"
          "print(' '.join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)\n")


def wall_times(args: list[str], runs: int, env: dict) -> list[float]:
    times = []
    for _ in range(runs):
        tic = time.perf_counter()
        subprocess.run([sys.executable, *args], env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - tic)
    return times


def imported(args: list[str], env: dict) -> str:
    if args[0] == "-c":
        code = f"{args[1]}\nimport sys\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules)" \
               ", file=sys.stderr)\n"
    else:
        code = _PROBE.format(argv=["decm-mj", *args[2:]], heavy=HEAVY)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=True)
    return proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "none"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="runs per command, count")
    n = parser.parse_args().runs
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    print(f"{'command':22s} {'median s':>9s} {'max s':>7s}  heavy imports")
    for name, args in COMMANDS.items():
        times = wall_times(args, n, env)
        print(f"{name:22s} {statistics.median(times):9.3f} {max(times):7.3f}  "
              f"{imported(args, env) or 'none'}")


if __name__ == "__main__":
    main()
