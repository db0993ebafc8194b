"""TOML task files (decm_mj.task_files): the example file reads into a TaskSpec with its
scene, and every impossible geometry is one error naming the file and the problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from decm_mj.params import VEHICLE, Obstacle
from decm_mj.task_files import TaskFileError, load_task_file

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "task_files" / "four_posts.toml"
BASE = EXAMPLE.read_text()


def test_the_example_task_file_reads_with_its_four_obstacles():
    spec = load_task_file(EXAMPLE)
    assert spec.name == "four-posts" and spec.tags == ("file",)
    assert spec.actual_start == (0.0, 1.0) and spec.planned_start == (1.0, 1.0)
    assert spec.target == (9.0, 9.0) and spec.horizon == (8.0, 18.0)
    assert spec.obstacles[3] == Obstacle("post4", 4.2, 8.0, 0.4) and len(spec.obstacles) == 4
    assert spec.arena == (-2.0, 12.0, -2.0, 12.0)
    assert spec.position_box == ((0.0, 10.0), (0.0, 10.0))
    assert spec.source == str(EXAMPLE.resolve()) and not spec.is_reference_scene


def _variant(tmp_path, old, new):
    assert old in BASE, old
    path = tmp_path / "task.toml"
    path.write_text(BASE.replace(old, new))
    return path


@pytest.mark.parametrize("old, new, fragment", [
    ("vehicle_start = [0.0, 1.0]", "vehicle_start = [3.0, 5.2]", "vehicle_start [3.0, 5.2] "
     "is inside obstacle 'post1'"),
    ("goal = [9.0, 9.0]", "goal = [11.0, 9.0]", "goal [11.0, 9.0] is outside the state box"),
    ("goal = [9.0, 9.0]", "goal = [9.0, 9.0]\nspeed = 3", "unknown keys ['speed']"),
    ('name = "post2"', 'name = "post1"', "duplicate obstacle name 'post1'"),
    ("guess_waypoint = [5.0, 5.0]", "guess_waypoint = [5.5, 3.1]",
     "guess_waypoint [5.5, 3.1] is inside obstacle 'post2'"),
    ("radius = 0.4", "radius = -0.4", "obstacle 'post4' radius must be > 0"),
    ("horizon = [8.0, 18.0]", "horizon = [18.0, 8.0]", "horizon = [18, 8] must have lower"),
    ("center = [7.0, 6.5]", "center = [7.0]", "obstacle 'post3' center must be two"),
    ('arena = { x = [-2.0, 12.0], z = [-2.0, 12.0] }', 'arena = { x = [-2.0, 8.0], z = '
     '[-2.0, 12.0] }', "goal [9.0, 9.0] is outside the arena"),
    ("goal = [9.0, 9.0]", "", "missing 'goal'"),
    ("[[obstacles]]", "[[obstacles]", "cannot be read"),
])
def test_impossible_task_files_are_one_error(tmp_path, old, new, fragment):
    path = _variant(tmp_path, old, new)
    with pytest.raises(TaskFileError) as info:
        load_task_file(path)
    assert fragment in str(info.value) and str(path) in str(info.value)


def test_a_start_just_clear_of_the_vehicles_extent_is_accepted(tmp_path):
    # post1 at (3, 5.5) radius 0.5: a start 0.5 + circumradius + 1 mm from its centre is clear
    z = 5.5 - 0.5 - VEHICLE.circumradius - 1e-3
    spec = load_task_file(_variant(tmp_path, "vehicle_start = [0.0, 1.0]",
                                   f"vehicle_start = [3.0, {z!r}]"))
    assert spec.actual_start == (3.0, z)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(TaskFileError, match="does not exist"):
        load_task_file(tmp_path / "none.toml")


def test_resolve_task_reads_names_paths_and_plugins(tmp_path, monkeypatch):
    import sys

    from decm_mj.params import get_task
    from decm_mj.plugins import PluginError
    from decm_mj.task_files import resolve_task

    assert resolve_task("task2") == (get_task("task2"), None)
    spec, source = resolve_task(str(EXAMPLE))
    assert spec.name == "four-posts" and source is None
    (tmp_path / "my_tasks.py").write_text(
        "from decm_mj.params import get_task\n"
        f"PATH = {str(EXAMPLE)!r}\n"
        "SPEC = get_task('task3')\n"
        "def from_file():\n    return PATH\n"
        "NOT_A_TASK = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        spec, source = resolve_task("my_tasks:SPEC")
        assert spec.name == "task3" and source.origin == "import" and source.source_sha256
        assert resolve_task("my_tasks:from_file")[0].name == "four-posts"
        with pytest.raises(PluginError, match="not a TaskSpec"):
            resolve_task("my_tasks:NOT_A_TASK")
        with pytest.raises(PluginError, match="unknown task 'task9'"):
            resolve_task("task9")
    finally:
        sys.modules.pop("my_tasks", None)


# ---- the format's documentation is the format ----------------------------------------

PLUGINS_DOC = ROOT / "docs" / "plugins.md"


def _format_section() -> str:
    text = PLUGINS_DOC.read_text()
    return text[text.index("### The task-file format"):text.index("## Register")]


def test_the_documented_example_is_a_valid_task_file(tmp_path):
    import re

    (block,) = re.findall(r"```toml\n(.*?)```", _format_section(), re.S)
    path = tmp_path / "documented.toml"
    path.write_text(block)
    spec = load_task_file(path)
    assert spec.name == "four-posts" and spec.planned_start == (2.0, 0.0)
    assert spec.target == (8.0, 10.0) and spec.guess_waypoint == (5.0, 5.0)
    assert [o.name for o in spec.obstacles] == ["post1"]


def test_the_key_table_lists_exactly_the_keys_a_file_may_have():
    import re

    from decm_mj.task_files import _KEYS

    rows = [ln for ln in _format_section().splitlines() if ln.startswith("| `")]
    documented = {re.sub(r"[\[\]]", "", re.match(r"\| `([^`]+)`", ln).group(1)) for ln in rows}
    assert documented == _KEYS


def test_plan_takes_a_task_file_and_a_task_plugin_as_run_does(tmp_path, capsys, monkeypatch):
    """`decm-mj plan --task FILE.toml` plans (from the cache `run` fills) what `run` flies."""
    import json

    from decm_mj.cli import main

    assert main(["plan", "--task", str(EXAMPLE), "--out", str(tmp_path / "file")]) == 0
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "plugin_package"))
    assert main(["plan", "--task", "decm_mj_example.tasks:four_posts", "--out",
                 str(tmp_path / "plugin")]) == 0
    by_file = json.loads((tmp_path / "file" / "plan.json").read_text())
    by_plugin = json.loads((tmp_path / "plugin" / "plan.json").read_text())
    assert by_file["task"] == by_plugin["task"] == "four-posts"
    assert by_file["cache_key"] == by_plugin["cache_key"]  # the same content, the same plan
    assert by_file["settings"]["guess_waypoint"] == [5.0, 5.0]  # the file's own setting
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings

    run_key = resolve(RunSettings(task=str(EXAMPLE))).plan_request.make().key
    assert by_file["cache_key"] == run_key
    capsys.readouterr()
