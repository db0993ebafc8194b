"""The Gymnasium face of the task suite: registration, Gymnasium's own checker, the same
observations as the dm_control suite, verdict-based termination and seeding."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tasks
from decm_mj.params import QuadrotorParams, input_set
from decm_mj.suite.gym_env import (
    DEFAULT_GYM_CONTROL_DT,
    GYM_IDS,
    Quad2DEnv,
    flat_observation,
    gym_id,
)

HOVER = QuadrotorParams().hover_thrust
# the action space is the thrusts in N, as in the dm_control suite (not [-1, 1]); the
# observations are unbounded: two of the checker's advisory warnings, by design
pytestmark = pytest.mark.filterwarnings(
    "ignore:.*(symmetric and normalized|infinity):UserWarning")
U = input_set()


def _actions(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(HOVER + rng.uniform(-1.5, 1.5, (n, 2)), U.lo, U.hi)


def test_every_suite_task_has_a_registered_id():
    assert set(GYM_IDS.values()) == set(tasks.ALL_TASKS)
    assert gym_id("task1") == "decm_mj/Task1-v0" and gym_id("explore9") == "decm_mj/Explore9-v0"
    for env_id in GYM_IDS:
        assert env_id in gymnasium.registry


@pytest.mark.parametrize("env_id", sorted(GYM_IDS))
def test_gymnasium_checker_passes(env_id):
    env = gymnasium.make(env_id, start_noise=0.1).unwrapped  # the planned reference
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("control_dt", [2e-3, DEFAULT_GYM_CONTROL_DT])
def test_same_observations_as_the_dm_control_suite(control_dt):
    """Same control_dt, seed and actions: the observations agree to 1e-12 (both run the same
    MuJoCo steps; only the adapter's translation could differ)."""
    seed, n = 11, 60
    env = gymnasium.make("decm_mj/Task1-v0", control_dt=control_dt, start_noise=0.2)
    dm = tasks.load("task1", control_dt=control_dt, start_noise=0.2, random=seed)
    obs, _ = env.reset(seed=seed)
    ts = dm.reset()
    assert np.max(np.abs(obs - flat_observation(ts.observation))) <= 1e-12
    spec = dm.task.spec
    assert np.linalg.norm(obs[:2] - spec.state(spec.actual_start)[:2]) > 0  # the noise acts
    for a in _actions(n):
        obs, reward, terminated, truncated, info = env.step(a)
        ts = dm.step(a)
        assert np.max(np.abs(obs - flat_observation(ts.observation))) <= 1e-12
        assert reward == pytest.approx(ts.reward, abs=1e-12)
        assert (terminated or truncated) == ts.last()
    assert info["time_s"] == pytest.approx(n * control_dt, abs=1e-9)


def test_time_limit_truncates_with_status_ok():
    env = Quad2DEnv("task2", reference="straight", time_limit=0.05)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, info = env.step(np.full(2, HOVER))
        steps += 1
        done = terminated or truncated
    assert truncated and not terminated and info["status"] == "ok"
    assert steps == round(0.05 / DEFAULT_GYM_CONTROL_DT)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.full(2, HOVER))


def test_a_physical_verdict_terminates_with_the_verdict_in_info():
    """Full thrust on one rotor, none on the other: the vehicle rolls past pi/2 (flipped)
    well before the time limit."""
    env = Quad2DEnv("task1", reference="straight")
    env.reset(seed=0)
    for _ in range(500):
        _, _, terminated, truncated, info = env.step(np.array([U.hi[0], U.lo[1]]))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["status"] in ("flipped", "crashed", "diverged") and info["reason"]
    assert info["time_s"] < 5.0


def test_reset_seed_reproduces_the_start_and_seeds_differ():
    env = Quad2DEnv("explore2", reference="straight", start_noise=0.3)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ValueError, match="reset\\(seed"):
        Quad2DEnv("task1", random=0)


def test_the_docs_example_runs(capsys):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "gymnasium.md").read_text()
    (block,) = re.findall(r"```python\n(.*?)```", text, re.S)
    exec(compile(block, "docs/gymnasium.md", "exec"), {})
    out = capsys.readouterr().out
    assert re.search(r"\d+ steps, return [\d.]+, status \w+", out), out
