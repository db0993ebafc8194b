"""Every run setting is defined once, by :class:`decm_mj.experiments.settings.RunSettings`:
its flag, SPEC key and glossary row are generated from the declaration, and its default
literal lives only in the module that owns the quantity."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import math
from pathlib import Path

import pytest

from decm_mj import cli
from decm_mj.controllers import DEFAULT_ADAPTATION_GAIN
from decm_mj.controllers.registry import CONTROLLERS, controller_spec
from decm_mj.dynamics.disturbance import DEFAULT_SIGN
from decm_mj.estimation.estimator import DEFAULT_EEB
from decm_mj.experiments.campaign import spec as campaign_spec
from decm_mj.experiments.settings import (
    RunSettings,
    declaration,
    glossary_rows,
    setting_flags,
    setting_names,
)
from decm_mj.params import DEFAULT_MOTOR_TAU, DEFAULT_TIME_STEPS

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "decm_mj"


def run_parser() -> argparse.ArgumentParser:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["run"]


def run_flags() -> set[str]:
    return {a.option_strings[0] for a in run_parser()._actions
            if a.option_strings and a.dest != "help"}


def test_every_run_setting_has_a_flag():
    flags = run_flags()
    for name in setting_names():
        for flag in setting_flags(name):
            assert flag in flags, f"run setting {name!r} has no flag {flag}"


def test_every_run_flag_is_a_setting_or_a_declared_output_flag():
    from_settings = {f for name in setting_names() for f in setting_flags(name)}
    unknown = run_flags() - from_settings - set(cli.OUTPUT_FLAGS) - set(cli.LIMIT_FLAGS)
    assert not unknown, ("flags neither a run setting nor an output or limit flag: "
                         f"{sorted(unknown)}")
    assert not from_settings & (set(cli.OUTPUT_FLAGS) | set(cli.LIMIT_FLAGS))


def test_the_flags_parse_to_the_settings_defaults():
    """`decm-mj run` without flags flies RunSettings() (progress aside)."""
    from decm_mj.commands.run import settings_from_args

    args = run_parser().parse_args(["--out", "x", "--quiet"])
    assert settings_from_args(args) == RunSettings()


def test_a_composite_setting_is_built_from_its_flags():
    from decm_mj.commands.run import settings_from_args
    from decm_mj.simulation.mjcf import PlantMismatch

    args = run_parser().parse_args(["--out", "x", "--mass-scale", "1.2", "--arm-scale", "0.9"])
    assert settings_from_args(args).mismatch == PlantMismatch(mass=1.2, arm=0.9)
    args = run_parser().parse_args(["--out", "x", "--mass-scale", "1"])
    assert settings_from_args(args).mismatch is None  # nominal


def test_spec_keys_are_the_run_settings():
    assert campaign_spec.SPEC_KEYS == setting_names()
    assert campaign_spec.ENGINE_FIELDS == setting_names(output=True) == ("progress",)
    # the campaign's own keys are not settings
    assert not set(campaign_spec._TOP_KEYS) & set(setting_names())
    assert not set(campaign_spec._RANDOM_KEYS) & set(setting_names())


def test_every_setting_is_accepted_by_a_spec_with_its_default():
    base = {}
    for name in setting_names():
        value = getattr(RunSettings(), name)
        if name != "seed":
            base[name] = "none" if value is None else value
    flights = campaign_spec.expand({"base": base, "grid": {"seed": [0, 1]}}).flights
    assert flights[0] == RunSettings() and flights[1] == RunSettings(seed=1)


def _summary_section() -> str:
    text = (ROOT / "docs" / "run-contract.md").read_text()
    return text[text.index("## summary.json"):text.index("## rollout.npz")]


def test_every_setting_has_its_generated_glossary_row():
    lines = set(_summary_section().splitlines())
    rows = glossary_rows()
    assert len(rows) == len(setting_names())
    missing = [row for row in rows if row not in lines]
    assert not missing, ("docs/run-contract.md: regenerate the settings' rows with "
                         f"decm_mj.experiments.settings.glossary_rows(): {missing}")


def test_every_setting_declares_a_help_text_a_unit_and_a_meaning():
    for name in setting_names():
        d = declaration(name)
        assert d.help and d.unit and d.meaning and d.label, name


# ---- no default literal of a run setting outside its owner ----------------------------

#: (what, how a parameter or field is named, the owner's default, the owner module)
KNOWN_DEFAULTS = [
    ("disturbance sign", lambda n: "sign" in n, DEFAULT_SIGN, "decm_mj/dynamics/disturbance.py"),
    ("EEB", lambda n: n == "eeb" or n.endswith("_eeb"), DEFAULT_EEB,
     "decm_mj/estimation/__init__.py"),
    ("adaptation gain", lambda n: "adaptation_gain" in n, DEFAULT_ADAPTATION_GAIN,
     "decm_mj/controllers/__init__.py"),
    ("motor lag", lambda n: "motor_tau" in n, DEFAULT_MOTOR_TAU, "decm_mj/params.py"),
    *[(f"time step {step}", lambda n, step=step: n == step,
       getattr(DEFAULT_TIME_STEPS, step), "decm_mj/params.py")
      for step in ("sim_dt", "control_dt", "estimator_dt", "log_dt")],
]
#: Known remaining copies, in modules this change does not own (each one to go).
KNOWN_COPIES: set[tuple[str, str]] = {
    # not the run setting's default: the lag the controller does not model (zero when none)
    ("decm_mj/simulation/certificate.py", "unmodelled_motor_tau_s"),
}


def _number(node) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float) \
            and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        inner = _number(node.operand)
        return None if inner is None else -inner
    return None


def _defaults(tree) -> list[tuple[str, object]]:
    """(name, default node) of every parameter default and class-level field default."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            args = node.args
            positional = [*args.posonlyargs, *args.args]
            for arg, default in zip(positional[len(positional) - len(args.defaults):],
                                    args.defaults, strict=True):
                found.append((arg.arg, default))
            for arg, default in zip(args.kwonlyargs, args.kw_defaults, strict=True):
                if default is not None:
                    found.append((arg.arg, default))
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name) \
                        and item.value is not None:
                    found.append((item.target.id, item.value))
        elif isinstance(node, ast.Call):  # field(default=...), e.g. in a setting's field()
            for kw in node.keywords:
                if kw.arg == "default":
                    found.append(("default", kw.value))
    return found


