"""The command line explains itself: every flag has help with its default, numeric flags
state a unit, choices are listed, a known flag's bad value is one line without the usage."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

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
    # the parser's own check, or (a name a registry resolves: a task, a controller) the
    # resolved flight's, naming the flag; both before anything is planned or flown
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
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


# ---- grouped, defined, linked, forgiving, light ---------------------------------------

def test_run_help_is_grouped_as_the_settings_declare():
    from decm_mj.experiments.settings import RUN_GROUPS, declaration, setting_flags, setting_names

    p = subparser("run")
    groups = {g.title: g for g in p._action_groups}
    assert list(RUN_GROUPS) == [g.title for g in p._action_groups if g.title in RUN_GROUPS]
    for name in setting_names():
        group = declaration(name).group
        assert group in RUN_GROUPS, name
        flags = {s for a in groups[group]._group_actions for s in a.option_strings}
        assert set(setting_flags(name)) <= flags or declaration(name).output, name
    outputs = {s for a in groups["outputs"]._group_actions for s in a.option_strings}
    assert set(cli.OUTPUT_FLAGS) <= outputs
    text = p.format_help()
    assert [t for t in RUN_GROUPS if f"\n{t}:\n" in text] == list(RUN_GROUPS)


@pytest.mark.parametrize("term, definition", [
    (r"\bEEB\b", r"estimation error bound \(EEB"),
    (r"\bk_f\b", r"k_f is the bandwidth"),
    (r"\bRRE\b", r"RRE is the robust Riemann energy condition"),
    (r"\bT_s\b", r"sample period T_s"),
    (r"\bX\b", r"X is the state set"),
])
def test_run_help_defines_each_term_where_it_first_appears(term, definition):
    """The first occurrence of the term in the help lies in (or just after) its definition,
    within the same sentence."""
    text = help_text(subparser("run"))
    first = re.search(term, text).start()
    found = re.search(definition, text)
    assert found, definition
    sentence_start = text.rfind(". ", 0, found.start())
    assert sentence_start < first <= found.end(), (term, text[first - 80:first + 80])


def test_the_help_links_the_glossary():
    top = " ".join(cli.build_parser().format_help().split())
    run = help_text(subparser("run"))
    for text in (top, run):
        assert "docs/run-contract.md#glossary" in text
    contract = (Path(__file__).resolve().parent.parent / "docs" / "run-contract.md").read_text()
    glossary = contract[contract.index("\n## Glossary\n"):contract.index("\n## summary.json")]
    for term in ("**X**", "**U**", "**RRE**", "**T_s**", "**EEB**", "**k_f**", "**E**"):
        assert term in glossary, term


@pytest.mark.parametrize("argv, expected", [
    (["rnu", "--out", "x"], "did you mean 'run'?"),
    (["run", "--contoller", "de-ccm", "--out", "x"], "--contoller is not a flag; did you mean "
                                                     "--controller?"),
    (["run", "--contoller", "de-ccm"], "did you mean --controller?"),  # --out missing too
    (["run", "--backend", "mujuco", "--out", "x"], "did you mean 'mujoco'?"),
    (["sweep", "spec.toml", "--out", "x", "--rekord", "all"], "did you mean --record?"),
    (["plan", "--tsak", "task1", "--out", "x"], "did you mean --task?"),
])
def test_a_misspelled_command_flag_or_choice_gets_a_suggestion(argv, expected, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    assert expected in capsys.readouterr().err


def test_no_suggestion_for_a_word_close_to_nothing(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--zzzzzz", "--out", "x"])
    err = capsys.readouterr().err
    assert "--zzzzzz is not a flag)" in err and "did you mean" not in err


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"]])
def test_help_imports_no_heavy_library(argv):
    """The parser is built from light modules: --help loads neither the physics nor the
    numerical libraries (its speed: benchmarks/bench_cli_help.py)."""
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    code = (f"import sys\nfrom decm_mj import cli\ntry:\n    cli.main({argv!r})\n"
            "except SystemExit:\n    pass\nprint('HEAVY', [m for m in ('numba', 'mujoco', "
            "'torch', 'casadi', 'cvxpy', 'dm_control', 'scipy') if m in sys.modules])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(root)}, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "HEAVY []" in proc.stdout, proc.stdout[-300:]
