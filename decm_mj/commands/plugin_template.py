"""``decm-mj plugins new controller NAME``: a working controller plugin package to start from.

:func:`new_controller_package` writes, into a new folder (default ``./NAME``)::

    NAME/
      pyproject.toml          the distribution NAME, its entry point decm_mj.controllers: NAME
      README.md               how to fly it (run, sweep), test it and install it
      MODULE/__init__.py      MODULE = NAME with "-" as "_"
      MODULE/control.py       the controller (a PD tracker of the plan) and its factory
      tests/test_control.py   its tests: options, the first sample, a short flight

The controller flies as written: ``PYTHONPATH=NAME decm-mj run --controller
MODULE.control:make_controller`` (or ``--controller NAME`` after ``pip install -e NAME``);
docs/plugins.md is the contract it implements.
"""

from __future__ import annotations

import importlib.util
import keyword
import re
from pathlib import Path
from string import Template

#: What a plugin name may be: lower-case letters, digits, "-" and "_", starting with a letter.
NAME_PATTERN = re.compile(r"[a-z][a-z0-9_-]*")

PYPROJECT = Template('''\
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "$name"
version = "0.1.0"
description = "A decm-mj controller plugin: $name"
requires-python = ">=3.11"
dependencies = ["decm-mj", "numpy"]

[project.optional-dependencies]
test = ["pytest"]

# decm-mj finds the controller by this name once the package is installed
# (`decm-mj run --controller $name`, `decm-mj plugins`)
[project.entry-points."decm_mj.controllers"]
$name = "$module.control:make_controller"

[tool.setuptools]
packages = ["$module"]
''')

README = Template('''\
# $name: a decm-mj controller plugin

Written by `decm-mj plugins new controller $name`. The controller is `$module/control.py`: a
PD tracker of the plan (a starting point: it does not estimate the disturbance). The contract
it implements (the factory's context, `reset`, `command` and every field of `ControlOutput`)
is decm-mj's docs/plugins.md.

Fly it without installing (from the folder that holds `$name/`):

```
PYTHONPATH=$name decm-mj run --controller $module.control:make_controller --out runs/$name
PYTHONPATH=$name decm-mj run --controller $module.control:make_controller \\
    --controller-option kp=9 --controller-option kd=6 --duration 3 --out runs/$name-kp9
```

Compare it with DE-CCM in a campaign (`spec.toml`, then
`PYTHONPATH=$name decm-mj sweep spec.toml --out campaigns/$name`):

```toml
name = "$name-vs-de-ccm"
[base]
task = "task1"
[grid]
controller = ["de-ccm", "$module.control:make_controller"]
```

Test it: `PYTHONPATH=$name python -m pytest $name/tests`.

Install it (an editable install: edits fly again) and fly it by its entry-point name:
`pip install -e $name`, then `decm-mj plugins` lists it and
`decm-mj run --controller $name --out runs/$name`.
''')

INIT = Template('''\
"""$name: a decm-mj controller plugin (the controller: :mod:`$module.control`)."""
''')

CONTROL = Template('''\
"""The controller of $name: a PD tracker of the plan, flown with
``decm-mj run --controller $module.control:make_controller`` (or ``--controller $name`` once
installed: the entry point of pyproject.toml).

decm-mj calls :func:`make_controller` once per flight with a read-only context (the task, the
plan to track, the nominal plant parameters, the control period, the seed, the options of
``--controller-option KEY=VALUE``); the controller it returns is reset once, then asked for a
command at every control sample. What each call gets and must return: docs/plugins.md of
decm-mj (*The controller contract*).

The law: a near-level PD on the position error with the plan's input u*(t) as feed-forward,
and a fast inner loop on the roll angle; the command is clipped to U = [0, 1.5 m g] per rotor.
It does not estimate the disturbance (DE-CCM does): a starting point to change.
"""

from __future__ import annotations

import math

import numpy as np

from decm_mj.params import input_set
from decm_mj.types import ControlOutput

#: The options (``--controller-option KEY=VALUE``) and their defaults: kp (1/s^2), kd (1/s).
OPTIONS = {"kp": 16.0, "kd": 8.0}
#: The roll loop's gains (1/s^2, 1/s) and the largest roll angle the position loop asks (rad).
ROLL_KP, ROLL_KD, MAX_ROLL = 100.0, 20.0, 0.5


class Controller:
    """The PD tracker (decm_mj.types.Controller: name, rate, reset, command)."""

    name = "$name"
    rate = math.nan  # no contraction rate: the certificate's energy part is null

    def __init__(self, reference, params, kp: float, kd: float) -> None:
        self.reference = reference
        self.m, self.g = params.mass, params.gravity
        self.j_over_l = params.inertia / params.arm
        self.kp, self.kd = kp, kd
        box = input_set(params)
        self.lo, self.hi = box.lo, box.hi
        self.max_error = 0.0

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        """Called once before the flight (t0 s, x0 (6,), control_dt s)."""
        self.max_error = 0.0

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        """The command at time t (s) for the measured state x (6,)."""
        xs, us = self.reference.sample(np.array([t]))
        x_ref, u_ref = xs[0], us[0]
        e = x - x_ref
        self.max_error = max(self.max_error, float(np.hypot(e[0], e[1])))
        phi_des = float(np.clip(x_ref[2] + (self.kp * e[0] + self.kd * e[3]) / self.g,
                                -MAX_ROLL, MAX_ROLL))
        collective = float(u_ref.sum()) - self.m * (self.kp * e[1] + self.kd * e[4])
        roll_acc = -ROLL_KP * (x[2] - phi_des) - ROLL_KD * (x[5] - x_ref[5])
        diff = float(u_ref[0] - u_ref[1]) + roll_acc * self.j_over_l
        raw = np.array([0.5 * (collective + diff), 0.5 * (collective - diff)])
        u = np.clip(raw, self.lo, self.hi)
        return ControlOutput(u=u, x_ref=x_ref, u_ref=u_ref, saturated=bool(np.any(u != raw)))

    def summary_fields(self) -> dict:
        """Extra fields of the flight's summary.json (called after the flight)."""
        return {"${module}_max_position_error_m": self.max_error}


def make_controller(context) -> Controller:
    """The factory (``context``: decm_mj.controllers.plugin.ControllerContext). A ValueError
    naming a bad option is one line and exit 2 before anything flies."""
    unknown = sorted(set(context.options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown option {unknown[0]!r}; valid: {', '.join(OPTIONS)}")
    gains = {**OPTIONS, **context.options}
    for key, value in gains.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"option {key} must be a finite number > 0, got {value!r}")
    return Controller(context.reference, context.params, float(gains["kp"]),
                      float(gains["kd"]))


make_controller.description = "a PD tracker of the plan ($name)"
''')

