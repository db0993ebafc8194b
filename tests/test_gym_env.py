"""The Gymnasium face of the task suite: registration on ``import decm_mj``, Gymnasium's own
checker, the same observations as the dm_control suite, verdict-based termination and seeding
(``-v0``); normalized actions, the shaped reward, finite observation bounds and the ranking of
DE-CCM, hover and random actions (``-v1``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tasks
from decm_mj.params import QuadrotorParams, input_set
from decm_mj.suite.gym_env import (
    DEFAULT_GYM_CONTROL_DT,
    GYM_IDS,
    GYM_IDS_V1,
    Quad2DEnv,
    ShapedQuad2DEnv,
    ShapedReward,
    flat_observation,
    gym_id,
    observation_bounds,
    state_bounds,
)

ROOT = Path(__file__).resolve().parent.parent

HOVER = QuadrotorParams().hover_thrust
# -v0: the action space is the thrusts in N, as in the dm_control suite (not [-1, 1]); the
# observations are unbounded: two of the checker's advisory warnings, by design; and
# Gymnasium says that a -v1 exists when a -v0 id is made
pytestmark = [pytest.mark.filterwarnings(
    "ignore:.*(symmetric and normalized|infinity):UserWarning"),
    pytest.mark.filterwarnings("ignore:.*is out of date.*upgrading to version:DeprecationWarning")]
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


# ---- registration on `import decm_mj`, no GLFW without a display ------------------------

def _python(code: str, **env_changes) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (the worktree on the path); ``env_changes``: None
    removes a variable."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300, check=False)


def test_import_decm_mj_registers_both_versions_and_loads_no_physics():
    proc = _python(
        "import sys, gymnasium, decm_mj\n"
        "heavy = [m for m in ('numba', 'mujoco', 'dm_control', 'torch', 'casadi') "
        "if m in sys.modules]\n"
        "print('heavy', heavy)\n"
        "env = gymnasium.make('decm_mj/Task1-v1', reference='straight')\n"
        "print('v1', env.reset(seed=0)[0].shape, env.action_space)\n"
        "env = gymnasium.make('decm_mj/Explore2-v0', reference='straight')\n"
        "print('v0', env.reset(seed=0)[0].shape)\n", MUJOCO_GL="egl")
    assert proc.returncode == 0, proc.stderr
    assert "heavy []" in proc.stdout, proc.stdout
    assert "v1 (18,) Box(-1.0, 1.0, (2,), float32)" in proc.stdout, proc.stdout
    assert "v0 (18,)" in proc.stdout, proc.stdout


@pytest.mark.parametrize("imports", ["import decm_mj, gymnasium", "import gymnasium, decm_mj",
                                     "import decm_mj\nfrom gymnasium import make"])
def test_the_ids_exist_in_either_import_order(imports):
    proc = _python(imports + "\nimport gymnasium\nprint(sorted(gymnasium.registry)"
                   ".count('decm_mj/Task2-v1'), gymnasium.spec('decm_mj/Explore9-v0').id)\n")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1", "decm_mj/Explore9-v0"], proc.stdout


def test_import_decm_mj_alone_imports_no_gymnasium():
    proc = _python("import sys, decm_mj\nprint('gymnasium' in sys.modules)\n")
    assert proc.returncode == 0 and proc.stdout.strip() == "False", proc.stderr


def test_every_suite_task_has_a_v1_id():
    assert set(GYM_IDS_V1.values()) == set(tasks.ALL_TASKS)
    assert gym_id("task3", 1) == "decm_mj/Task3-v1"
    for env_id in GYM_IDS_V1:
        assert gymnasium.spec(env_id).entry_point == "decm_mj.suite.gym_env:ShapedQuad2DEnv"
    with pytest.raises(ValueError, match="unknown version 2"):
        gym_id("task1", 2)


def test_no_glfw_warning_without_a_display():
    """On Linux without DISPLAY and MUJOCO_GL, dm_control is imported without a rendering
    backend (no GLFW attempt); the environment is left as it was; a set MUJOCO_GL is used."""
    code = ("import os, decm_mj.suite.quad2d\n"
            "from dm_control import _render\n"
            "print('backend', _render.BACKEND, 'env', os.environ.get('MUJOCO_GL'))\n")
    proc = _python(code, DISPLAY=None, WAYLAND_DISPLAY=None, MUJOCO_GL=None)
    assert proc.returncode == 0, proc.stderr
    if sys.platform.startswith("linux"):
        assert "GLFW" not in proc.stderr, proc.stderr
        assert "backend off env None" in proc.stdout, proc.stdout
    proc = _python(code, DISPLAY=None, WAYLAND_DISPLAY=None, MUJOCO_GL="egl")
    assert proc.returncode == 0 and "backend egl env egl" in proc.stdout, proc.stderr


def test_the_display_rule():
    from decm_mj.suite.headless import lacks_display

    assert lacks_display({}, "linux")
    assert not lacks_display({"DISPLAY": ":0"}, "linux")
    assert not lacks_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert not lacks_display({"MUJOCO_GL": "glfw"}, "linux")
    assert not lacks_display({}, "darwin") and not lacks_display({}, "win32")


# ---- -v1: normalized actions, shaped reward, finite bounds ---------------------------

def test_gymnasium_checker_passes_without_warnings_on_v1():
    import warnings

    for env_id in ("decm_mj/Task1-v1", "decm_mj/Explore5-v1"):
        env = gymnasium.make(env_id, start_noise=0.1)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert not caught, [str(w.message) for w in caught]
        env.close()


def test_actions_map_onto_u_and_bad_ones_are_refused():
    env = ShapedQuad2DEnv("task1", reference="straight")
    np.testing.assert_array_equal(env.thrust([-1.0, 1.0]), [U.lo[0], U.hi[1]])
    np.testing.assert_allclose(env.thrust([0.0, 0.0]), (U.lo + U.hi) / 2, rtol=0, atol=1e-15)
    a = np.array([-0.3, 0.8])
    np.testing.assert_allclose(env.normalized(env.thrust(a)), a, rtol=0, atol=1e-15)
    # a float32 rounding beyond the bound is read as the bound
    np.testing.assert_array_equal(env.thrust([1.0 + 5e-7, -1.0 - 5e-7]), [U.hi[0], U.lo[1]])
    env.reset(seed=0)
    for bad in ([1.01, 0.0], [0.0, np.nan]):
        with pytest.raises(ValueError, match=r"\[-1, 1\].*ClipAction"):
            env.step(np.array(bad))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_v1_flies_exactly_as_v0_with_the_mapped_thrusts():
    v1 = ShapedQuad2DEnv("task1", start_noise=0.2)
    v0 = Quad2DEnv("task1", start_noise=0.2)
    o1, _ = v1.reset(seed=4)
    o0, _ = v0.reset(seed=4)
    np.testing.assert_array_equal(o1, o0)
    rng = np.random.default_rng(2)
    for _ in range(40):
        a = rng.uniform(-0.4, 0.2, 2).astype(np.float32)
        o1, _, t1, r1, _ = v1.step(a)
        o0, _, t0, r0, _ = v0.step(v1.thrust(a))
        np.testing.assert_array_equal(o1, o0)
        assert (t1, r1) == (t0, r0)


def _documented_reward(position_error: float, input_error: float) -> float:
    """docs/gymnasium.md's formula, written out: long-tail tracking (0.1 at 2 m beyond the
    5 cm bound), quadratic input term, weights 4/5 and 1/5."""
    d = max(0.0, position_error - 0.05) / 2.0
    tracking = 1.0 / (1.0 + (3.0 * d) ** 2)
    small_input = max(0.0, 1.0 - input_error ** 2)
    return tracking * (4.0 + small_input) / 5.0


def test_the_shaped_reward_is_the_documented_formula():
    reward = ShapedReward()
    assert reward(0.0, 0.0) == 1.0 and reward(0.05, 0.0) == 1.0
    assert reward.tracking(2.05) == pytest.approx(0.1, abs=1e-12)
    assert reward.tracking(4.05) == pytest.approx(1 / 37, abs=1e-12)
    assert reward.small_input(1.0) == 0.0 and reward.small_input(1.5) == 0.0
    for e_p in (0.0, 0.3, 1.0, 7.5):
        for e_a in (0.0, 0.4, 1.2):
            assert reward(e_p, e_a) == pytest.approx(_documented_reward(e_p, e_a), abs=1e-12)
    with pytest.raises(ValueError, match="position_margin"):
        ShapedReward(position_margin=0.0)


def test_the_reward_of_a_step_uses_the_position_error_and_the_reference_input():
    env = ShapedQuad2DEnv("task1", start_noise=0.2)
    obs, info = env.reset(seed=1)
    reference = env.dm_env.task.reference
    rng = np.random.default_rng(5)
    for _ in range(30):
        t = info["time_s"]
        a = rng.uniform(-0.5, 0.0, 2).astype(np.float32)
        _, u_ref = reference.sample(np.array([t]))
        a_ref = (u_ref[0] - (U.lo + U.hi) / 2) / ((U.hi - U.lo) / 2)
        obs, reward, _, _, info = env.step(a)
        e_p = float(np.hypot(*obs[12:14]))
        e_a = float(np.linalg.norm(a - a_ref) / np.sqrt(2))
        assert reward == pytest.approx(_documented_reward(e_p, e_a), abs=1e-12)
        assert 0.0 <= reward <= 1.0


def test_the_bounds_are_the_verdicts():
    """Every state beyond a face of the state bounds ends an episode; every state that goes
    on lies within them (random states drawn around the box)."""
    from decm_mj.simulation.verdicts import DEFAULT_ARENA, DEFAULT_BOUNDS, state_verdict

    low, high = state_bounds(DEFAULT_ARENA, DEFAULT_BOUNDS)
    inside = (low + high) / 2
    for i in range(6):
        for face, step in ((high, 1e-9), (low, -1e-9)):
            x = inside.copy()
            x[i] = face[i] + step * max(1.0, abs(face[i]))
            assert state_verdict(x, 0.0) is not None, (i, x)
    rng = np.random.default_rng(0)
    states = rng.uniform(1.2 * low - 1, 1.2 * high + 1, (20_000, 6))
    for x in states:
        if state_verdict(x, 0.0) is None:
            assert np.all((x >= low) & (x <= high)), x
    olow, ohigh = observation_bounds(DEFAULT_ARENA, DEFAULT_BOUNDS)
    np.testing.assert_array_equal(olow, np.concatenate([low, low, low - high]))
    np.testing.assert_array_equal(ohigh, np.concatenate([high, high, high - low]))


def test_observations_stay_in_bounds_and_the_verdicts_step_is_clipped():
    """A flip (full thrust on one rotor): every observation is in the space; the last one is
    the clipped state, the state as simulated in info."""
    env = ShapedQuad2DEnv("task1", reference="straight")
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    for _ in range(500):
        obs, _, terminated, truncated, info = env.step(np.array([1.0, -1.0], np.float32))
        assert obs in env.observation_space
        if terminated or truncated:
            break
        assert not info["clipped"]
    assert terminated and info["status"] == "flipped"
    assert info["clipped"] and abs(info["observation"][2]) >= np.pi / 2
    assert obs[2] == pytest.approx(np.sign(info["observation"][2]) * np.pi / 2, abs=0)


def test_a_reference_outside_the_bounds_is_refused():
    far = tasks.StraightLineReference((2.0, 0.0), (30.0, 0.0), 10.0)
    with pytest.raises(ValueError, match=r"reference leaves the observation bounds at t = "):
        ShapedQuad2DEnv("task1", reference=far)


def test_de_ccm_earns_more_than_hover_and_hover_more_than_random():
    """Per seeded episode of decm_mj/Task1-v1 (2 ms actions, DE-CCM's estimator period;
    3 s; 0.2 m start noise): DE-CCM's own commands > the hover thrust > random actions."""
    from decm_mj.suite.gym_baselines import (
        DeCcmPolicy,
        HoverPolicy,
        RandomPolicy,
        episode_return,
    )

    env = gymnasium.make("decm_mj/Task1-v1", control_dt=2e-3, time_limit=3.0, start_noise=0.2)
    de_ccm, hover = DeCcmPolicy(env), HoverPolicy(env)
    for seed in (0, 1):
        r_de_ccm = episode_return(env, de_ccm, seed)
        r_hover = episode_return(env, hover, seed)
        r_random = episode_return(env, RandomPolicy(seed), seed)
        assert r_de_ccm.status == "ok" and r_de_ccm.steps == r_hover.steps == 1500
        assert r_de_ccm.total_reward > r_hover.total_reward > r_random.total_reward, (
            seed, r_de_ccm, r_hover, r_random)
