"""Disturbances outside the paper's matched channel: a body force and torque in the world
frame, plus composition with matched fields.

The paper's model only covers matched disturbances, x' = f(x) + B(x)(u + d), with d (2,) in N
per rotor. Real vehicles also feel forces that do not act through the rotors (wind on the
airframe, a push). A *body-force field* adds, besides its matched part ``__call__(t, x) -> (2,)``
(zeros for a pure body force), a method

    ``body(t, x) -> (3,)``: the world-frame force (F_x, F_z) in N and the torque tau in N m
    about the out-of-plane axis, positive in the sense of positive phi (it raises phidot).

Both plants apply it in every physics step: MuJoCo through the same ``xfrc_applied`` wrench as
the matched part, the ODE plant inside its RK4 stages. In the paper's state, with
c = cos(phi), s = sin(phi), m the mass and J the inertia:

    v_x' += (c F_x + s F_z) / m,   v_z' += (-s F_x + c F_z) / m,   phidot' += tau / J.

Flights with a body force are outside Theorem 1's model. A field whose body force acts only at
some times can say when, with a method

    ``unmatched_acts(t_start, t_end) -> (N,) bool``: whether its body part can be non-zero
    anywhere in [t_start_i, t_end_i) (arrays (N,) of s),

and the certificate then checks the samples outside those intervals
(:func:`unmatched_acting`); a field without it (the gust: it acts all flight) keeps the whole
flight outside the theorem. Fields here:

* :class:`GustField`: a seeded wind-gust force, a sum of sinusoids whose amplitudes follow the
  Dryden longitudinal spectrum (a standard turbulence model), mean plus gusts per axis;
* :class:`Push`: a rectangular force pulse (time, duration, direction, magnitude), as a body
  force or as a matched per-rotor force;
* :class:`CombinedDisturbance`: the sum of fields (e.g. the paper's field plus gusts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from decm_mj.params import INPUT_DIM

#: Length of a body wrench (F_x, F_z, tau).
BODY_DIM = 3
_ZERO2 = np.zeros(INPUT_DIM)
_ZERO2.setflags(write=False)


def has_body_force(field_) -> bool:
    """Whether a disturbance field has a body-force part (a callable ``body(t, x)``)."""
    return callable(getattr(field_, "body", None))


def is_matched(field_) -> bool:
    """Whether a disturbance field acts through the rotors only (the paper's matched model):
    its own ``matched`` flag where it states one (a push on the rotors has a ``body`` method
    that is always zero), else whether it has no body-force part. None (no field): True."""
    matched = getattr(field_, "matched", None)
    if isinstance(matched, bool):
        return matched
    return not has_body_force(field_)


def unmatched_acting(field_, t_start: np.ndarray, t_end: np.ndarray) -> np.ndarray | None:
    """(N,) bool: where a field's unmatched (body) part can act in [t_start_i, t_end_i)
    (arrays (N,) of s): all false for a matched field (or None, no field); the field's own
    ``unmatched_acts(t_start, t_end)`` where it has one; None when it has a body part and
    cannot say when it acts (then it acts, as far as anyone knows, all the time). A result
    of the wrong shape or type raises ValueError naming the field."""
    t_start = np.asarray(t_start, dtype=float).reshape(-1)
    t_end = np.asarray(t_end, dtype=float).reshape(-1)
    if field_ is None or is_matched(field_):
        return np.zeros(t_start.shape, dtype=bool)
    says = getattr(field_, "unmatched_acts", None)
    if not callable(says):
        return None
    acts = np.asarray(says(t_start, t_end))
    if acts.shape != t_start.shape or acts.dtype != bool:
        raise ValueError(f"disturbance field {field_!r}: unmatched_acts returned "
                         f"{acts.dtype} of shape {acts.shape}; expected bool of shape "
                         f"{t_start.shape}")
    return acts


def checked_body(field_, t: float, x: np.ndarray) -> np.ndarray:
    """Evaluate ``field_.body(t, x)`` once and validate it: shape (3,), finite."""
    w = np.asarray(field_.body(t, x), dtype=float)
    if w.shape != (BODY_DIM,):
        raise ValueError(f"disturbance field {field_!r} returned a body wrench of shape "
                         f"{w.shape} at t={t:.6g}; expected (3,) = (F_x, F_z, tau)")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"disturbance field {field_!r} returned a non-finite body wrench {w} "
                         f"at t={t:.6g}")
    return w


def body_acceleration(phi: float, wrench, mass: float, inertia: float
                      ) -> tuple[float, float, float]:
    """(v_x', v_z', phidot') contributions of a world-frame wrench (F_x, F_z, tau) on the
    paper's body-frame velocities (m/s^2, m/s^2, rad/s^2)."""
    c, s = math.cos(phi), math.sin(phi)
    fx, fz, tau = wrench[0], wrench[1], wrench[2]
    return (c * fx + s * fz) / mass, (-s * fx + c * fz) / mass, tau / inertia


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (
        value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class GustField:
    """A seeded wind-gust force on the airframe (world frame), N.

    F_i(t) = mean_i + sum_k a_k sin(omega_k t + theta_{i,k}) for i in (x, z), with n_modes
    frequencies spaced evenly in log between f_min and f_max (Hz) and amplitudes
    a_k = sqrt(2 S(omega_k) d omega_k), where S is the Dryden longitudinal spectrum
    S(omega) = sigma^2 (2 L / (pi V)) / (1 + (L omega / V)^2), scaled so that the gust's
    standard deviation per axis is ``sigma`` (N). The phases theta come from ``seed``: two
    fields with the same parameters are identical, deterministic functions of time.

    sigma: gust standard deviation per axis, N (>= 0); length_scale L (m) and airspeed V
    (m/s) set the corner frequency V / (2 pi L) (Hz); mean: steady wind force (F_x, F_z), N;
    torque_arm: the torque tau = torque_arm * F_x (N m; 0 = the force acts at the centre).
    """

    sigma: float = 0.3
    length_scale: float = 2.0
    airspeed: float = 2.0
    mean: tuple[float, float] = (0.0, 0.0)
    n_modes: int = 24
    f_min: float = 0.05
    f_max: float = 5.0
    torque_arm: float = 0.0
    seed: int = 0
    _table: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _positive("gust sigma", self.sigma, allow_zero=True)
        _positive("gust length_scale", self.length_scale)
        _positive("gust airspeed", self.airspeed)
        _positive("gust f_min", self.f_min)
        if not (isinstance(self.n_modes, int) and self.n_modes >= 1):
            raise ValueError(f"gust n_modes must be a whole number >= 1, got {self.n_modes!r}")
        if not (isinstance(self.f_max, (int, float)) and self.f_max > self.f_min):
            raise ValueError(f"gust f_max must exceed f_min = {self.f_min}, got {self.f_max!r}")
        mean = tuple(float(v) for v in self.mean)
        if len(mean) != 2 or not all(math.isfinite(v) for v in mean):
            raise ValueError(f"gust mean must be two finite forces (F_x, F_z), got {self.mean!r}")
        object.__setattr__(self, "mean", mean)
        if not math.isfinite(self.torque_arm):
            raise ValueError(f"gust torque_arm must be finite, got {self.torque_arm!r}")
        omega = 2 * math.pi * np.geomspace(self.f_min, self.f_max, self.n_modes)
        edges = np.sqrt(omega[1:] * omega[:-1])
        d_omega = np.diff(np.concatenate([[omega[0] ** 2 / edges[0]], edges,
                                          [omega[-1] ** 2 / edges[-1]]]))
        L, V = self.length_scale, self.airspeed
        spectrum = (2 * L / (math.pi * V)) / (1 + (L * omega / V) ** 2)
        amplitude = np.sqrt(2 * spectrum * d_omega)
        norm = math.sqrt(float(np.sum(amplitude ** 2)) / 2)  # std of the unscaled sum
        amplitude = amplitude * (self.sigma / norm)
        phases = np.random.default_rng(self.seed).uniform(0, 2 * math.pi, (2, self.n_modes))
        object.__setattr__(self, "_table", (omega, amplitude, phases))

    def force(self, t: float) -> tuple[float, float]:
        """The gust force (F_x, F_z) at time t, N."""
        omega, amplitude, phases = self._table
        arg = omega * t
        fx = self.mean[0] + float(amplitude @ np.sin(arg + phases[0]))
        fz = self.mean[1] + float(amplitude @ np.sin(arg + phases[1]))
        return fx, fz

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return _ZERO2  # no matched part

    def body(self, t: float, x: np.ndarray) -> np.ndarray:
        fx, fz = self.force(t)
        return np.array([fx, fz, self.torque_arm * fx])


#: Where a push acts: on the airframe (world-frame force) or on the rotors (matched).
PUSH_CHANNELS = ("body", "matched")


@dataclass(frozen=True)
class Push:
    """A rectangular force pulse from ``time`` (s) for ``duration`` (s).

    channel "body": a world-frame force of ``magnitude`` N in the direction ``angle_deg``
    (0 = +x, 90 = +z) on the airframe; channel "matched": ``magnitude`` N split evenly over
    the rotors (a collective thrust change along body z, inside the paper's model; the angle
    is ignored)."""

    time: float = 3.0
    duration: float = 0.2
    magnitude: float = 2.0
    angle_deg: float = 0.0
    channel: str = "body"

    def __post_init__(self) -> None:
        _positive("push time", self.time, allow_zero=True)
        _positive("push duration", self.duration)
        if not (isinstance(self.magnitude, (int, float)) and math.isfinite(self.magnitude)):
            raise ValueError(f"push magnitude must be a finite force in N, got "
                             f"{self.magnitude!r}")
        if not math.isfinite(self.angle_deg):
            raise ValueError(f"push angle must be finite, got {self.angle_deg!r}")
        if self.channel not in PUSH_CHANNELS:
            raise ValueError(f"push channel must be one of {', '.join(PUSH_CHANNELS)}, got "
                             f"{self.channel!r}")

    def active(self, t: float) -> bool:
        return self.time <= t < self.time + self.duration

    @property
    def matched(self) -> bool:
        """A push on the rotors is matched; one on the airframe is not."""
        return self.channel == "matched"

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.channel == "matched" and self.active(t):
            half = 0.5 * self.magnitude
            return np.array([half, half])
        return _ZERO2

    def unmatched_acts(self, t_start: np.ndarray, t_end: np.ndarray) -> np.ndarray:
        """(N,) bool: the body push overlaps [t_start_i, t_end_i) (all false on the rotors'
        channel)."""
        t_start, t_end = np.asarray(t_start, dtype=float), np.asarray(t_end, dtype=float)
        if self.channel != "body":
            return np.zeros(t_start.shape, dtype=bool)
        return (t_start < self.time + self.duration) & (t_end > self.time)

    def body(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.channel == "body" and self.active(t):
            a = math.radians(self.angle_deg)
            return np.array([self.magnitude * math.cos(a), self.magnitude * math.sin(a), 0.0])
        return np.zeros(BODY_DIM)


@dataclass(frozen=True)
class CombinedDisturbance:
    """The sum of several fields: matched parts add, body parts add (fields without a body
    part contribute none)."""

    fields: tuple

    def __post_init__(self) -> None:
        fields = tuple(self.fields)
        if not fields or not all(callable(f) for f in fields):
            raise ValueError(f"a combined disturbance needs callable fields, got {self.fields!r}")
        object.__setattr__(self, "fields", fields)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        total = np.zeros(INPUT_DIM)
        for f in self.fields:
            total = total + np.asarray(f(t, x), dtype=float)
        return total

    @property
    def matched(self) -> bool:
        """Matched when every part is."""
        return all(is_matched(f) for f in self.fields)

    @property
    def unmatched_acts(self):
        """Where any part's body force can act (:func:`unmatched_acting` of each part);
        None (no such method) when a part cannot say."""
        parts = [f for f in self.fields if not is_matched(f)]
        if not all(callable(getattr(f, "unmatched_acts", None)) for f in parts):
            return None

        def acts(t_start: np.ndarray, t_end: np.ndarray) -> np.ndarray:
            out = np.zeros(np.shape(t_start), dtype=bool)
            for f in parts:
                out |= unmatched_acting(f, t_start, t_end)
            return out
        return acts

    def body(self, t: float, x: np.ndarray) -> np.ndarray:
        total = np.zeros(BODY_DIM)
        for f in self.fields:
            if has_body_force(f):
                total = total + np.asarray(f.body(t, x), dtype=float)
        return total


__all__ = ["BODY_DIM", "PUSH_CHANNELS", "CombinedDisturbance", "GustField", "Push",
           "body_acceleration", "checked_body", "has_body_force", "is_matched",
           "unmatched_acting"]