def test_no_default_literal_of_a_run_setting_outside_its_owner():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for name, node in _defaults(ast.parse(path.read_text(), rel)):
            value = _number(node)
            if value is None:
                continue
            for what, matches, default, owner in KNOWN_DEFAULTS:
                if matches(name) and math.isclose(value, default, rel_tol=0, abs_tol=0) \
                        and rel != owner and (rel, name) not in KNOWN_COPIES:
                    offenders.append(f"{rel}: {name} = {value} ({what}; owner {owner})")
    assert not offenders, offenders


def test_the_cli_copies_no_registry_by_hand():
    """The choices and defaults the CLI shows come from their owners (no literal copy)."""
    from decm_mj.experiments.store.record_modes import RECORD_MODES
    from decm_mj.learning.recipes import TRAINED_MODEL_NAMES

    tree = ast.parse((PACKAGE / "cli.py").read_text())
    literals = {node.value for node in ast.walk(tree) if isinstance(node, ast.Constant)}
    assert campaign_spec.DEFAULT_MAX_RUNS not in literals
    assert not set(TRAINED_MODEL_NAMES) & literals
    copies = [ast.unparse(node) for node in ast.walk(tree)
              if isinstance(node, ast.Tuple | ast.List) and node.elts
              and all(isinstance(e, ast.Constant) for e in node.elts)
              and {e.value for e in node.elts} & set(RECORD_MODES)]
    assert not copies, copies
    sub = next(a for a in cli.build_parser()._actions
               if isinstance(a, argparse._SubParsersAction))
    train = {a.dest: a for a in sub.choices["train"]._actions}
    sweep = {a.dest: a for a in sub.choices["sweep"]._actions}
    assert tuple(train["model"].choices) == TRAINED_MODEL_NAMES
    assert tuple(sweep["record"].choices) == RECORD_MODES
    assert sweep["max_runs"].default == campaign_spec.DEFAULT_MAX_RUNS


