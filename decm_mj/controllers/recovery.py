"""The recovery controller of the runtime-assurance supervisor
(:mod:`decm_mj.controllers.supervisor`): an attitude-limited tracking law on the nonlinear
planar model, with the input constraints and a disturbance-force observer, that needs no
metric (docs/control-laws.md, *Runtime assurance*).

It flies where the contraction metric is not valid, so it uses nothing of it. In world
coordinates the vehicle is a point mass m driven by the thrust T = u1 + u2 along the body
axis b(phi) = (-sin phi, cos phi), gravity and an unknown force F (the matched disturbance,
a push, a gust), and its attitude by the differential thrust:

    m a = T b(phi) - m g e_z + F,        J phi'' = l (u1 - u2 + rho).

Per control sample (t, x), with the reference (p*, v*, a*) at t in world coordinates:

1. **observer**: F_hat and rho_hat follow m dv/dt - T b(phi) + m g e_z and
   (J / l) dphidot/dt - (u1 - u2) over the last control period, measured from consecutive
   states and the input applied in between, through a first-order filter of bandwidth
   ``observer_bandwidth``;
2. **translation**: v_cmd = v* + sat(k_p (p* - p), v_approach); near an obstacle (within
   ``avoid_distance`` of its circle grown by the vehicle's circumradius and ``clearance``)
   the part of v_cmd toward it is turned along it, to the reference's side, more the closer
   it is; toward an obstacle or an arena side (``edge_clearance`` inside the arena) v_cmd is
   at most sqrt(2 a_avoid d) (a_avoid = ``avoid_deceleration``, d the distance left);
   a_cmd = a* + k_v (v_cmd - v), and where the vehicle approaches faster than that limit
   a_cmd brakes away from it, up to the v^2 / (2 d) that stops within d; the force wanted
   F_des = m (a_cmd + g e_z) - F_hat, its vertical part at least ``min_lift`` m g;
3. **attitude**: phi_des = atan2(-F_x, F_z) clipped to +-``max_tilt`` (the state set's roll
   bound); the thrust T = F_des . b(phi) (along the present body axis), or where the tilt
   limit binds T = F_z / cos(phi), the vertical force kept (braking on the line of the
   velocity rather than climbing off it); the roll acceleration
   w^2 (phi_des - phi) - 2 zeta w phidot;
4. **input constraints**: the differential thrust first (attitude before translation), then
   the collective within what leaves both rotors in U = [0, u_max]^2.

Braking: with the push's velocity the tilt limit binds, and the law brakes at the tilt limit
holding its height (horizontally g tan(max_tilt)), the straight-line braking of the push
campaign's bound (:mod:`decm_mj.dynamics.braking`, docs/reliability.md). Reaching the
reference: the approach speed relative to it is at most ``approach_speed``, around the
obstacles on the way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from decm_mj.params import VEHICLE, Obstacle, QuadrotorParams, input_set
from decm_mj.types import ControlOutput, Reference


def _positive(name: str, value) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ValueError(f"recovery {name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class RecoverySettings:
    """Gains and limits of the recovery law (module docstring).

    max_tilt: |phi_des| bound (rad; the state set's pi/3); position_gain k_p (1/s);
    approach_speed: bound on k_p |p* - p| (m/s); velocity_gain k_v (1/s);
    attitude_frequency w (rad/s) and attitude_damping zeta of the roll loop;
    observer_bandwidth (rad/s) of the force and torque observer; min_lift: the vertical force
    asked for is at least min_lift m g (dimensionless, in (0, 1]); clearance: kept beyond each
    obstacle grown by the vehicle's circumradius (m); edge_clearance: kept inside the arena
    (m); avoid_deceleration: the deceleration the speed limit toward an obstacle or an edge
    allows for (m/s^2; half the straight-line braking at the tilt limit, g tan(pi/3));
    avoid_distance: within this distance of an obstacle (beyond its clearance, m) the
    commanded velocity toward it is turned along it, fully at the clearance."""

    max_tilt: float = math.pi / 3
    position_gain: float = 1.5
    approach_speed: float = 1.0
    velocity_gain: float = 4.0
    attitude_frequency: float = 25.0
    attitude_damping: float = 0.8
    observer_bandwidth: float = 20.0
    min_lift: float = 0.3
    clearance: float = 0.25
    edge_clearance: float = 0.3
    avoid_deceleration: float = 8.0
    avoid_distance: float = 1.0

    def __post_init__(self) -> None:
        for name in ("max_tilt", "position_gain", "approach_speed", "velocity_gain",
                     "attitude_frequency", "attitude_damping", "observer_bandwidth",
                     "min_lift", "avoid_deceleration", "avoid_distance"):
            _positive(name, getattr(self, name))
        for name in ("clearance", "edge_clearance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"recovery {name} must be a finite number >= 0, got {v!r}")
        if self.max_tilt >= math.pi / 2:
            raise ValueError(f"recovery max_tilt must be below pi/2 rad, got {self.max_tilt!r}")
        if self.min_lift > 1:
            raise ValueError(f"recovery min_lift must be in (0, 1], got {self.min_lift!r}")


class RecoveryController:
    """The recovery law (module docstring) tracking ``reference`` (a
    :class:`decm_mj.types.Reference`; ``sample_one`` used when it has one). A controller
    (``reset``, ``command``); :meth:`observe` advances the observer alone, so a supervisor
    keeps it current while another controller flies (:meth:`applied` records the input that
    flew). params: the controller's model."""

    name = "recovery"
    rate = math.nan

    def __init__(self, reference: Reference, settings: RecoverySettings | None = None,
                 params: QuadrotorParams | None = None, obstacles: Sequence[Obstacle] = (),
                 arena: tuple[float, float, float, float] | None = None) -> None:
        self.settings = settings or RecoverySettings()
        st = self.settings
        reach = VEHICLE.circumradius + st.clearance
        #: (x, z, grown radius) of each obstacle (m)
        self._circles = tuple((float(o.center_x), float(o.center_z), float(o.radius) + reach)
                              for o in obstacles)
        #: the arena's four sides as (normal x, normal z, offset): n . p >= offset inside
        self._sides = () if arena is None else (
            (1.0, 0.0, arena[0] + st.edge_clearance), (-1.0, 0.0, -arena[1] + st.edge_clearance),
            (0.0, 1.0, arena[2] + st.edge_clearance), (0.0, -1.0, -arena[3] + st.edge_clearance))
        self.reference = reference
        self.params = p = params or QuadrotorParams()
        self._sample_one = getattr(reference, "sample_one", None)
        u = input_set(p)
        self._u_max = float(u.hi[0])
        if float(u.lo[0]) != 0.0 or float(u.lo[1]) != 0.0 or float(u.hi[1]) != self._u_max:
            raise ValueError(f"the recovery law needs U = [0, u_max]^2, got {u}")
        self._m, self._g, self._J, self._l = p.mass, p.gravity, p.inertia, p.arm
        self.last_geodesic = None
        self._dt = math.nan
        self._prev: tuple | None = None
        self._input: tuple | None = None
        self.force = np.zeros(2)
        self.torque_thrust = 0.0

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        self._dt = float(control_dt)
        self._beta = -math.expm1(-self.settings.observer_bandwidth * self._dt)
        self._prev = self._input = None
        self.force = np.zeros(2)  # F_hat, world frame, N
        self.torque_thrust = 0.0  # rho_hat, N of differential thrust

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._sample_one is not None:
            return self._sample_one(t)
        x, u = self.reference.sample(np.array([t]))
        return x[0], u[0]

    def observe(self, x: np.ndarray) -> None:
        """Advance the observer to the state x (6,): what the last control period measured
        against the input :meth:`applied` recorded for it (nothing before the first
        recorded input, or for a non-finite state)."""
        phi, vx, vz, w = float(x[2]), float(x[3]), float(x[4]), float(x[5])
        c, s = math.cos(phi), math.sin(phi)
        vwx, vwz = vx * c - vz * s, vx * s + vz * c
        if not all(map(math.isfinite, (vwx, vwz, w, s))):
            self._prev, self._input = None, None
            return
        prev, inp = self._prev, self._input
        if prev is not None and inp is not None:
            pvx, pvz, pw, ps, pc = prev
            total, diff = inp
            m, inv_dt, b = self._m, 1.0 / self._dt, self._beta
            fx = m * (vwx - pvx) * inv_dt + total * ps  # m a - T b(phi), b = (-sin, cos)
            fz = m * (vwz - pvz) * inv_dt - total * pc + m * self._g
            rho = self._J / self._l * (w - pw) * inv_dt - diff
            f = self.force
            f[0] += b * (fx - f[0])
            f[1] += b * (fz - f[1])
            self.torque_thrust += b * (rho - self.torque_thrust)
        self._prev, self._input = (vwx, vwz, w, s, c), None

    def applied(self, u1: float, u2: float) -> None:
        """Record the input (N) applied over the control period that starts at the state
        last observed."""
        self._input = (u1 + u2, u1 - u2)

    def law(self, t: float, x: np.ndarray) -> tuple[float, float, bool, np.ndarray,
                                                      np.ndarray]:
        """(u1, u2 N, saturated, x_ref (6,), u_ref (2,)) at (t, x) without touching the
        observer."""
        st = self.settings
        x_ref, u_ref = self._reference(t)
        m, g = self._m, self._g
        px, pz, phi, vx, vz, w = (float(v) for v in x)
        c, s = math.cos(phi), math.sin(phi)
        vwx, vwz = vx * c - vz * s, vx * s + vz * c
        rphi = float(x_ref[2])
        rc, rs = math.cos(rphi), math.sin(rphi)
        rvx, rvz = float(x_ref[3]), float(x_ref[4])
        rvwx, rvwz = rvx * rc - rvz * rs, rvx * rs + rvz * rc
        thrust_ref = float(u_ref[0] + u_ref[1]) / m
        ax_ref, az_ref = -thrust_ref * rs, thrust_ref * rc - g
        # translation: approach the reference at a bounded relative speed
        ex, ez = float(x_ref[0]) - px, float(x_ref[1]) - pz
        kx, kz = st.position_gain * ex, st.position_gain * ez
        k = math.hypot(kx, kz)
        if k > st.approach_speed:
            kx, kz = kx * st.approach_speed / k, kz * st.approach_speed / k
        cx, cz = rvwx + kx, rvwz + kz
        # near an obstacle or an edge: the commanded velocity toward it turned along it (to
        # the side of the reference) and at most what stops within the distance left; at
        # least the deceleration that stops the present velocity toward it
        near = self._nearby(px, pz)
        for nx, nz, d, around in near:
            toward = -(cx * nx + cz * nz)
            if toward <= 0.0:
                continue
            if around and d < st.avoid_distance:
                # the part toward it goes around it instead, more the closer it is
                side = ex * -nz + ez * nx  # the reference's side of the normal
                tx, tz = (-nz, nx) if side >= 0.0 else (nz, -nx)
                share = 1.0 - max(d, 0.0) / st.avoid_distance
                cx, cz = (cx + share * toward * (nx + tx), cz + share * toward * (nz + tz))
                toward = -(cx * nx + cz * nz)
            limit = math.sqrt(2.0 * st.avoid_deceleration * max(d, 0.0))
            if toward > limit:
                cx, cz = cx + (toward - limit) * nx, cz + (toward - limit) * nz
        ax = ax_ref + st.velocity_gain * (cx - vwx)
        az = az_ref + st.velocity_gain * (cz - vwz)
        for nx, nz, d, _ in near:
            # approaching faster than the speed limit: brake away from it, from nothing at
            # the limit to the deceleration v^2 / (2 d) that stops within d 0.5 m/s above it
            toward = -(vwx * nx + vwz * nz)
            room = max(d, 0.05)
            limit2 = 2.0 * st.avoid_deceleration * max(d, 0.0)
            over = toward - math.sqrt(limit2)
            if toward > 0.0 and over > 0.0:
                need = (toward * toward - limit2) / (2.0 * room) \
                    + st.avoid_deceleration * min(1.0, over / 0.5)
                away = ax * nx + az * nz
                if away < need:
                    ax, az = ax + (need - away) * nx, az + (need - away) * nz
        fx = m * ax - self.force[0]
        fz = max(m * (az + g) - self.force[1], st.min_lift * m * g)
        # attitude within the tilt limit; the thrust along the present body axis, or, where
        # the tilt limit binds, the one that keeps the vertical force (brake on the line)
        phi_des = math.atan2(-fx, fz)
        if abs(phi_des) > st.max_tilt:
            phi_des = math.copysign(st.max_tilt, phi_des)
            thrust = fz / max(c, 0.2)
        else:
            thrust = -fx * s + fz * c
        wa, zeta = st.attitude_frequency, st.attitude_damping
        alpha = wa * wa * (phi_des - phi) - 2.0 * zeta * wa * w
        diff = self._J / self._l * alpha - self.torque_thrust
        # input constraints: the differential first, then the collective
        umax = self._u_max
        d = min(max(diff, -umax), umax)
        a = abs(d)
        total = min(max(thrust, a), 2.0 * umax - a)
        saturated = d != diff or total != thrust
        # both in [0, u_max] by construction; the clip only removes the rounding of the halves
        u1 = min(max(0.5 * (total + d), 0.0), umax)
        u2 = min(max(0.5 * (total - d), 0.0), umax)
        return u1, u2, saturated, x_ref, u_ref

    def _nearby(self, px: float, pz: float) -> list[tuple[float, float, float, bool]]:
        """(n_x, n_z, d, around) of each obstacle and arena side: the unit normal pointing
        away from it at the position, the distance beyond its clearance (m; negative inside)
        and whether one can go around it (an obstacle, not a side)."""
        out = []
        for ox, oz, r in self._circles:
            dx, dz = px - ox, pz - oz
            dist = math.hypot(dx, dz)
            if dist > 0.0:
                out.append((dx / dist, dz / dist, dist - r, True))
        for nx, nz, offset in self._sides:
            out.append((nx, nz, nx * px + nz * pz - offset, False))
        return out

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        """The recovery command at (t, x), flown on its own: observe, the law, and the
        command recorded as the next period's input."""
        self.observe(x)
        u1, u2, saturated, x_ref, u_ref = self.law(t, x)
        self.applied(u1, u2)
        return ControlOutput(u=np.array((u1, u2)), x_ref=np.asarray(x_ref, dtype=float),
                             u_ref=np.asarray(u_ref, dtype=float), saturated=saturated)


__all__ = ["RecoveryController", "RecoverySettings"]
