"""Pure 2-D geometry of the obstacle field (no MuJoCo): circle clearances of points and of
the vehicle's rotor-arm rectangle.

The vehicle's collision shape in the (p_x, p_z) plane is a rectangle of half-length
``half_length`` along body x and half-height ``half_height`` along body z, centred on
(p_x, p_z) and rotated by phi (the project's convention: positive phi turns body x toward +z).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from decm_mj.params import OBSTACLES, Obstacle


@dataclass(frozen=True)
class PathClearance:
    """Result of a path check: per-sample clearance (N,) m (min over obstacles), the overall
    minimum, the index and obstacle name where it occurs."""

    clearance: np.ndarray
    min_clearance: float
    argmin: int
    nearest_obstacle: str


def point_clearance(points: np.ndarray, obstacles: Sequence[Obstacle] = OBSTACLES) -> np.ndarray:
    """Signed distance (m) from points (..., 2) to each circle's boundary, (..., n_obstacles).

    Negative inside a circle.
    """
    p = np.asarray(points, dtype=float)
    if p.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {p.shape}")
    centers = np.array([o.center for o in obstacles])
    radii = np.array([o.radius for o in obstacles])
    return np.linalg.norm(p[..., None, :] - centers, axis=-1) - radii


def check_path(points: np.ndarray, obstacles: Sequence[Obstacle] = OBSTACLES) -> PathClearance:
    """Clearance of a point path (N, 2) against the circles (each minus nothing: raw radius)."""
    d = point_clearance(points, obstacles)
    per_sample = d.min(axis=-1)
    i = int(np.argmin(per_sample))
    j = int(np.argmin(d[i]))
    return PathClearance(per_sample, float(per_sample[i]), i, obstacles[j].name)


def rectangle_circle_distance(pose: np.ndarray, half_length: float, half_height: float,
                              center: np.ndarray, radius: float) -> np.ndarray:
    """Signed distance (m) between the vehicle rectangle at poses (..., 3) = (p_x, p_z, phi)
    and a circle; negative when they overlap (then it is minus the circle centre's depth
    inside the rectangle's boundary, minus the radius, when the centre is inside)."""
    pose = np.asarray(pose, dtype=float)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    dx = np.asarray(center)[0] - pose[..., 0]
    dz = np.asarray(center)[1] - pose[..., 1]
    # circle centre in the body frame (body x = (c, s), body z = (-s, c))
    bx = c * dx + s * dz
    bz = -s * dx + c * dz
    qx = np.abs(bx) - half_length
    qz = np.abs(bz) - half_height
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qz, 0.0))
    inside = np.minimum(np.maximum(qx, qz), 0.0)
    return outside + inside - radius