# ---- the controllers' declarations and their settings --------------------------------

def test_the_controller_choices_come_from_the_declarations():
    from decm_mj.controllers import CONTROLLER_NAMES

    action = next(a for a in run_parser()._actions if a.dest == "controller")
    assert CONTROLLER_NAMES == tuple(s.name for s in CONTROLLERS)
    assert all(name in action.help for name in CONTROLLER_NAMES)  # plugins: not a choice list
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        controller_spec("pid")


def test_the_flight_does_not_branch_on_controller_names():
    tree = ast.parse((PACKAGE / "experiments" / "flight.py").read_text())
    names = {s.name for s in CONTROLLERS}
    used = sorted({node.value for node in ast.walk(tree)
                   if isinstance(node, ast.Constant) and node.value in names})
    assert not used, used


@pytest.mark.parametrize("kwargs, fragment", [
    ({"state_margin": 0.5}, "state margin must be >= 0 and < 0.5, got 0.5"),
    ({"state_margin": -0.1}, "state margin must be >= 0 and < 0.5, got -0.1"),
    ({"predictor": "kalman"}, "unknown predictor 'kalman'"),
    ({"controller": "lqr", "predictor": "model"}, "predictor 'model' applies to de-ccm"),
    ({"controller": "lqr", "law": "cancel"}, "law 'cancel' applies to de-ccm"),
    ({"assumed_delay_ms": 5.0}, "applies with a predictor only"),
    ({"predictor": "model", "assumed_delay_ms": -1.0},
     "assumed delay must be none or >= 0, got -1"),
])
def test_bad_values_of_the_settings_are_named_when_resolved(kwargs, fragment):
    from decm_mj.experiments.resolve import resolve

    with pytest.raises(ValueError) as exc:
        resolve(RunSettings(**kwargs))
    assert fragment in str(exc.value)


def test_the_predictor_reaches_the_builder_only_when_set():
    assert RunSettings().builder_options() == {}
    s = RunSettings(predictor="model", delay_ms=10.0)
    assert s.builder_options() == {"predictor": "model", "assumed_delay": 0.01}
    s = RunSettings(predictor="model", delay_ms=10.0, assumed_delay_ms=4.0)
    assert s.builder_options() == {"predictor": "model", "assumed_delay": 0.004}


def test_a_zero_state_margin_keeps_the_planner_settings_and_the_plan_key():
    from decm_mj.experiments.resolve import resolve
    from decm_mj.planning.planner import PlannerSettings

    request = resolve(RunSettings(margin="body", state_margin=0.0)).plan_request
    assert request.planner_settings() == PlannerSettings(margin="body")


@pytest.mark.parametrize("argv, named", [
    (["--state-margin", "0.5"], "--state-margin must be >= 0 and < 0.5, got 0.5"),
    (["--predictor", "kalman"], "--predictor: invalid choice: 'kalman'"),
    (["--assumed-delay-ms", "-2"], "--assumed-delay-ms must be none or >= 0, got -2"),
])
def test_bad_flags_are_one_line(argv, named, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", "--out", "x", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err, err


def test_the_summary_states_the_controller_settings(tmp_path):
    from decm_mj.experiments.flight_files import run_and_write

    s = run_and_write(RunSettings(controller="lqr", duration=0.01), tmp_path / "lqr",
                      recording=False)
    assert s["state_margin"] == 0.0 and s["predictor"] is None
    assert s["assumed_delay_ms"] is None
    s = run_and_write(RunSettings(controller="ccm", duration=0.01), tmp_path / "ccm",
                      recording=False)
    assert s["predictor"] == "none" and s["assumed_delay_ms"] is None


def test_run_settings_are_frozen_dataclasses_with_a_declaration_per_field():
    for f in dataclasses.fields(RunSettings):
        assert "setting" in f.metadata, f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        RunSettings().seed = 3  # type: ignore[misc]