TEST = Template('''\
"""Tests of the $name controller: its options, its first sample against decm-mj's contract,
a short flight through ``decm-mj run``. Run: ``PYTHONPATH=$name python -m pytest $name/tests``
(the package on the path)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from decm_mj.controllers.plugin import ControllerContext, check_first_sample
from decm_mj.params import ALL_TASKS, QuadrotorParams
from decm_mj.suite.reference import StraightLineReference
from $module.control import make_controller

TARGET = "$module.control:make_controller"


def context(**options) -> ControllerContext:
    task = ALL_TASKS["task1"]
    reference = StraightLineReference(task.planned_start, task.target, 10.0)
    return ControllerContext(task=task, reference=reference, params=QuadrotorParams(),
                             control_dt=2e-4, seed=0, options=options)


@pytest.mark.parametrize("options, message", [({"bogus": 1}, "unknown option 'bogus'"),
                                              ({"kp": -1.0}, "kp must be"),
                                              ({"kd": math.nan}, "kd must be")])
def test_bad_options_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        make_controller(context(**options))


def test_the_first_sample_meets_the_contract():
    """decm-mj's own check before a flight: reset, then one command (shapes, finite)."""
    ctx = context()
    x0 = ctx.task.state(ctx.task.actual_start)
    check_first_sample(make_controller(ctx), "$name", 0.0, x0, ctx.control_dt)


def test_on_the_plan_the_command_is_the_plan_s_input():
    ctx = context(kp=4.0)
    controller = make_controller(ctx)
    x_ref, u_ref = ctx.reference.sample(np.array([3.0]))
    controller.reset(0.0, x_ref[0], ctx.control_dt)
    out = controller.command(3.0, x_ref[0])
    np.testing.assert_allclose(out.u, u_ref[0], atol=1e-12)
    assert not out.saturated


def test_it_flies_through_decm_mj_run(tmp_path):
    from decm_mj.cli import main

    code = main(["run", "--controller", TARGET, "--duration", "1", "--quiet",
                 "--no-recording", "--out", str(tmp_path / "run")])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert code == 0 and summary["status"] == "ok"
    assert summary["${module}_max_position_error_m"] > 0
''')


def package_names(name: str) -> tuple[str, str]:
    """(distribution and entry-point name, module name) of a plugin name; ValueError naming
    a name that is not lower-case letters, digits, "-" and "_" starting with a letter, or
    whose module is a Python keyword or importable already."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ValueError(f"plugin name {name!r} must be lower-case letters, digits, '-' and "
                         "'_', starting with a letter (e.g. my-pd)")
    module = name.replace("-", "_")
    if keyword.iskeyword(module) or importlib.util.find_spec(module) is not None:
        raise ValueError(f"plugin name {name!r}: a module named {module!r} is importable "
                         "already (or is a keyword); choose another name")
    return name, module


def new_controller_package(name: str, out: str | Path | None = None) -> list[Path]:
    """Write the controller package of ``name`` into the new folder ``out`` (default
    ``./name``); returns the files written. ValueError for a bad name or a folder that
    exists (nothing is written then)."""
    name, module = package_names(name)
    folder = Path(name if out is None else out)
    if folder.exists():
        raise ValueError(f"{folder} exists; the package goes into a new folder (--out DIR)")
    files = {
        folder / "pyproject.toml": PYPROJECT,
        folder / "README.md": README,
        folder / module / "__init__.py": INIT,
        folder / module / "control.py": CONTROL,
        folder / "tests" / "test_control.py": TEST,
    }
    for path, template in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(template.substitute(name=name, module=module))
    return list(files)


__all__ = ["NAME_PATTERN", "new_controller_package", "package_names"]
