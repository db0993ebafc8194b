"""The collision audit: MuJoCo's signed distances against the analytic box-circle distance."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from decm_mj.controllers.hover import LqrController
from decm_mj.geometry import rectangle_circle_distance
from decm_mj.params import OBSTACLES, VEHICLE
from decm_mj.simulation import mjcf
from decm_mj.simulation.collision import CollisionAudit
from decm_mj.simulation.loop import simulate

HL, HH = VEHICLE.half_length, VEHICLE.half_height


@pytest.fixture(scope="module")
def audit() -> CollisionAudit:
    return CollisionAudit(mjcf.compile_model())


def analytic(pose, obstacle) -> float:
    return float(rectangle_circle_distance(np.asarray(pose, float), HL, HH, obstacle.center,
                                           obstacle.radius))


def hand_placed_poses(o):
    """(pose, known signed distance) pairs around obstacle o."""
    cx, cz, r = o.center_x, o.center_z, o.radius
    corner = math.hypot(HL, HH)
    return [
        ((cx, cz + r + HH + 0.1, 0.0), 0.1),             # level, 10 cm above
        ((cx, cz - r - HH - 0.37, 0.0), 0.37),           # level, below
        ((cx + r + HL + 0.2, cz, 0.0), 0.2),             # level, to the right (arm tip)
        ((cx - r - HL - 0.05, cz, math.pi), 0.05),       # flipped, to the left
        ((cx, cz + r + HL + 0.05, math.pi / 2), 0.05),   # vertical, above (arm tip down)
        # a corner pointing at the centre along the diagonal
        ((cx + (r + corner + 0.3) * math.cos(0.7), cz + (r + corner + 0.3) * math.sin(0.7),
          0.7 - math.atan2(HH, HL)), 0.3),
        ((cx, cz + r + HH - 0.02, 0.0), -0.02),          # 2 cm overlap
        ((cx, cz, 0.0), -(r + HH)),                      # concentric: deepest overlap
    ]


@pytest.mark.parametrize("index", range(len(OBSTACLES)), ids=[o.name for o in OBSTACLES])
def test_hand_placed_poses_match_the_known_and_the_analytic_distance(audit, index):
    o = OBSTACLES[index]
    for pose, known in hand_placed_poses(o):
        got = audit.obstacle_distances(pose)[index]
        assert got == pytest.approx(analytic(pose, o), abs=1e-6)
        assert got == pytest.approx(known, abs=1e-6), pose


@pytest.mark.parametrize("index", range(len(OBSTACLES)), ids=[o.name for o in OBSTACLES])
def test_random_poses_near_each_obstacle_match_the_analytic_distance(audit, index):
    o = OBSTACLES[index]
    rng = np.random.default_rng(index)
    poses = np.column_stack([o.center_x + rng.uniform(-1.5, 1.5, 300),
                             o.center_z + rng.uniform(-1.5, 1.5, 300),
                             rng.uniform(-math.pi, math.pi, 300)])
    got = np.array([audit.obstacle_distances(p)[index] for p in poses])
    expected = rectangle_circle_distance(poses, HL, HH, o.center, o.radius)
    assert (expected < 0).sum() > 10 and (expected > 0).sum() > 10  # both regimes covered
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_far_distances_are_not_capped(audit):
    pose = (14.0, 14.0, 0.2)
    for k, o in enumerate(OBSTACLES):
        assert audit.obstacle_distances(pose)[k] == pytest.approx(analytic(pose, o), abs=1e-6)
        assert analytic(pose, o) > 5.0


def test_overlapping_pose_reports_collided_and_a_clear_pose_does_not(audit):
    o = OBSTACLES[2]
    overlap = (o.center_x, o.center_z + o.radius + HH - 0.02, 0.0)
    clear = (o.center_x, o.center_z + o.radius + HH + 0.02, 0.0)
    assert audit.in_contact(overlap) and not audit.in_contact(clear)
    report = audit.audit(np.array([clear, overlap, clear]))
    assert report.collided
    assert report.min_clearance == pytest.approx(-0.02, abs=1e-6)
    np.testing.assert_allclose(report.clearance, [0.02, -0.02, 0.02], atol=1e-6)
    assert not audit.audit(np.array([clear, clear])).collided


def test_a_run_into_an_obstacle_is_reported_collided():
    o = OBSTACLES[2]
    start = (o.center_x, o.center_z + o.radius + HH + 0.3)
    controller = LqrController(setpoint=(o.center_x, o.center_z))  # hover inside obstacle3
    r = simulate(controller, x0=[*start, 0, 0, 0, 0], disturbance=None, duration=1.5)
    assert r.summary["collided"]
    assert r.summary["min_clearance_m"] < 0
    assert r.summary["contact_samples"] > 0
    assert r.clearance[0] == pytest.approx(0.3, abs=1e-6)


def test_summary_clearance_is_the_minimum_of_the_logged_audit():
    controller = LqrController(setpoint=(1.0, 1.0))
    r = simulate(controller, x0=[1, 1, 0, 0, 0, 0], disturbance=None, duration=0.2)
    assert not r.summary["collided"]
    assert r.summary["min_clearance_m"] == pytest.approx(r.clearance.min())
    assert r.clearance.min() == pytest.approx(
        min(analytic((1, 1, 0), o) for o in OBSTACLES), abs=1e-6)


# ------------------------------------------------ clearance(): the pruned all-pairs minimum
def all_pairs_minimum(audit: CollisionAudit, pose) -> float:
    """The plain version: mj_geomDistance for every (vehicle geom, obstacle) pair."""
    audit._place(pose)
    return float(min(mujoco.mj_geomDistance(audit.model, audit._data, vg, og,
                                            audit.distmax, None)
                     for og in audit.obstacle_geoms for vg in audit.vehicle_geoms))


def random_poses(seed: int, n: int) -> np.ndarray:
    """Poses over the whole workspace and beyond, plus near and inside every obstacle."""
    rng = np.random.default_rng(seed)
    wide = np.column_stack([rng.uniform(-3, 18, n), rng.uniform(-3, 18, n),
                            rng.uniform(-2 * math.pi, 2 * math.pi, n)])
    near = [np.column_stack([o.center_x + rng.uniform(-2, 2, n // 4),
                             o.center_z + rng.uniform(-2, 2, n // 4),
                             rng.uniform(-math.pi, math.pi, n // 4)]) for o in OBSTACLES]
    return np.vstack([wide, *near])


def test_pruned_clearance_equals_the_all_pairs_minimum_to_the_last_bit(audit):
    poses = random_poses(7, 4000)
    got = np.array([audit.clearance(p) for p in poses])
    expected = np.array([all_pairs_minimum(audit, p) for p in poses])
    assert (expected < 0).sum() > 50 and (expected > 0).sum() > 50
    assert got.tobytes() == expected.tobytes()
    # and the same as the per-obstacle audit's minimum
    per = np.array([audit.obstacle_distances(p).min() for p in poses[:500]])
    assert got[:500].tobytes() == per.tobytes()


@pytest.mark.parametrize("audit_one", [
    lambda audit, pose: audit.clearance(pose),
    lambda audit, pose: audit.clearances(np.array([pose]))[0],
], ids=["clearance", "clearances"])
def test_pruning_skips_the_far_obstacles(audit, monkeypatch, audit_one):
    """Both entry points evaluate only the obstacle within reach (clearances() with its
    planar bounds, clearance() with the bounding spheres)."""
    calls = []
    distance = mujoco.mj_geomDistance

    def counting(*args):
        calls.append(args[3])
        return distance(*args)

    monkeypatch.setattr(mujoco, "mj_geomDistance", counting)
    o = OBSTACLES[2]
    pose = (o.center_x, o.center_z + o.radius + HH + 0.2, 0.0)  # 20 cm above obstacle3
    assert audit_one(audit, pose) == pytest.approx(0.2, abs=1e-6)
    assert calls == [audit.obstacle_geoms[2]]  # the two far obstacles are not evaluated


@pytest.mark.parametrize("pose", [(math.nan, 4.0, 0.0), (4.0, math.inf, 0.0),
                                  (4.0, 4.0, math.nan)])
def test_non_finite_poses_take_the_all_pairs_path(audit, pose):
    got, expected = audit.clearance(pose), float(audit.obstacle_distances(pose).min())
    assert got == expected or (math.isnan(got) and math.isnan(expected))


def test_batched_clearances_are_the_per_pose_floats(audit):
    """clearances() (the loop's audit of all logged rows at once, planar bounds) gives
    clearance()'s float for every pose: overlapping, touching, far, near several obstacles,
    and non-finite poses."""
    poses = random_poses(11, 3000)
    poses = np.vstack([poses, [[math.nan, 4.0, 0.0], [4.0, math.inf, 0.0],
                               [4.0, 4.0, math.nan], [5.0, 4.5, 0.3]]])
    got = audit.clearances(poses)
    expected = np.array([audit.clearance(p) for p in poses])
    assert (expected < 0).sum() > 50 and (expected > 0).sum() > 50
    assert got.tobytes() == expected.tobytes()
    # paper states (T, 6) work, and no pose is an empty audit
    states = np.hstack([poses[:20], np.zeros((20, 3))])
    assert audit.clearances(states).tobytes() == expected[:20].tobytes()
    assert audit.clearances(np.zeros((0, 3))).shape == (0,)
    with pytest.raises(ValueError, match=r"\(5,\)"):
        audit.clearances(np.zeros(5))



def test_the_audit_of_a_flights_rows_leaves_the_cyclic_collector_idle(audit):
    """clearances() on 5,000 rows (a 10 s flight's) keeps no per-row container alive: the
    collector, which a list per row set off about 20 times (and into full collections of a
    worker's objects), runs at most twice."""
    import gc

    poses = random_poses(17, 5000)
    runs = []

    def count(phase, info):
        if phase == "start":
            runs.append(info["generation"])

    gc.collect()
    gc.callbacks.append(count)
    try:
        audit.clearances(poses)
    finally:
        gc.callbacks.remove(count)
    assert gc.isenabled() and len(runs) <= 2, runs

def test_a_model_outside_the_planar_conventions_audits_pose_by_pose(audit):
    """Without the planar bounds' conventions clearances() is clearance() per pose."""
    other = CollisionAudit(audit.model)
    other._planar_bounds = False
    poses = random_poses(13, 200)
    assert other.clearances(poses).tobytes() == audit.clearances(poses).tobytes()
