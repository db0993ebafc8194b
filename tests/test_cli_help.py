"""The command line explains itself: every flag has help with its default, numeric flags
state a unit, choices are listed, a known flag's bad value is one line without the usage."""

from __future__ import annotations

import argparse
import re

import pytest

from decm_mj import cli

UNITS = re.compile(r"(?<![\w/])(ms|s|m|N|rad/s|1/s|integer|count|dimensionless|GB|h)(?![\w/])")


def subparser(name: str) -> argparse.ArgumentParser:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def options(p: argparse.ArgumentParser):
    return [a for a in p._actions if a.option_strings and a.dest != "help"]


def help_text(p: argparse.ArgumentParser) -> str:
    return " ".join(p.format_help().split())  # unwrapped


def test_every_run_flag_states_its_default():
    p = subparser("run")
    for action in options(p):
        assert action.help and ("(default:" in action.help or action.required), action.dest


def test_every_numeric_run_flag_states_a_unit_in_help_output():
    p = subparser("run")
    text = help_text(p)
    numeric = [a for a in options(p) if getattr(a.type, "numeric", False)]
    assert len(numeric) >= 14
    for action in numeric:
        flag = action.option_strings[0]
        # the flag's own help entry in the rendered --help text
        start = text.index(f"{flag} {action.metavar or ''}".strip(), text.index("options:"))
        entry = text[start:start + len(" ".join(action.help.split())) + 60]
        assert "(default:" in entry, flag
        assert UNITS.search(action.help), f"{flag}: no unit in {action.help!r}"


def test_choices_are_listed():
    text = help_text(subparser("run"))
    for name in ("task1", "explore9", "de-ccm", "lqr", "moderate", "ode"):
        assert name in text
    assert "simple baseline" in text  # lqr is documented as what it is


def test_every_flag_of_every_command_has_help():
    for name in ("run", "plan", "synth-ccm", "train", "explore", "demo", "paper"):
        for action in options(subparser(name)):
            assert action.help, f"{name} {action.option_strings}"


@pytest.mark.parametrize("argv, expected", [
    (["run", "--margin", "foo", "--out", "x"], "--margin accepts body, paper or a distance"),
    (["run", "--margin", "-1", "--out", "x"], "got '-1'"),
    (["run", "--controller", "mpc", "--out", "x"], "--controller: unknown controller 'mpc'"),
    (["run", "--task", "task9", "--out", "x"], "valid tasks: task1"),
    (["run", "--delay-ms", "-3", "--out", "x"], "--delay-ms must be >= 0, got -3"),
    (["paper", "--jobs", "0"], "--jobs must be at least 1"),
])
def test_a_bad_value_of_a_known_flag_is_one_line(argv, expected, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "usage:" not in err, err
    assert expected in err and "np.float64" not in err


def test_numbers_in_messages_are_plain_floats():
    import numpy as np

    from decm_mj.planning.planner import resolve_margin

    assert cli._plain(np.float64(3.1)) == "3.1" and cli._plain(2e-4) == "0.0002"
    with pytest.raises(ValueError) as exc:
        resolve_margin(np.float64(-3.1))
    assert "-3.1" in str(exc.value) and "np.float64" not in str(exc.value)


def test_plan_says_when_it_came_from_the_cache(tmp_path, capsys):
    assert cli.main(["plan", "--task", "task1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "from the plan cache" in out and "solve " not in out


def test_a_closed_pipe_ends_quietly(tmp_path):
    """`decm-mj run ... | head -1`: no traceback and no error line when the reader leaves."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "decm_mj.cli", "run", "--duration", "0.2", "--quiet",
         "--no-recording", "--out", str(tmp_path / "x")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader goes away before the summary is printed
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert "Traceback" not in err and "error" not in err, err
    assert (tmp_path / "x" / "summary.json").exists()
