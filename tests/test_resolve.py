"""A flight is resolved once: RunSettings are plain data, :func:`resolve` builds the task,
the controller's declaration, the disturbance field, the metric and learned model (on first
use) and the plan request, and nothing below it builds them again: counted over a
``decm-mj run`` and a small sweep, one of each per flight. The plan's identity is stated
by the plan request alone."""

from __future__ import annotations

import ast
import dataclasses
import pickle
from collections import Counter
from pathlib import Path

import pytest

from decm_mj import cli
from decm_mj.experiments import resolve as resolve_mod
from decm_mj.experiments.resolve import PlanRequest, resolve
from decm_mj.experiments.settings import RunSettings, setting_names
from decm_mj.simulation.mjcf import PlantMismatch

PACKAGE = Path(__file__).resolve().parent.parent / "decm_mj"
SHORT = 0.02  # s: a summary and a rollout


@pytest.fixture
def counted(monkeypatch):
    """Count the constructors of what a flight is made of (each still does its work)."""
    from decm_mj import learning, task_files
    from decm_mj.ccm import metric
    from decm_mj.controllers import registry
    from decm_mj.dynamics import catalog

    calls: Counter = Counter()

    def count(owner, name, key):
        real = getattr(owner, name)

        def counting(*args, **kwargs):
            calls[key] += 1
            return real(*args, **kwargs)

        monkeypatch.setattr(owner, name, counting)

    count(task_files, "resolve_task", "task")
    count(registry, "resolve_controller", "controller")
    count(catalog, "make_disturbance", "disturbance")
    count(learning, "load_learned_model", "learned model")
    count(metric, "load_metric", "metric")
    init = PlanRequest.__init__

    def request_init(self, *args, **kwargs):
        calls["plan request"] += 1
        init(self, *args, **kwargs)

    monkeypatch.setattr(PlanRequest, "__init__", request_init)
    return calls


KINDS = ("task", "controller", "disturbance", "learned model", "metric", "plan request")


def test_a_run_builds_each_part_of_its_flight_once(tmp_path, counted):
    code = cli.main(["run", "--learning", "good", "--duration", str(SHORT), "--out",
                     str(tmp_path / "run"), "--quiet", "--no-recording"])
    assert code == 0
    assert {k: counted[k] for k in KINDS} == dict.fromkeys(KINDS, 1)


def test_a_sweep_builds_each_part_once_per_flight(tmp_path, counted):
    from decm_mj.experiments.campaign import run_campaign

    spec = {"base": {"task": "task1", "learning": "good", "duration": SHORT},
            "grid": {"seed": [0, 1, 2]}}
    table = run_campaign(spec, tmp_path / "sweep", inline=True, progress=False,
                         record="none", report=False, log=lambda *_: None)
    assert table.num_rows == 3 and set(table["status"].to_pylist()) == {"ok"}
    assert {k: counted[k] for k in KINDS} == dict.fromkeys(KINDS, 3)


def test_a_batched_sweep_builds_each_part_once_per_flight(tmp_path, counted):
    """The flights of a batch are resolved once and set up by the flight's own set-up:
    grouping them, setting them up and flying them builds nothing again."""
    from decm_mj.experiments.campaign import run_campaign
    from decm_mj.experiments.store.batches import BATCHED

    spec = {"base": {"task": "task1", "learning": "good", "duration": SHORT},
            "grid": {"seed": [0, 1, 2]}}
    table = run_campaign(spec, tmp_path / "sweep", inline=True, batch_size=3, progress=False,
                         record="none", report=False, log=lambda *_: None)
    assert table.num_rows == 3 and set(table["status"].to_pylist()) == {"ok"}
    assert all(w.endswith(BATCHED) for w in table["worker"].to_pylist())
    assert {k: counted[k] for k in KINDS} == dict.fromkeys(KINDS, 3)


def test_run_settings_resolve_nothing(monkeypatch):
    """Constructing settings names no registry and reads no file: a name that cannot be
    resolved is refused by resolve, with its one-line message."""
    from decm_mj import task_files
    from decm_mj.controllers import registry
    from decm_mj.dynamics import catalog

    def refuse(*args, **kwargs):
        raise AssertionError("RunSettings resolved a name")

    for owner, name in ((task_files, "resolve_task"), (registry, "resolve_controller"),
                        (catalog, "make_disturbance")):
        monkeypatch.setattr(owner, name, refuse)
    s = RunSettings(task="no-such-task", controller="no_module:nothing", disturbance="gust")
    assert s.task == "no-such-task"
    monkeypatch.undo()
    with pytest.raises(ValueError, match="unknown task 'no-such-task'; valid tasks"):
        resolve(s)


def test_to_dict_and_from_dict_are_inverse_for_every_setting():
    s = RunSettings(task="task2", controller="ccm", filter_kf=None, delay_ms=5.0,
                    mismatch=PlantMismatch(mass=1.2), measurement_noise=(0.1,) * 6,
                    disturbance="gust", disturbance_options={"sigma": 0.4}, margin=0.3)
    d = s.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(RunSettings)}
    assert RunSettings.from_dict(d) == s
    assert RunSettings.from_dict({"filter_kf": "none", "mismatch": {"mass": 2}}) == \
        RunSettings(filter_kf=None, mismatch=PlantMismatch(mass=2.0))
    with pytest.raises(ValueError, match="unknown setting 'sede'"):
        RunSettings.from_dict({"sede": 1})
    with pytest.raises(ValueError, match="where: seed must be a whole number"):
        RunSettings.from_dict({"seed": 1.5}, where="where")


def test_a_flight_travels_to_a_worker_as_its_settings():
    flight = resolve(RunSettings(task="task2", learning="poor", seed=4))
    again = pickle.loads(pickle.dumps(flight))
    assert again is not flight and again.settings == flight.settings
    assert again.plan_request == flight.plan_request
    assert len(pickle.dumps(flight)) < 2000  # no model weights, no field tables


# ---- the plan's identity: one statement ---------------------------------------------
_IDENTITY = ("task", "learning", "margin", "state_margin", "reference")


def test_the_plan_request_is_equal_exactly_when_the_plan_is():
    base = RunSettings()
    request = resolve(base).plan_request
    assert request.identity == tuple(getattr(base, k) for k in _IDENTITY)
    changed = {"task": "task2", "learning": "poor", "margin": "paper", "state_margin": 0.1,
               "reference": "plan"}
    for name in _IDENTITY:
        assert resolve(dataclasses.replace(base, **{name: changed[name]})).plan_request \
            != request, name
    # every other setting flies the same plan
    others = {"seed": 3, "delay_ms": 10.0, "controller": "lqr", "duration": 1.0,
              "disturbance": "none", "eeb": 0.1, "backend": "ode"}
    assert set(others) <= set(setting_names()) - set(_IDENTITY)
    for name, value in others.items():
        assert resolve(dataclasses.replace(base, **{name: value})).plan_request == request


def test_only_resolve_makes_a_plan_request():
    """PlanRequest(...) is constructed in decm_mj/experiments/resolve.py alone, and no other
    module of the package restates the identity's five settings together."""
    makers, restated = [], []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "PlanRequest":
                makers.append(path.relative_to(PACKAGE).as_posix())
            if isinstance(node, ast.Tuple | ast.Set):
                names = {getattr(e, "attr", None) for e in node.elts}
                if {"task", "learning", "margin", "state_margin"} <= names:
                    restated.append(path.relative_to(PACKAGE).as_posix())
    assert makers == ["experiments/resolve.py"]
    assert set(restated) <= {"experiments/resolve.py"}, restated
    assert resolve_mod.PlanRequest is PlanRequest
