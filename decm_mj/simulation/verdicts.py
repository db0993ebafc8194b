"""How a flight ends: the verdict names, the arena and the physical bounds (docs/run-contract.md).

A flight ends early only on a physical or a computational failure; leaving the certified set
X is *not* a failure (it is reported by the certificate telemetry,
:mod:`decm_mj.simulation.certificate`). The statuses, in the order the loop tests them at a
control sample:

- ``diverged``: a non-finite state, or a speed beyond :class:`PhysicalBounds` (a numerical
  blow-up: the bounds are out of the vehicle's physical reach inside the arena);
- ``flipped``: |phi| >= pi/2 (the thrust no longer has an upward component);
- ``crashed``: the vehicle's centre left the :class:`Arena` (obstacle ``"arena"``), or the
  first contact between a vehicle geom and an obstacle geom (MuJoCo contacts; on the ODE
  backend the geometric overlap test of :class:`decm_mj.simulation.collision.CollisionAudit`
  at every control sample);
- ``controller_failed``: the metric is not positive definite at the state
  (:class:`decm_mj.types.ControllerFailure`), the geodesic did not converge on
  ``GEODESIC_FAILURE_LIMIT`` consecutive samples, or the command is not finite;
- ``error``: user code (a plugged-in controller or disturbance field) raised; the exception
  propagates with the partial rollout attached;
- ``interrupted``: the run was stopped by the user (Ctrl-C);
- ``ok``: the horizon was flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

OK = "ok"
CRASHED = "crashed"
FLIPPED = "flipped"
DIVERGED = "diverged"
CONTROLLER_FAILED = "controller_failed"
ERROR = "error"
INTERRUPTED = "interrupted"

#: Every status a flight's summary can carry.
STATUSES = (OK, CRASHED, FLIPPED, DIVERGED, CONTROLLER_FAILED, ERROR, INTERRUPTED)
#: The statuses of a flight that ended early.
FAILURE_STATUSES = STATUSES[1:]
#: The physical verdicts (a dm_env episode ends with discount 0 on these).
PHYSICAL_FAILURES = (CRASHED, FLIPPED, DIVERGED)
#: The obstacle name of a crash by leaving the arena.
ARENA = "arena"


@dataclass(frozen=True)
class Arena:
    """The box (m) the vehicle's centre must stay in: the navigation area [0, 15]^2 with a
    2 m margin (the MJCF has no floor; tasks start at p_x = p_z = 0 and task 2 dips to
    p_z = -3.7 mm, so the arena must not end at 0)."""

    x_min: float = -2.0
    x_max: float = 17.0
    z_min: float = -2.0
    z_max: float = 17.0

    def __post_init__(self) -> None:
        for lo, hi, name in ((self.x_min, self.x_max, "x"), (self.z_min, self.z_max, "z")):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"arena {name} range [{lo!r}, {hi!r}] must be finite and "
                                 "non-empty")

    def contains(self, px: float, pz: float) -> bool:
        """Whether (p_x, p_z) m lies in the arena (False for nan)."""
        return self.x_min <= px <= self.x_max and self.z_min <= pz <= self.z_max

    def check_start(self, x0) -> None:
        """ValueError naming the position if a start state (6,) is outside the arena."""
        px, pz = float(x0[0]), float(x0[1])
        if not self.contains(px, pz):
            raise ValueError(
                f"start position (p_x, p_z) = ({px:.6g}, {pz:.6g}) m is outside the arena "
                f"[{self.x_min:g}, {self.x_max:g}] x [{self.z_min:g}, {self.z_max:g}] m")

    def to_dict(self) -> dict:
        return {"p_x": [self.x_min, self.x_max], "p_z": [self.z_min, self.z_max]}


@dataclass(frozen=True)
class PhysicalBounds:
    """Bounds whose crossing ends a flight (units: rad, m/s, rad/s).

    flip_angle: |phi| at or beyond which the vehicle has flipped (pi/2).
    max_speed: ||(v_x, v_z)|| beyond which the state has diverged. Out of physical reach: the
    net acceleration stays below 4.3 g (total thrust 3 m g tilted by |phi| < pi/2, gravity,
    the disturbance bound 2 x 2.5 N on 0.486 kg), so from rest across the arena's 26.9 m
    diagonal the speed stays below sqrt(2 * 4.3 g * 26.9 m) = 47.6 m/s.
    max_roll_rate: |phidot| beyond which the state has diverged. Out of physical reach before
    a flip: the roll acceleration stays below (1.5 m g + 5 N) l / J = 793 rad/s^2 (nominal
    plant), so reaching 100 rad/s takes 0.126 s, in which phi turns by 6.3 rad, past pi/2.
    """

    flip_angle: float = math.pi / 2
    max_speed: float = 60.0
    max_roll_rate: float = 100.0

    def __post_init__(self) -> None:
        for name in ("flip_angle", "max_speed", "max_roll_rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"physical bound {name} must be positive and finite, got "
                                 f"{v!r}")

    def to_dict(self) -> dict:
        return {"flip_angle_rad": self.flip_angle, "max_speed_m_s": self.max_speed,
                "max_roll_rate_rad_s": self.max_roll_rate}


DEFAULT_ARENA = Arena()
DEFAULT_BOUNDS = PhysicalBounds()


@dataclass(frozen=True)
class Verdict:
    """Why a flight ended early: status (one of FAILURE_STATUSES), reason (one sentence),
    time_s (simulation time), crash {time_s, obstacle, impact_speed_m_s} for a crash."""

    status: str
    reason: str
    time_s: float
    crash: dict | None = None


def crash_verdict(t: float, obstacle: str, speed: float, how: str) -> Verdict:
    """A crash at t s against ``obstacle`` at ``speed`` m/s (``how`` says what was seen)."""
    return Verdict(CRASHED, f"crashed into {obstacle} at t = {t:.4f} s at "
                   f"{speed:.3g} m/s ({how})", t,
                   {"time_s": t, "obstacle": obstacle, "impact_speed_m_s": speed})


def state_verdict(x, t: float, arena: Arena = DEFAULT_ARENA,
                  bounds: PhysicalBounds = DEFAULT_BOUNDS) -> Verdict | None:
    """The verdict of a paper state x (6 floats) at time t (s): None if the flight may go on,
    else diverged / flipped / crashed (the arena), tested in that order."""
    px, pz, phi, vx, vz, w = (float(v) for v in x)
    if not all(math.isfinite(v) for v in (px, pz, phi, vx, vz, w)):
        return Verdict(DIVERGED, f"the state became non-finite at t = {t:.4f} s: "
                       f"{[px, pz, phi, vx, vz, w]}", t)
    speed = math.hypot(vx, vz)
    if speed > bounds.max_speed:
        return Verdict(DIVERGED, f"the speed {speed:.4g} m/s exceeded the physical bound "
                       f"{bounds.max_speed:g} m/s at t = {t:.4f} s", t)
    if abs(w) > bounds.max_roll_rate:
        return Verdict(DIVERGED, f"the roll rate {w:.4g} rad/s exceeded the physical bound "
                       f"{bounds.max_roll_rate:g} rad/s at t = {t:.4f} s", t)
    if abs(phi) >= bounds.flip_angle:
        return Verdict(FLIPPED, f"the vehicle flipped (phi = {phi:.4g} rad) at t = {t:.4f} s", t)
    if not arena.contains(px, pz):
        return crash_verdict(t, ARENA, speed, f"its centre left the arena at "
                             f"({px:.4g}, {pz:.4g}) m")
    return None


__all__ = ["ARENA", "CONTROLLER_FAILED", "CRASHED", "DEFAULT_ARENA", "DEFAULT_BOUNDS",
           "DIVERGED", "ERROR", "FAILURE_STATUSES", "FLIPPED", "INTERRUPTED", "OK",
           "PHYSICAL_FAILURES", "STATUSES", "Arena", "PhysicalBounds", "Verdict",
           "crash_verdict", "state_verdict"]
