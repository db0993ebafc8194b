"""The reference flights (benchmarks/reference_flights.py) stay bitwise equal to the rollouts
recorded in tests/data/reference_flights.json: a refactor that changes a number shows here.
The quick set (three one-second flights, tests/data/reference_flights_quick.json) runs by
default; the full set (16 flights, minutes on 2 cores) is slow: ``make test-slow``."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _script():
    spec = importlib.util.spec_from_file_location(
        "reference_flights", ROOT / "benchmarks" / "reference_flights.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reference_file_lists_every_flight():
    script = _script()
    reference = json.loads(script.REFERENCE_FILE.read_text())
    assert set(reference) == set(script.FLIGHTS)
    for name, entry in reference.items():
        assert entry["flags"] == script.FLIGHTS[name]
        assert {"t", "x", "u", "energy"} <= set(entry["arrays"]), name


def test_quick_reference_file_lists_every_quick_flight():
    script = _script()
    reference = json.loads(script.QUICK_REFERENCE_FILE.read_text())
    assert set(reference) == set(script.QUICK_FLIGHTS)
    for name, entry in reference.items():
        assert entry["flags"] == script.QUICK_FLIGHTS[name]
        assert "--duration" in entry["flags"], name
        assert {"t", "x", "u", "energy"} <= set(entry["arrays"]), name


def test_quick_reference_flights_are_bitwise_unchanged(capsys):
    """``reference_flights.py check --quick``: the command itself, exit 0 and every flight
    equal (its table says so)."""
    script = _script()
    assert script.main(["check", "--quick"]) == 0
    table = capsys.readouterr().out
    for name in script.QUICK_FLIGHTS:
        assert f"{name}" in table and "CHANGED" not in table


def test_reference_command_refuses_an_unknown_flight(capsys):
    script = _script()
    assert script.main(["check", "--quick", "no-such-flight"]) == 2
    assert "no-such-flight" in capsys.readouterr().err


@pytest.mark.slow
def test_reference_flights_are_bitwise_unchanged():
    script = _script()
    reference = json.loads(script.REFERENCE_FILE.read_text())
    flown = script.fly_all(list(reference))
    assert script.compare(reference, flown) == []
