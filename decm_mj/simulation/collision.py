"""Collision audit from MuJoCo: signed distances between the vehicle and the obstacles.

For a pose (p_x, p_z, phi) the audit places the vehicle in its own scratch ``MjData``
(``mj_kinematics``; no dynamics, no callback) and calls ``mj_geomDistance`` between the
vehicle's collision geoms and each obstacle geom with a large ``distmax`` (so distances are
never capped), plus ``mj_collision`` for contact detection. Distances are in metres, negative
when overlapping. With the obstacles as long y-axis cylinders and the vehicle as a box
rotated about y, the 3-D distance equals the planar rectangle-to-circle distance of
``decm_mj.geometry.rectangle_circle_distance`` (asserted in tests/test_collision.py).

The pure-geometry check of a planned path against the circles lives in
``decm_mj.geometry.check_path``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from decm_mj.simulation.mjcf import model_ids

#: distmax for mj_geomDistance (m): far beyond the 15 m workspace, so never capped.
DEFAULT_DISTMAX = 100.0
#: Slack (m) of the bounding-sphere pruning in :meth:`CollisionAudit.clearance`: a pair is
#: skipped only if its lower bound exceeds the smallest distance found so far by more than
#: this, far beyond the accuracy of MuJoCo's distance (GJK/EPA tolerance about 1e-6 m).
PRUNE_SLACK = 1e-3


@dataclass(frozen=True)
class ClearanceReport:
    """Audit of a sequence of poses: clearance (T,) m (min over obstacles and vehicle geoms),
    per_obstacle (T, n_obstacles) m, min_clearance m, collided (any overlap or contact)."""

    clearance: np.ndarray
    per_obstacle: np.ndarray
    min_clearance: float
    collided: bool


class CollisionAudit:
    """Signed distances vehicle-to-obstacles for one compiled quadrotor model.

    ``vehicle_geoms``: the body ``quad``'s geoms that can collide (contype or conaffinity
    non-zero); ``obstacle_geoms``: obstacle1..3 in order.
    """

    def __init__(self, model: mujoco.MjModel, distmax: float = DEFAULT_DISTMAX) -> None:
        if not distmax > 0:
            raise ValueError(f"distmax must be positive, got {distmax!r}")
        ids = model_ids(model)
        self.model = model
        self.distmax = float(distmax)
        self._data = mujoco.MjData(model)
        self.vehicle_geoms = tuple(
            int(g) for g in range(model.ngeom)
            if model.geom_bodyid[g] == ids.body
            and (model.geom_contype[g] or model.geom_conaffinity[g]))
        if not self.vehicle_geoms:
            raise ValueError("the model's body 'quad' has no collidable geom")
        self.obstacle_geoms = ids.obstacle_geoms
        self._obstacle_set = frozenset(self.obstacle_geoms)
        self._vehicle_set = frozenset(self.vehicle_geoms)
        self._qpos = self._data.qpos
        rbound = [float(model.geom_rbound[g]) for g in range(model.ngeom)]
        # the (vehicle, obstacle) pairs with their bounding-sphere radii summed
        self._pairs = tuple((vg, og, rbound[vg] + rbound[og])
                            for og in self.obstacle_geoms for vg in self.vehicle_geoms)
        self._geom_xpos = self._data.geom_xpos
        self.obstacle_names = tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            for g in self.obstacle_geoms)
        # in-loop prefilter (:meth:`overlapping_obstacle`): the obstacles' planar centres
        # (x, z) and the distance below which the vehicle may touch each one: the cylinder's
        # radius plus the vehicle geoms' bounding radius plus their offset from the centre
        reach = max(float(model.geom_rbound[g]) + float(np.linalg.norm(model.geom_pos[g]))
                    for g in self.vehicle_geoms)
        #: (x m, z m, reach m, obstacle index) per obstacle: a vehicle centre farther than
        #: ``reach`` from (x, z) cannot touch that obstacle (the loop's prefilter too)
        self.prefilter_circles: tuple[tuple[float, float, float, int], ...] = tuple(
            (float(model.geom_pos[g][0]), float(model.geom_pos[g][2]),
             float(model.geom_size[g][0]) + reach, k)
            for k, g in enumerate(self.obstacle_geoms))
        # the planar bounds hold for static y-axis cylinders and a body whose frame is the
        # joints' (p_x, 0, p_z) (the MJCF conventions); otherwise clearances() goes per pose
        axes = np.empty(9)
        planar = bool(np.allclose(model.body_pos[ids.body], 0.0))
        for g in self.obstacle_geoms:
            mujoco.mju_quat2Mat(axes, model.geom_quat[g])
            planar = planar and int(model.geom_bodyid[g]) == 0 and bool(
                np.allclose(np.abs(axes.reshape(3, 3)[:, 2]), (0.0, 1.0, 0.0), atol=1e-9))
        self._planar_bounds = planar

    def _place(self, pose) -> None:
        self._qpos[0] = pose[0]
        self._qpos[1] = pose[1]
        self._qpos[2] = pose[2]
        mujoco.mj_kinematics(self.model, self._data)

    def obstacle_distances(self, pose) -> np.ndarray:
        """Signed distance (n_obstacles,) m from the vehicle at pose (p_x, p_z, phi, ...)
        (a paper state works too) to each obstacle, min over the vehicle's geoms."""
        self._place(pose)
        return self._distances()

    def _distances(self) -> np.ndarray:
        """Per-obstacle distances (min over the vehicle's geoms) at the placed pose."""
        m, d, dmax = self.model, self._data, self.distmax
        out = np.empty(len(self.obstacle_geoms))
        for k, og in enumerate(self.obstacle_geoms):
            out[k] = min(mujoco.mj_geomDistance(m, d, vg, og, dmax, None)
                         for vg in self.vehicle_geoms)
        return out

    def clearance(self, pose) -> float:
        """Min signed distance (m) to any obstacle at one pose: the value of
        ``obstacle_distances(pose).min()``, with fewer ``mj_geomDistance`` calls.

        Pairs are visited by increasing bounding-sphere lower bound (centre distance minus
        both ``geom_rbound``; also a bound on a negative signed distance, since moving one
        geom by the spheres' overlap separates them), and the rest are skipped once that
        bound exceeds the smallest distance found by more than :data:`PRUNE_SLACK`: a
        skipped pair cannot hold the minimum, so the result is the all-pairs minimum (the
        same float). Non-finite bounds (a non-finite pose) take the all-pairs path.
        """
        self._place(pose)
        pos = self._geom_xpos.tolist()
        dist = math.dist
        bounds = [(dist(pos[vg], pos[og]) - radii, vg, og) for vg, og, radii in self._pairs]
        if not math.isfinite(sum(b[0] for b in bounds)):  # a nan or an infinite bound
            return float(self._distances().min())
        bounds.sort()
        return self._pruned_minimum(bounds)

    def _pruned_minimum(self, candidates) -> float:
        """The smallest signed distance at the placed pose over the pairs ``candidates``,
        [(lower bound, vehicle geom, obstacle geom)] by increasing bound: the pairs after
        the first whose bound exceeds the smallest distance found by more than
        :data:`PRUNE_SLACK` are skipped (they cannot hold the minimum); a nan distance lets
        the all-pairs path decide."""
        m, d, dmax = self.model, self._data, self.distmax
        distance = mujoco.mj_geomDistance
        best = math.inf
        for bound, vg, og in candidates:
            if bound > best + PRUNE_SLACK:
                break
            value = distance(m, d, vg, og, dmax, None)
            if value < best:
                best = value
            elif value != value:
                return float(self._distances().min())
        return best

    def clearances(self, poses) -> np.ndarray:
        """:meth:`clearance` of each pose (T, >=3) (paper states work), (T,) m: the same
        floats, with the pruning bounds of all poses computed at once.

        The bound of an obstacle is the planar one of :attr:`prefilter_circles` (centre
        distance minus the cylinder's radius and the vehicle's reach, a lower bound on the
        signed distance as in :meth:`clearance`): per pose the obstacles are visited by
        increasing bound until it exceeds the smallest distance found by more than
        :data:`PRUNE_SLACK`, so the result is the all-pairs minimum. Poses with a
        non-finite bound, or a nan distance, take :meth:`clearance`'s path, and so does every
        pose of a model outside the conventions the planar bound needs (static y-axis
        cylinders, the body's frame at the joints' origin).
        """
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] < 3:
            raise ValueError(f"poses must have shape (T, 3) or (T, 6), got {poses.shape}")
        if not self._planar_bounds:
            return np.array([self.clearance(p) for p in poses], dtype=float)
        circles = np.array([c[:3] for c in self.prefilter_circles], dtype=float)
        with np.errstate(invalid="ignore"):
            bounds = (np.hypot(poses[:, None, 0] - circles[None, :, 0],
                               poses[:, None, 1] - circles[None, :, 1]) - circles[None, :, 2])
        # flat lists (row i at [n i, n i + n)): one list each, not one per row, so the
        # loop leaves nothing alive for the cyclic collector to walk (nested lists of a
        # flight's 5,000 rows set off full collections of the worker's objects)
        n = len(self.obstacle_geoms)
        order = np.argsort(bounds, axis=1, kind="stable").ravel().tolist()
        finite = np.isfinite(bounds).all(axis=1).tolist()
        flat_bounds = bounds.ravel().tolist()
        flat_poses = poses[:, :3].ravel().tolist()
        obstacles, vehicles = self.obstacle_geoms, self.vehicle_geoms
        out = np.empty(len(poses))
        for i in range(len(poses)):
            if not finite[i]:
                out[i] = self.clearance(poses[i])
                continue
            self._place(flat_poses[3 * i:3 * i + 3])
            o = n * i
            out[i] = self._pruned_minimum([(flat_bounds[o + k], vg, obstacles[k])
                                           for k in order[o:o + n] for vg in vehicles])
        return out

    def overlapping_obstacle(self, px: float, pz: float, phi: float) -> int | None:
        """Index (into obstacle_geoms / obstacle_names) of an obstacle the vehicle at
        (p_x, p_z, phi) overlaps (signed distance < 0), else None: the overlap test the
        simulation loop runs at every control sample on the ODE backend.

        Obstacles whose planar centre is farther than their radius plus the vehicle's
        bounding radius are skipped without calling MuJoCo (they cannot touch; the vehicle
        and the y-axis cylinders are both bounded by these circles in the x-z plane), so a
        sample far from every obstacle costs three distance computations.
        """
        placed = False
        for ox, oz, reach, k in self.prefilter_circles:
            if math.hypot(px - ox, pz - oz) <= reach:
                if not placed:
                    self._place((px, pz, phi))
                    placed = True
                m, d, dmax, og = self.model, self._data, self.distmax, self.obstacle_geoms[k]
                if any(mujoco.mj_geomDistance(m, d, vg, og, dmax, None) < 0.0
                       for vg in self.vehicle_geoms):
                    return k
        return None

    def contact_obstacle(self, data: mujoco.MjData) -> int | None:
        """Index of the obstacle in the first vehicle-obstacle contact with penetration in
        ``data``'s contact list (a MuJoCo plant's data after a step), else None."""
        g = contact_obstacle_geom(data, self._vehicle_set, self._obstacle_set)
        return None if g is None else self.obstacle_geoms.index(g)

    def in_contact(self, pose) -> bool:
        """Whether MuJoCo's collision detection reports a vehicle-obstacle contact at pose."""
        self._place(pose)
        mujoco.mj_collision(self.model, self._data)
        return contacts_vehicle_obstacle(self._data, self._vehicle_set, self._obstacle_set)

    def audit(self, poses: np.ndarray) -> ClearanceReport:
        """Audit poses (T, >=3) (paper states work): per-sample clearance and collision."""
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] < 3:
            raise ValueError(f"poses must have shape (T, 3) or (T, 6), got {poses.shape}")
        per = np.array([self.obstacle_distances(p) for p in poses]).reshape(
            len(poses), len(self.obstacle_geoms))
        if len(poses) == 0:
            return ClearanceReport(np.zeros(0), per, float("inf"), False)
        clearance = per.min(axis=1)
        collided = bool(np.any(clearance < 0.0)) or any(self.in_contact(p) for p in poses)
        return ClearanceReport(clearance, per, float(clearance.min()), collided)


def contact_obstacle_geom(data: mujoco.MjData, vehicle_geoms, obstacle_geoms) -> int | None:
    """The obstacle geom id of the first vehicle-obstacle pair with penetration (dist < 0)
    in ``data``'s current contact list, else None."""
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if c.dist < 0:
            if g1 in vehicle_geoms and g2 in obstacle_geoms:
                return g2
            if g2 in vehicle_geoms and g1 in obstacle_geoms:
                return g1
    return None


def contacts_vehicle_obstacle(data: mujoco.MjData, vehicle_geoms, obstacle_geoms) -> bool:
    """Whether ``data``'s current contact list holds a vehicle-obstacle pair with
    penetration (dist < 0)."""
    return contact_obstacle_geom(data, vehicle_geoms, obstacle_geoms) is not None


__all__ = ["DEFAULT_DISTMAX", "PRUNE_SLACK", "ClearanceReport", "CollisionAudit",
           "contact_obstacle_geom", "contacts_vehicle_obstacle"]
