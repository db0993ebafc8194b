"""A TOML task with four obstacles through the testbed: its own MJCF scene, the plan around
its obstacles (cached by content), a DE-CCM flight with the collision audit and the
recording, and a dm-control environment that passes dm_env's conformance tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

import tasks
from decm_mj.cli import main
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.geometry import point_clearance
from decm_mj.params import OBSTACLES, QuadrotorParams
from decm_mj.planning.cache import cached_plan
from decm_mj.simulation.collision import CollisionAudit
from decm_mj.simulation.mjcf import MODEL_PATH, compile_model, model_ids, scene_for
from decm_mj.task_files import load_task_file

FOUR_POSTS = Path(__file__).resolve().parents[1] / "examples" / "task_files" / "four_posts.toml"


@pytest.fixture(scope="module")
def spec():
    return load_task_file(FOUR_POSTS)


def test_the_scene_is_built_from_the_task_s_obstacles(spec):
    assert len(spec.obstacles) == 4
    path = scene_for(spec)
    assert path != MODEL_PATH and scene_for(spec) == path  # content-addressed, written once
    model = compile_model(path, obstacles=spec.obstacles)  # validated against them
    names = [model.geom(g).name for g in model_ids(model).obstacle_geoms]
    assert names == [o.name for o in spec.obstacles]
    assert len(CollisionAudit(model).obstacle_geoms) == 4
    with pytest.raises(ValueError, match="obstacle geoms"):
        compile_model(path)  # against the reference scene's obstacles: refused
    assert scene_for(load_task_file_like_reference()) == MODEL_PATH


def load_task_file_like_reference():
    from decm_mj.params import get_task

    return get_task("task1")


def test_the_plan_avoids_the_task_s_obstacles_and_is_cached_by_content(spec):
    settings = resolve(RunSettings(task=str(FOUR_POSTS))).plan_request.planner_settings()
    assert settings.guess_waypoint == tuple(spec.guess_waypoint)
    result, key, _ = cached_plan(spec, None, settings)
    _, again, hit = cached_plan(spec, None, settings)
    assert again == key and hit
    _, other, _ = cached_plan(get_task1(), None,
                              resolve(RunSettings()).plan_request.planner_settings())
    assert other != key
    clearance = point_clearance(result.trajectory.x[:, :2], spec.obstacles)
    # the plan keeps the body margin (0.4018 m, the vehicle's extent plus a tube) from
    # every post, up to the planner's constraint tolerance between its knots (1 cm)
    assert clearance.min() > result.margin_m - 0.01
    np.testing.assert_allclose(result.trajectory.x[-1, :2], spec.target, atol=1e-6)


def get_task1():
    from decm_mj.params import get_task

    return get_task("task1")


def test_four_posts_flies_with_de_ccm(tmp_path, capsys):
    out = tmp_path / "four"
    code = main(["run", "--task", str(FOUR_POSTS), "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["status"] == "ok", summary.get("reason")
    assert summary["collided"] is False and summary["min_clearance_m"] > 0
    assert summary["arena"] == {"p_x": [-2.0, 12.0], "p_z": [-2.0, 12.0]}
    assert summary["final_position_error_m"] < 0.1
    assert (out / "recording.rrd").stat().st_size > 0


def test_the_recording_shows_the_task_s_obstacles(tmp_path, spec):
    from decm_mj.experiments.flight import run_flight
    from decm_mj.experiments.flight_files import write_outputs
    from decm_mj.experiments.settings import RunSettings

    result = run_flight(RunSettings(task=str(FOUR_POSTS), duration=0.2))
    write_outputs(result, tmp_path / "r")
    from decm_mj.recording import rrd

    strips = rrd.read_static(tmp_path / "r" / "recording.rrd", "world/obstacles",
                             "LineStrips2D:strips")
    assert len(strips) == 4
    for strip, post in zip(strips, spec.obstacles, strict=True):
        d = np.linalg.norm(np.asarray(strip) - post.center, axis=1)
        np.testing.assert_allclose(d, post.radius, atol=1e-6)


def test_a_task_file_loads_as_a_conforming_dm_control_environment(spec):
    env = tasks.load(str(FOUR_POSTS), reference="straight", random=0)
    assert env.task.arena.x_max == 12.0
    ids = model_ids(env.physics.model.ptr)
    assert len(ids.obstacle_geoms) == 4 != len(OBSTACLES)


class TestFourPostsConformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's conformance tests on the task file's environment (its own plan as the
    reference); episodes of 5 steps (10 ms at 2 ms) at hover thrust, so the action sequence
    runs through the end of two episodes."""

    def make_object_under_test(self):
        return tasks.load(str(FOUR_POSTS), control_dt=0.002, time_limit=0.01)

    def make_action_sequence(self):
        hover = 0.5 * QuadrotorParams().mass * QuadrotorParams().gravity
        for _ in range(12):
            yield np.array([hover, hover])


def test_a_task_file_is_a_gymnasium_environment_too():
    from decm_mj.suite.gym_env import Quad2DEnv

    env = Quad2DEnv(str(FOUR_POSTS), reference="straight")
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[:2], [0.0, 1.0])  # the task file's vehicle start
