"""The reference flights (benchmarks/reference_flights.py) stay bitwise equal to the rollouts
recorded in tests/data/reference_flights.json: a refactor that changes a number shows here.
Slow (16 full flights, about 1.5 min on 2 cores): run with ``-m slow``."""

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


@pytest.mark.slow
def test_reference_flights_are_bitwise_unchanged():
    script = _script()
    reference = json.loads(script.REFERENCE_FILE.read_text())
    flown = script.fly_all(list(reference))
    assert script.compare(reference, flown) == []
