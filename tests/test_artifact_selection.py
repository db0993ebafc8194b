"""Flying user-selected artifacts: ``decm-mj run --metric own|authors|PATH`` and
``--learning NAME|PATH``; provenance hashes the files used; bad files are named, exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from decm_mj import cli
from decm_mj.ccm.metric import AUTHORS_METRIC_PATH, DEFAULT_METRIC_PATH
from decm_mj.experiments import flight as runner
from decm_mj.fileio import sha256_file
from decm_mj.learning import LEARNED_DIR, ExportedMLP, load_learned_model
from decm_mj.params import get_task
from decm_mj.planning import cache as plan_cache


@pytest.fixture
def spy_plans(monkeypatch):
    """Record the planner model of every plan request and return the nominal plan (no
    planning in the fast tests)."""
    real, models = plan_cache.cached_plan, []

    def spy(task, model=None, settings=None, *args, **kwargs):
        models.append(model)
        return real(task, None, settings, *args, **kwargs)

    monkeypatch.setattr(plan_cache, "cached_plan", spy)
    return models


@pytest.fixture
def spy_controllers(monkeypatch):
    import decm_mj.controllers.contraction as contraction
    real, built = contraction.make_controller, []

    def spy(*args, **kwargs):
        built.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(contraction, "make_controller", spy)
    return built


@pytest.mark.parametrize("name, path", [("own", DEFAULT_METRIC_PATH),
                                        ("authors", AUTHORS_METRIC_PATH)])
def test_the_named_metric_is_flown_and_hashed(name, path, spy_controllers):
    r = runner.run_flight(runner.RunSettings(metric=name, duration=0.01))
    (args, _) = spy_controllers[-1]  # the flight's controller (after the warm-up's)
    flown = args[1]
    assert all(a[1] is flown for a, _ in spy_controllers)
    assert flown is r.metric
    assert flown.feature_kind == ("trig" if name == "own" else "poly")
    assert r.provenance["metric_file"] == str(path)
    assert r.provenance["metric_sha256"] == sha256_file(path)
    assert r.settings.to_dict()["metric"] == name


def test_a_metric_path_is_flown_and_hashed(tmp_path, spy_controllers):
    path = tmp_path / "copy.npz"
    path.write_bytes(AUTHORS_METRIC_PATH.read_bytes())
    r = runner.run_flight(runner.RunSettings(metric=str(path), duration=0.01))
    assert spy_controllers[0][0][1].feature_kind == "poly"
    assert r.provenance["metric_file"] == str(path)
    assert r.provenance["metric_sha256"] == sha256_file(AUTHORS_METRIC_PATH)
    assert r.summary["status"] == "ok"


def test_the_summary_names_the_metric(tmp_path):
    code = cli.main(["run", "--metric", "authors", "--duration", "0.02", "--out",
                     str(tmp_path), "--quiet", "--no-recording"])
    assert code == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert s["metric"] == "authors" and manifest["settings"]["metric"] == "authors"
    assert s["provenance"]["metric_sha256"] == sha256_file(AUTHORS_METRIC_PATH)


def _scaled_copy(model: ExportedMLP, scale: float, path):
    """The model with its last layer scaled (another function, same architecture)."""
    weights = (*model.weights[:-1], model.weights[-1] * scale)
    biases = (*model.biases[:-1], model.biases[-1] * scale)
    meta = {**model.meta, "lipschitz": None}
    return ExportedMLP(weights, biases, model.activation, meta).save(path)


def test_a_learned_model_path_reaches_planner_and_controller(tmp_path, spy_plans,
                                                             spy_controllers):
    poor = load_learned_model("poor")
    path = _scaled_copy(poor, 0.5, tmp_path / "half-poor.npz")
    r = runner.run_flight(runner.RunSettings(learning=str(path), duration=0.01))
    planner_model, = spy_plans
    x = np.random.default_rng(0).uniform(-1, 1, size=(20, 6))
    np.testing.assert_allclose(planner_model(x), 0.5 * poor(x), rtol=1e-12, atol=1e-15)
    learned = spy_controllers[0][1]["learned_model"]
    np.testing.assert_allclose(learned(x), 0.5 * poor(x), rtol=1e-12, atol=1e-15)
    assert r.provenance["learned_model_file"] == str(path)
    assert r.provenance["learned_model_sha256"] == sha256_file(path)


def test_the_plan_key_follows_the_learned_weights(tmp_path):
    from decm_mj.experiments.resolve import resolve

    spec = get_task("task1")

    def key(learning):
        request = resolve(runner.RunSettings(learning=learning)).plan_request
        return plan_cache.plan_key(spec.planned_start, spec.target, request.planner_model(),
                                   request.planner_settings())

    copy = tmp_path / "poor-copy.npz"
    copy.write_bytes((LEARNED_DIR / "poor.npz").read_bytes())
    other = _scaled_copy(load_learned_model("poor"), 0.5, tmp_path / "half.npz")
    assert key(str(copy)) == key("poor")  # the same function plans the same trajectory
    assert key(str(other)) != key("poor")
    assert len({key("none"), key("poor"), key("good"), key(str(other))}) == 4


def test_run_settings_take_names_or_paths(tmp_path):
    from decm_mj.experiments.resolve import resolve

    assert runner.RunSettings().metric == "own"
    with pytest.raises(ValueError, match="unknown metric 'theirs'"):
        resolve(runner.RunSettings(metric="theirs"))
    with pytest.raises(ValueError, match="unknown learned model 'great'"):
        resolve(runner.RunSettings(learning="great"))
    resolve(runner.RunSettings(learning=str(tmp_path / "later.npz")))  # loaded when flown


def _write_bad(kind: str, tmp_path):
    path = tmp_path / f"{kind}.npz"
    good = AUTHORS_METRIC_PATH.read_bytes()
    if kind == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif kind == "garbage":
        path.write_bytes(b"not a metric" * 20)
    elif kind == "dim4":
        meta = {"feature_kind": "poly", "rate": 0.8, "w_lower": 0.01, "w_upper": 1.0}
        np.savez(path, exponents=np.zeros((1, 3), dtype=np.int64), coeffs=np.eye(4)[None],
                 meta=np.array(json.dumps(meta)))
    return path


@pytest.mark.parametrize("argv, fragment", [
    (["--metric", "theirs"], "unknown metric 'theirs'"),
    (["--metric", "{truncated}"], "truncated.npz is corrupt"),
    (["--metric", "{garbage}"], "garbage.npz is corrupt"),
    (["--metric", "{dim4}"], "is for a 4-dimensional state"),
    (["--metric", "{missing}"], "missing.npz does not exist"),
    (["--learning", "great"], "unknown learned model 'great'"),
    (["--learning", "{truncated}"], "truncated.npz is corrupt"),
    (["--learning", "{missing}"], "missing.npz does not exist"),
])
def test_bad_artifacts_are_one_line_and_exit_2(argv, fragment, tmp_path, capsys):
    value = argv[1]
    if value.startswith("{"):
        kind = value.strip("{}")
        value = str(tmp_path / f"{kind}.npz") if kind == "missing" else str(
            _write_bad(kind, tmp_path))
    out = tmp_path / "out"
    code = cli.main(["run", argv[0], value, "--out", str(out), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and err[0].startswith("decm-mj run: error:")
    assert not out.exists()  # nothing planned, flown or written


@pytest.mark.slow
def test_the_authors_metric_flies_task1(tmp_path):
    """Acceptance: DE-CCM with the authors' metric flies task 1 to the end without contact and
    tracks like the project's metric: its final error (5.3 mm) within Theorem 1's position
    bound for a flight whose energy bound is exceeded by the measured ratio R, i.e.
    sqrt(R w_upper / w_lower) e^{-lambda T} |x(0) - x*(0)|."""
    code = cli.main(["run", "--task", "task1", "--metric", "authors", "--out", str(tmp_path),
                     "--quiet", "--no-recording"])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0 and s["status"] == "ok" and not s["collided"]
    import decm_mj

    metric = decm_mj.load_metric("authors")
    with np.load(tmp_path / "rollout.npz") as z:
        offset0 = float(np.linalg.norm(z["x"][0] - z["x_ref"][0]))
        horizon = float(z["t"][-1] - z["t"][0])
    bound = (np.sqrt(s["energy_bound_ratio_max"] * metric.w_upper / metric.w_lower) * offset0
             * np.exp(-metric.rate * horizon))
    assert s["final_position_error_m"] <= bound


def test_train_out_reaches_the_trainer(monkeypatch, tmp_path):
    import decm_mj.commands.train as train

    calls = []
    monkeypatch.setattr(train, "train_command",
                        lambda name, out=None, **kw: calls.append((name, out, kw)))
    out = str(tmp_path / "mine.npz")
    assert cli.main(["train", "--model", "poor", "--out", out, "--seed", "3"]) == 0
    assert [(name, path, kw["seed"]) for name, path, kw in calls] == [("poor", out, 3)]
