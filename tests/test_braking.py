"""The point-mass braking bound (decm_mj.dynamics.braking): the deceleration against a
brute-force search of the thrust set, the stopping distance against integrating the point
mass, the free distance against a ray march."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.dynamics.braking import (
    braking_deceleration,
    free_distance,
    push_end_state,
    recoverable,
    stopping_distance,
)
from decm_mj.params import OBSTACLES, VEHICLE, Obstacle, QuadrotorParams

P = QuadrotorParams()
T_MAX = 3.0 * P.mass * P.gravity  # 14.3 N


def _brute_force(direction, tilt=math.pi / 3, n=801):
    """max a with -a d in A, over a fine grid of thrusts and tilts."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    T, phi = np.meshgrid(np.linspace(0, T_MAX, n), np.linspace(-tilt, tilt, n))
    ax, az = -T / P.mass * np.sin(phi), T / P.mass * np.cos(phi) - P.gravity
    along = -(ax * d[0] + az * d[1])  # deceleration along d
    side = np.abs(ax * d[1] - az * d[0])  # acceleration across d
    ok = side < 0.05
    return along[ok].max()


@pytest.mark.parametrize("angle_deg", [0, 30, 45, 90, 135, 180, 225, 270, 300])
def test_the_deceleration_is_the_largest_the_thrust_set_allows(angle_deg):
    a = math.radians(angle_deg)
    d = (math.cos(a), math.sin(a))
    assert braking_deceleration(d) == pytest.approx(_brute_force(d), rel=0.01, abs=0.02)


def test_known_directions():
    # horizontal, on a straight line: at the tilt limit the thrust that holds the height,
    # g tan(tilt) (9.5 N of the 14.3 N; full thrust there would climb)
    assert braking_deceleration((1, 0)) == pytest.approx(P.gravity * math.tan(math.pi / 3))
    # along 45 deg down: the arc, full thrust
    down = braking_deceleration((math.sqrt(0.5), -math.sqrt(0.5)))
    w = np.array([0.0, P.gravity]) + down * np.array([-math.sqrt(0.5), math.sqrt(0.5)])
    assert np.linalg.norm(w) == pytest.approx(T_MAX / P.mass)
    # rising: thrust off, gravity alone
    assert braking_deceleration((0, 1)) == pytest.approx(P.gravity)
    # falling: full thrust upright, minus gravity
    assert braking_deceleration((0, -1)) == pytest.approx(T_MAX / P.mass - P.gravity)


def test_the_point_mass_stops_at_the_stopping_distance():
    v0 = np.array([-6.0, 2.5])
    a = braking_deceleration(v0)
    dt, p, v = 1e-5, np.zeros(2), v0.copy()
    d = v0 / np.linalg.norm(v0)
    while v @ d > 0:
        v = v - a * d * dt
        p = p + v * dt
    assert np.linalg.norm(p) == pytest.approx(stopping_distance(v0), rel=1e-3)
    assert stopping_distance((0.0, 0.0)) == 0.0


def test_the_free_distance_is_the_first_obstacle_or_the_arena_edge():
    arena = (-2.0, 17.0, -2.0, 17.0)
    # toward obstacle 3 at (5, 3) from (2, 3): 3 m minus its radius and the vehicle's reach
    reach = VEHICLE.circumradius
    assert free_distance((2, 3), (1, 0), arena=arena) == pytest.approx(3 - 0.6 - reach)
    # toward open space: the arena's edge
    assert free_distance((2, 3), (-1, 0), arena=arena) == pytest.approx(4.0)
    assert free_distance((2, 3), (0, -1), arena=arena) == pytest.approx(5.0)
    # a ray march agrees in an arbitrary direction
    rng = np.random.default_rng(1)
    for _ in range(20):
        p0 = rng.uniform(0, 15, 2)
        if min(math.dist(p0, o.center) - o.radius - reach for o in OBSTACLES) <= 0:
            continue
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        s = np.arange(0, 40, 1e-3)
        pts = p0 + s[:, None] * d
        hit = np.zeros(len(s), bool)
        for o in OBSTACLES:
            hit |= np.linalg.norm(pts - o.center, axis=1) <= o.radius + reach
        hit |= (pts[:, 0] < arena[0]) | (pts[:, 0] > arena[1]) | (pts[:, 1] < arena[2]) \
            | (pts[:, 1] > arena[3])
        assert free_distance(p0, d, arena=arena) == pytest.approx(s[np.argmax(hit)], abs=2e-3)
    # inside a grown obstacle: no room
    assert free_distance((5.0, 3.5), (1, 0)) == 0.0


def test_a_push_is_recoverable_when_the_room_exceeds_the_stopping_distance():
    # the reference at rest at (2, 3); a 20 N push for 0.2 s: 8.23 m/s, 0.82 m on, then
    # 1.99 m to stop: toward +x obstacle 3 leaves 1.33 m (no), toward -x the edge 3.18 m
    for angle, expected in ((0.0, False), (180.0, True)):
        f = 20.0 * np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
        p, v = push_end_state((2.0, 3.0), (0.0, 0.0), f, 0.2)
        assert np.linalg.norm(v) == pytest.approx(20.0 * 0.2 / P.mass)
        ok, stop, free = recoverable(p, v)
        assert stop == pytest.approx(np.linalg.norm(v) ** 2 / (2 * braking_deceleration(v)))
        assert ok == (stop <= free) == expected
    # nearly touching an obstacle with any speed toward it: not recoverable
    assert not recoverable((5.0 - 0.6 - VEHICLE.circumradius - 0.01, 3.0), (3.0, 0.0))[0]
    assert recoverable((8.0, 10.0), (0.0, 0.0))[0]


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="direction"):
        braking_deceleration((0.0, 0.0))
    with pytest.raises(ValueError, match="tilt"):
        braking_deceleration((1.0, 0.0), tilt=2.0)
    with pytest.raises(ValueError, match="hold the vehicle up"):
        braking_deceleration((1.0, 0.0), max_thrust=1.0)
    assert free_distance((1, 1), (1, 0), obstacles=[Obstacle("o", 3.0, 1.0, 0.5)],
                         arena=(0, 10, 0, 10), reach=0.0) == pytest.approx(1.5)
