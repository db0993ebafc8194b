"""The disturbance catalog (decm_mj.dynamics.catalog): built-in names and options, the scale on
any field, the paper field's sign, the seed, and one error per bad plugin."""

from __future__ import annotations

import numpy as np
import pytest

from decm_mj.dynamics.body_forces import GustField, Push, has_body_force
from decm_mj.dynamics.catalog import DISTURBANCES, ScaledField, make_disturbance
from decm_mj.dynamics.disturbance import PaperDisturbance, ZeroDisturbance
from decm_mj.plugins import PluginError

X = np.array([4.0, 4.5, 0.1, 1.2, -0.4, 0.2])


def test_the_default_is_the_papers_field_bitwise():
    field, source = make_disturbance()
    assert field == PaperDisturbance(-1.0) and source.origin == "built-in"
    assert make_disturbance("paper", sign=1.0)[0] == PaperDisturbance(1.0)
    scaled, _ = make_disturbance("paper", scale=1.5)
    assert scaled == PaperDisturbance(-1.0, 1.5)  # the paper's fast path is kept


def test_builtins_take_their_options_and_the_flights_seed():
    gust, _ = make_disturbance("gust", {"sigma": 0.4}, seed=5)
    assert gust == GustField(sigma=0.4, seed=5)
    assert make_disturbance("gust", {"seed": 2}, seed=5)[0].seed == 2
    push, _ = make_disturbance("push", {"time": 1.0, "magnitude": 3.0, "channel": "matched"})
    assert push == Push(time=1.0, magnitude=3.0, channel="matched")
    assert isinstance(make_disturbance("none")[0], ZeroDisturbance)
    assert make_disturbance("constant", {"value": [0.1, -0.2]})[0](0.0, X) == pytest.approx(
        [0.1, -0.2])
    assert set(DISTURBANCES.builtin_names) == {"paper", "none", "gust", "push", "constant"}


def test_the_scale_multiplies_matched_and_body_parts():
    push = Push(time=0.0, duration=1.0, magnitude=2.0, angle_deg=0.0)
    scaled, _ = make_disturbance("push", {"time": 0.0, "duration": 1.0, "magnitude": 2.0},
                                 scale=2.5)
    assert isinstance(scaled, ScaledField) and has_body_force(scaled)
    assert scaled.body(0.5, X) == pytest.approx(2.5 * push.body(0.5, X))
    constant, _ = make_disturbance("constant", {"value": [0.2, 0.1]}, scale=2.0)
    assert constant(0.0, X) == pytest.approx([0.4, 0.2])
    assert constant.batch(np.stack([X, X])).shape == (2, 2)
    assert not has_body_force(constant)


@pytest.mark.parametrize("name, options, kwargs, fragment", [
    ("gust", {"sigma": -1.0}, {}, "gust sigma must be"),
    ("gust", {"colour": "red"}, {}, "rejected its options"),
    ("push", {}, {"sign": 1.0}, "applies to the paper's field only"),
    ("nope", {}, {}, "unknown disturbance 'nope'"),
    ("paper", {}, {"scale": 0.0}, "scale must be positive"),
    ("decm_mj.params:STATE_SET", {}, {}, "not a factory returning a field"),
    ("decm_mj.params:get_task", {"name": "task1"}, {}, "returned TaskSpec"),
    ("decm_mj.params:get_task", {"name": "nope"}, {}, "failed with options"),
])
def test_bad_disturbances_are_one_plugin_error(name, options, kwargs, fragment):
    with pytest.raises(PluginError, match=fragment):
        make_disturbance(name, options, **kwargs)
