"""Whether a pushed vehicle can still stop: a point-mass braking bound (the push campaign's
physical split, docs/reliability.md, *Pushes and runtime assurance*).

The planar quadrotor's centre of mass is a point mass m driven by its thrust T in [0, T_max]
along b(phi) = (-sin phi, cos phi) and gravity, so the accelerations it can have are

    A = {(T / m) (-sin phi, cos phi) - g e_z : 0 <= T <= T_max, |phi| <= tilt},

a circular sector of radius T_max / m about -g e_z. Braking along a straight line from the
velocity v takes the largest a_b with -a_b v/|v| in A (:func:`braking_deceleration`: where
the ray g e_z - a v/|v| leaves the sector, through its arc or one of its straight sides) and
stops after |v|^2 / (2 a_b) (:func:`stopping_distance`). The room it has is the distance
along v to the first obstacle (its radius grown by the vehicle's circumradius) or to the
arena's edge (:func:`free_distance`). A push is *recoverable* when the stopping distance
from the state at its end is at most that room.

What the bound assumes: the vehicle turns to any attitude at once (no roll dynamics), reacts
only when the push ends (none of its braking during the push), and brakes on the straight
line of its velocity (horizontally: g tan(tilt) = 17.0 m/s^2 at pi/3, 9.5 N of the 14.3 N;
full thrust there would brake at 25.5 m/s^2 but climb off the line the free distance is
measured on). The first makes it optimistic, the others pessimistic; it ignores the matched
disturbance. Units: m, s, N, rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from decm_mj.params import DEFAULT_ARENA_BOX, OBSTACLES, VEHICLE, Obstacle, QuadrotorParams

#: The tilt limit of the bound (rad): the state set's roll bound.
DEFAULT_TILT = math.pi / 3


def braking_deceleration(direction: np.ndarray, params: QuadrotorParams | None = None,
                         tilt: float = DEFAULT_TILT, max_thrust: float | None = None) -> float:
    """The largest constant deceleration a_b (m/s^2) along the unit vector ``direction``
    (2,) (the velocity's direction, world (x, z)) that the thrust set allows (module
    docstring); max_thrust: T_max (N, default 1.5 m g per rotor, both rotors)."""
    p = params or QuadrotorParams()
    d = np.asarray(direction, dtype=float)
    norm = math.hypot(d[0], d[1])
    if not (norm > 0 and math.isfinite(norm)):
        raise ValueError(f"braking direction must be a finite nonzero vector, got {direction!r}")
    if not 0 < tilt < math.pi / 2:
        raise ValueError(f"tilt must be in (0, pi/2) rad, got {tilt!r}")
    t_max = 3.0 * p.mass * p.gravity if max_thrust is None else float(max_thrust)
    radius, g = t_max / p.mass, p.gravity
    if radius <= g:
        raise ValueError(f"the thrust {t_max} N cannot hold the vehicle up")
    # the ray w(a) = g e_z + a q, q = -direction (the acceleration wanted, plus gravity)
    qx, qz = -d[0] / norm, -d[1] / norm
    # leaving through the arc |w| = radius (the ray starts inside: g < radius)
    best = -g * qz + math.sqrt(g * g * qz * qz - g * g + radius * radius)
    # or through a straight side: the sector is the disk cut by the two half-planes bounded
    # by the lines through 0 along e = (-+sin tilt, cos tilt) (convex for tilt < pi/2), so
    # the exit is the first crossing, cross(g e_z + a q, e) = 0
    for ex, ez in ((-math.sin(tilt), math.cos(tilt)), (math.sin(tilt), math.cos(tilt))):
        cross = qx * ez - qz * ex
        if cross != 0.0:
            a = g * ex / cross
            if a > 0:
                best = min(best, a)
    return float(best)


def stopping_distance(velocity: np.ndarray, params: QuadrotorParams | None = None,
                      tilt: float = DEFAULT_TILT, max_thrust: float | None = None) -> float:
    """|v|^2 / (2 a_b) (m) for the world velocity (2,) m/s (0 at rest)."""
    v = np.asarray(velocity, dtype=float)
    speed = math.hypot(v[0], v[1])
    if speed == 0.0:
        return 0.0
    return speed * speed / (2.0 * braking_deceleration(v, params, tilt, max_thrust))


def free_distance(position: np.ndarray, direction: np.ndarray,
                  obstacles: Sequence[Obstacle] = OBSTACLES,
                  arena: tuple[float, float, float, float] = DEFAULT_ARENA_BOX,
                  reach: float = VEHICLE.circumradius) -> float:
    """The distance (m) from ``position`` (2,) along the unit ``direction`` (2,) to the
    first obstacle circle grown by ``reach`` (m; 0 if the point is already inside one) or to
    the arena box (x_min, x_max, z_min, z_max) the centre must stay in."""
    p = np.asarray(position, dtype=float)
    d = np.asarray(direction, dtype=float)
    d = d / math.hypot(d[0], d[1])
    x0, x1, z0, z1 = arena
    out = math.inf
    for i, (lo, hi) in enumerate(((x0, x1), (z0, z1))):
        if d[i] > 0:
            out = min(out, (hi - p[i]) / d[i])
        elif d[i] < 0:
            out = min(out, (lo - p[i]) / d[i])
    for ob in obstacles:
        r = ob.radius + reach
        c = p - ob.center
        b = float(c @ d)
        q = float(c @ c) - r * r
        if q <= 0:
            return 0.0
        disc = b * b - q
        if disc >= 0:
            s = -b - math.sqrt(disc)
            if s >= 0:
                out = min(out, s)
    return max(out, 0.0)


def push_end_state(position: np.ndarray, velocity: np.ndarray, force: np.ndarray,
                   duration: float, params: QuadrotorParams | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(position, velocity) (2,), (2,) at the end of a push of world ``force`` (2,) N over
    ``duration`` s added to a vehicle that would otherwise be at ``position`` with
    ``velocity`` then (its reference): the push's impulse unopposed."""
    m = (params or QuadrotorParams()).mass
    f = np.asarray(force, dtype=float) / m
    return (np.asarray(position, float) + 0.5 * f * duration ** 2,
            np.asarray(velocity, float) + f * duration)


def recoverable(position: np.ndarray, velocity: np.ndarray,
                obstacles: Sequence[Obstacle] = OBSTACLES,
                arena: tuple[float, float, float, float] = DEFAULT_ARENA_BOX,
                params: QuadrotorParams | None = None, tilt: float = DEFAULT_TILT
                ) -> tuple[bool, float, float]:
    """(stopping distance <= free distance, the stopping distance m, the free distance m)
    from a world position (2,) and velocity (2,)."""
    stop = stopping_distance(velocity, params, tilt)
    if stop == 0.0:
        return True, 0.0, free_distance(position, (1.0, 0.0), obstacles, arena)
    free = free_distance(position, velocity, obstacles, arena)
    return stop <= free, stop, free


__all__ = ["DEFAULT_TILT", "braking_deceleration", "free_distance", "push_end_state",
           "recoverable", "stopping_distance"]
