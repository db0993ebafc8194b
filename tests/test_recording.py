"""The Rerun recorder: entities present, series read back equal the rollout, the energy bound
and tube follow their formulas, bad input is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.params import OBSTACLES, STATE_NAMES, VEHICLE
from decm_mj.recording import rrd as rec
from decm_mj.simulation.rollout import Rollout

RATE = 0.8
ALPHA1 = 1.0 / 1.269  # 1 / w_upper of the authors' metric
N = 400
S = 9
LOG_DT = 0.002


def synthetic_rollout(n: int = N, geodesic_samples: int = S, seed: int = 0) -> Rollout:
    """A rollout with distinct, non-trivial values in every array (t from 0.5 s)."""
    rng = np.random.default_rng(seed)
    ro = Rollout.empty(n, geodesic_samples)
    ro.t[:] = 0.5 + LOG_DT * np.arange(n)
    s = np.linspace(0.0, 1.0, n)
    ro.x_ref[:, 0] = 2.0 + 6.0 * s
    ro.x_ref[:, 1] = 10.0 * s
    ro.x_ref[:, 2:] = 0.1 * rng.standard_normal((n, 4))
    ro.x[:] = ro.x_ref + 0.05 * rng.standard_normal((n, 6))
    ro.x[:, 2] = 0.4 * np.sin(3.0 * ro.t)
    for name in ("u", "u_cmd", "u_ref", "d_true", "d_learned", "d_est"):
        getattr(ro, name)[:] = rng.uniform(0.0, 5.0, (n, 2))
    ro.energy[:] = 2.5 * np.exp(-2.0 * RATE * (ro.t - ro.t[0])) * rng.uniform(0.5, 1.0, n)
    ro.energy[0] = 2.5
    ro.eeb[:] = 0.1
    ro.clearance[:] = rng.uniform(0.1, 3.0, n)
    ro.saturated[:] = rng.random(n) < 0.1
    ro.geodesic_converged[:] = rng.random(n) < 0.9
    if geodesic_samples:
        w = np.linspace(0.0, 1.0, geodesic_samples)[None, :, None]
        ro.geodesic[:] = (1 - w) * ro.x_ref[:, None, :] + w * ro.x[:, None, :]
    return ro


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    ro = synthetic_rollout()
    planned = ro.x_ref.copy()
    path = rec.write_recording(tmp_path_factory.mktemp("rec") / "recording.rrd", ro, planned,
                               rate=RATE, alpha1=ALPHA1, scene_dt=None,
                               metadata={"task": "task1", "controller": "synthetic"})
    return path, ro


def test_every_required_entity_exists(recorded):
    path, _ = recorded
    entities = rec.list_entities(path)
    missing = set(rec.REQUIRED_ENTITIES) - entities
    assert not missing, f"missing entities: {sorted(missing)}"
    extra = {f"geodesic/samples/{n}" for n in STATE_NAMES} | {
        f"state_ref/{n}" for n in STATE_NAMES} | {"control/u_cmd/1", "control/u_cmd/2",
                                                   "energy/tube_radius", "metadata"}
    assert extra <= entities, sorted(extra - entities)


def test_energy_series_reads_back_equal(recorded):
    path, ro = recorded
    t, e = rec.read_scalar_series(path, "energy/E")
    assert e.shape == ro.energy.shape
    np.testing.assert_array_equal(e, ro.energy)
    # sim_time is stored in integer nanoseconds: the read-back time is within 1 ns
    assert np.max(np.abs(t - ro.t)) <= 1e-9


@pytest.mark.parametrize("entity, field, column", [
    ("disturbance/true/1", "d_true", 0), ("disturbance/true/2", "d_true", 1),
    ("disturbance/learned/1", "d_learned", 0), ("disturbance/learned/2", "d_learned", 1),
    ("disturbance/estimated/1", "d_est", 0), ("disturbance/estimated/2", "d_est", 1),
    ("control/u/1", "u", 0), ("control/u/2", "u", 1),
    ("control/u_ref/1", "u_ref", 0), ("control/u_ref/2", "u_ref", 1),
    ("control/u_cmd/2", "u_cmd", 1), ("state/phi", "x", 2), ("state_ref/v_z", "x_ref", 4),
    ("disturbance/eeb", "eeb", None), ("audit/clearance", "clearance", None),
])
def test_series_read_back_equal(recorded, entity, field, column):
    path, ro = recorded
    _, values = rec.read_scalar_series(path, entity)
    expected = getattr(ro, field) if column is None else getattr(ro, field)[:, column]
    np.testing.assert_array_equal(values, expected)


def test_flags_are_logged_as_zero_one(recorded):
    path, ro = recorded
    _, sat = rec.read_scalar_series(path, "audit/saturated")
    np.testing.assert_array_equal(sat, ro.saturated.astype(float))


def test_energy_bound_follows_formula(recorded):
    path, ro = recorded
    _, bound = rec.read_scalar_series(path, "energy/bound")
    expected = ro.energy[0] * np.exp(-2.0 * RATE * (ro.t - ro.t[0]))
    np.testing.assert_allclose(bound, expected, rtol=1e-14, atol=0)
    assert bound[0] == ro.energy[0]


def test_tube_circles_have_the_energy_bound_radius(recorded):
    path, ro = recorded
    radius = math.sqrt(ro.energy[0] / ALPHA1) * np.exp(-RATE * (ro.t - ro.t[0]))
    _, r_logged = rec.read_scalar_series(path, "energy/tube_radius")
    np.testing.assert_allclose(r_logged, radius, rtol=1e-14)
    _, rows = rec.read_component(path, "world/tube", "LineStrips2D:strips")
    assert len(rows) == N
    strips = np.stack([r[0] for r in rows])  # (N, K, 2), stored as float32
    dist = np.linalg.norm(strips - ro.x_ref[:, None, :2], axis=-1)
    # positions are float32 (about 1e-6 m at 10 m): compare at that resolution
    np.testing.assert_allclose(dist, np.broadcast_to(radius[:, None], dist.shape), atol=2e-6)
    assert np.ptp(dist[-1]) < 4e-6  # a circle, not another curve


def test_tube_radius_bounds_position_error_when_energy_bound_holds():
    """E >= alpha1 ||x - x*||^2 with alpha1 I <= M: for a constant metric M = alpha1 I + P
    (P >= 0) the straight line is the geodesic, so E = (x - x*)^T M (x - x*)."""
    rng = np.random.default_rng(3)
    a = rng.standard_normal((6, 6))
    M = ALPHA1 * np.eye(6) + a @ a.T
    dx = rng.standard_normal((1000, 6))
    energy = np.einsum("ni,ij,nj->n", dx, M, dx)
    t = np.zeros(1)
    r = np.array([rec.tube_radius(t, e, RATE, ALPHA1)[0] for e in energy])
    assert np.all(np.linalg.norm(dx[:, :2], axis=1) <= r * (1 + 1e-12))
    # tight for an error along the alpha1 eigenvector of M = alpha1 I
    e_tight = ALPHA1 * 4.0
    np.testing.assert_allclose(rec.tube_radius(t, e_tight, RATE, ALPHA1), [2.0], rtol=1e-15)


def test_quad_pose_is_translation_and_rotation_by_phi(recorded):
    path, ro = recorded
    _, trans = rec.read_component(path, "world/quad", "Transform3D:translation")
    _, quat = rec.read_component(path, "world/quad", "Transform3D:quaternion")
    trans = np.stack([r[0] for r in trans])
    quat = np.stack([r[0] for r in quat])  # (x, y, z, w)
    # Rerun stores translations and quaternions as float32: compare at that resolution
    np.testing.assert_array_equal(trans[:, :2], ro.x[:, :2].astype(np.float32))
    np.testing.assert_array_equal(trans[:, 2], 0.0)
    np.testing.assert_array_equal(quat[:, :2], 0.0)
    np.testing.assert_allclose(2.0 * np.arctan2(quat[:, 2], quat[:, 3]), ro.x[:, 2], atol=3e-7)
    # the body +x axis (rotor u1) after the rotation points to (cos phi, sin phi): toward +z
    c = quat[:, 3] ** 2 - quat[:, 2] ** 2
    s = 2.0 * quat[:, 2] * quat[:, 3]
    np.testing.assert_allclose(np.c_[c, s], np.c_[np.cos(ro.x[:, 2]), np.sin(ro.x[:, 2])],
                               atol=3e-7)


def test_geodesic_strip_and_samples(recorded):
    path, ro = recorded
    _, rows = rec.read_component(path, "geodesic", "LineStrips2D:strips")
    strips = np.stack([r[0] for r in rows])
    np.testing.assert_array_equal(strips, ro.geodesic[:, :, :2].astype(np.float32))
    for k, name in enumerate(STATE_NAMES):
        _, samples = rec.read_scalar_series(path, f"geodesic/samples/{name}")
        np.testing.assert_array_equal(samples, ro.geodesic[:, :, k])


def test_static_scene(recorded):
    path, ro = recorded
    obstacles = rec.read_static(path, "world/obstacles", "LineStrips2D:strips")
    assert len(obstacles) == len(OBSTACLES)
    for strip, ob in zip(obstacles, OBSTACLES, strict=True):
        d = np.linalg.norm(np.asarray(strip) - ob.center, axis=1)
        np.testing.assert_allclose(d, ob.radius, atol=1e-6)
    planned = rec.read_static(path, "world/path/planned", "LineStrips2D:strips")
    np.testing.assert_array_equal(planned[0], ro.x_ref[:, :2].astype(np.float32))
    actual = rec.read_static(path, "world/path/actual", "LineStrips2D:strips")
    np.testing.assert_array_equal(actual[0], ro.x[:, :2].astype(np.float32))
    box = rec.read_static(path, "world/quad", "Boxes2D:half_sizes")
    np.testing.assert_allclose(box[0], [VEHICLE.half_length, VEHICLE.half_height], rtol=1e-7)


def test_blueprint_and_metadata_are_stored(recorded):
    from rerun.chunk import RrdReader

    path, _ = recorded
    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1
    assert reader.recordings()[0].application_id == rec.APPLICATION_ID
    text = rec.read_static(path, "metadata", "TextDocument:text")
    assert '"task": "task1"' in text[0]


def test_no_global_recording_is_left_behind(tmp_path):
    import rerun as rr

    rec.write_recording(tmp_path / "r.rrd", synthetic_rollout(20), None, rate=RATE,
                        alpha1=ALPHA1)
    assert rr.get_global_data_recording() is None
    assert not list(tmp_path.glob(".*tmp")), "temporary file left behind"


def test_scene_decimation_keeps_every_scalar(tmp_path):
    ro = synthetic_rollout(100)
    path = rec.write_recording(tmp_path / "r.rrd", ro, ro.x_ref, rate=RATE, alpha1=ALPHA1,
                               scene_dt=0.01)  # every 5th sample at log_dt = 2 ms
    t_tube, _ = rec.read_component(path, "world/tube", "LineStrips2D:strips")
    np.testing.assert_allclose(t_tube, ro.t[::5], atol=1e-9)
    _, samples = rec.read_scalar_series(path, "geodesic/samples/p_x")
    np.testing.assert_array_equal(samples, ro.geodesic[::5, :, 0])
    t_e, _ = rec.read_scalar_series(path, "energy/E")
    assert len(t_e) == 100


def test_without_energy_there_is_no_bound_or_tube(tmp_path):
    ro = synthetic_rollout(50, geodesic_samples=0)
    ro.energy[:] = np.nan
    path = rec.write_recording(tmp_path / "r.rrd", ro, None, rate=float("nan"), alpha1=None)
    entities = rec.list_entities(path)
    assert "energy/E" in entities
    assert not {"energy/bound", "world/tube", "energy/tube_radius"} & entities
    assert "geodesic/samples/p_x" not in entities


@pytest.mark.parametrize("kwargs, match", [
    ({"alpha1": 0.0}, "alpha1"), ({"alpha1": -1.0}, "alpha1"),
    ({"rate": -0.8}, "rate"), ({"rate": math.inf}, "rate"),
    ({"scene_dt": 0.0}, "scene_dt"), ({"circle_points": 2}, "circle_points"),
])
def test_bad_arguments_are_refused(tmp_path, kwargs, match):
    args = {"rate": RATE, "alpha1": ALPHA1, **kwargs}
    with pytest.raises(rec.RecordingError, match=match):
        rec.write_recording(tmp_path / "r.rrd", synthetic_rollout(10), None, **args)
    assert not (tmp_path / "r.rrd").exists()


def test_bad_rollouts_and_paths_are_refused(tmp_path):
    out = tmp_path / "r.rrd"
    with pytest.raises(rec.RecordingError, match="empty rollout"):
        rec.write_recording(out, Rollout.empty(0), None, rate=RATE, alpha1=ALPHA1)
    ro = synthetic_rollout(10)
    ro.t[5] = ro.t[4]
    with pytest.raises(rec.RecordingError, match="strictly increasing"):
        rec.write_recording(out, ro, None, rate=RATE, alpha1=ALPHA1)
    with pytest.raises(rec.RecordingError, match=r"planned_path must have shape"):
        rec.write_recording(out, synthetic_rollout(10), np.zeros((5, 3)), rate=RATE,
                            alpha1=ALPHA1)
    ro = synthetic_rollout(10)
    ro.geodesic = np.zeros((10, 9, 5))
    with pytest.raises(rec.RecordingError, match=r"geodesic must have shape \(10, S, 6\)"):
        rec.write_recording(out, ro, None, rate=RATE, alpha1=ALPHA1)
    assert not out.exists()


def test_data_rerun_rejects_is_an_error_not_a_warning(tmp_path, monkeypatch):
    """rerun only warns about malformed columns and drops them; the recorder raises."""
    monkeypatch.setattr(rec, "_circle", lambda center, radius, n: np.zeros((n + 1, 3)))
    with pytest.raises(rec.RecordingError, match="rerun rejected data"):
        rec.write_recording(tmp_path / "r.rrd", synthetic_rollout(10), None, rate=RATE,
                            alpha1=ALPHA1)
    assert not list(tmp_path.iterdir())


def test_reading_errors_name_the_problem(recorded, tmp_path):
    path, _ = recorded
    with pytest.raises(rec.RecordingError, match="not found"):
        rec.read_scalar_series(tmp_path / "missing.rrd", "energy/E")
    with pytest.raises(rec.RecordingError, match="energy/nothing"):
        rec.read_scalar_series(path, "energy/nothing")


# ------------------------------------------------------------------ default views
@pytest.mark.parametrize("task", ["task1", "task2", "task3"])
def test_scene_view_bounds_contain_start_goal_and_obstacles(task, tmp_path):
    """A real short flight of each task: the default blueprint stored in its recording opens
    the scene on a box that holds the actual and planned starts, the goal and every
    obstacle disc (with the padding to spare)."""
    from decm_mj.experiments.flight_files import run_and_write
    from decm_mj.experiments.settings import RunSettings
    from decm_mj.params import get_task
    from decm_mj.recording.blueprint import SCENE_PADDING_M, read_view_bounds

    run_and_write(RunSettings(task=task, duration=0.05), tmp_path)
    bounds = read_view_bounds(tmp_path / "recording.rrd")
    spec = get_task(task)
    for point in (spec.actual_start, spec.planned_start, spec.target):
        assert bounds.contains(*point[:2], radius=SCENE_PADDING_M - 1e-9), (point, bounds)
    for o in OBSTACLES:
        assert bounds.contains(*o.center, radius=o.radius + SCENE_PADDING_M - 1e-9), o.name


def test_scene_bounds_contain_extra_points_and_a_view_without_bounds(tmp_path):
    from decm_mj.recording.blueprint import read_view_bounds, scene_bounds

    ro = synthetic_rollout(20)
    far = np.array([[-7.0, 15.0]])
    path = rec.write_recording(tmp_path / "r.rrd", ro, None, rate=RATE, alpha1=ALPHA1,
                               scene_points=far)
    assert read_view_bounds(path).contains(-7.0, 15.0)
    assert not scene_bounds([ro.x[:, :2]], OBSTACLES).contains(-7.0, 15.0)
    with pytest.raises(ValueError, match="no view named"):
        read_view_bounds(path, "no such view")


def test_log10_energy_series_beside_e(recorded):
    path, ro = recorded
    _, log_e = rec.read_scalar_series(path, "energy/log10/E")
    np.testing.assert_allclose(log_e, np.log10(ro.energy), rtol=0, atol=1e-12)
    _, log_bound = rec.read_scalar_series(path, "energy/log10/bound")
    np.testing.assert_allclose(log_bound, np.log10(rec.energy_bound(ro.t, ro.energy[0], RATE)),
                               rtol=0, atol=1e-12)
    assert np.isnan(rec.log10_or_nan(np.array([0.0, -1.0, np.nan, np.inf]))).all()
