"""Validated timing and options of one closed-loop run (:class:`SimulationConfig`).

The clocks (docs/run-contract.md): physics step ``sim_dt``, control period ``control_dt`` (a
whole multiple of sim_dt), estimator period ``estimator_dt`` (a whole multiple of
control_dt), log period ``log_dt`` (a whole multiple of control_dt); the input delay is a
whole multiple of sim_dt.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field

import numpy as np

from decm_mj.dynamics.disturbance import DEFAULT_SIGN, PaperDisturbance
from decm_mj.fileio import git_commit
from decm_mj.params import (
    DEFAULT_MOTOR_TAU,
    DEFAULT_TIME_STEPS,
    OBSTACLES,
    STATE_DIM,
    whole_multiple,
)
from decm_mj.simulation.certificate import CertificateSettings
from decm_mj.simulation.mjcf import MODEL_PATH, PlantMismatch, check_motor_tau
from decm_mj.simulation.verdicts import (
    DEFAULT_ARENA,
    DEFAULT_BOUNDS,
    Arena,
    PhysicalBounds,
)
from decm_mj.version import __version__

#: How a crash into an obstacle is detected (the summary's ``crash_detection``).
CRASH_DETECTION = {
    "mujoco": "MuJoCo contacts (vehicle geom - obstacle geom, penetration < 0) after every "
              "physics step, acted on at the next control sample",
    "geometric": "geometric overlap test (signed distance < 0, mj_geomDistance) at every "
                 "control sample",
}

#: The plants a flight can run on: MuJoCo (``mj_step``) or RK4 on the analytic model.
BACKENDS = ("mujoco", "ode")
#: The default disturbance field: the paper's d(x) with the authors' sign.
DEFAULT_DISTURBANCE = PaperDisturbance(DEFAULT_SIGN)


def _check_positive(name: str, value) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number of seconds, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SimulationConfig:
    """Validated timing and options of one run (all times in s).

    motor_tau: the rotors' first-order thrust lag (s, 0 = ideal thrust).
    Derived integers: steps_per_control (control_dt / sim_dt), controls_per_log
    (log_dt / control_dt), delay_steps (delay / sim_dt), n_control (number of control
    periods simulated, duration / control_dt rounded to the nearest integer, >= 1).
    """

    duration: float
    sim_dt: float = DEFAULT_TIME_STEPS.sim_dt
    control_dt: float = DEFAULT_TIME_STEPS.control_dt
    log_dt: float = DEFAULT_TIME_STEPS.log_dt
    estimator_dt: float | None = None
    delay: float = 0.0
    backend: str = "mujoco"
    start_noise: float = 0.0
    measurement_noise: float | tuple[float, ...] | None = None
    mismatch: PlantMismatch = field(default_factory=PlantMismatch)
    contacts: bool = True
    arena: Arena = DEFAULT_ARENA
    bounds: PhysicalBounds = DEFAULT_BOUNDS
    motor_tau: float = DEFAULT_MOTOR_TAU

    def __post_init__(self) -> None:
        _check_positive("duration", self.duration)
        _check_positive("sim_dt", self.sim_dt)
        _check_positive("control_dt", self.control_dt)
        _check_positive("log_dt", self.log_dt)
        whole_multiple("control_dt", self.control_dt, "sim_dt", self.sim_dt)
        whole_multiple("log_dt", self.log_dt, "control_dt", self.control_dt)
        if self.estimator_dt is not None:
            _check_positive("estimator_dt", self.estimator_dt)
            whole_multiple("estimator_dt", self.estimator_dt, "control_dt", self.control_dt)
        if not (isinstance(self.delay, (int, float)) and math.isfinite(self.delay)
                and self.delay >= 0):
            raise ValueError(f"delay must be a non-negative number of seconds, got "
                             f"{self.delay!r}")
        if self.delay > 0:
            whole_multiple("delay", self.delay, "sim_dt", self.sim_dt)
        if self.backend not in BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; valid: {', '.join(BACKENDS)}")
        if not (isinstance(self.start_noise, (int, float)) and math.isfinite(self.start_noise)
                and self.start_noise >= 0):
            raise ValueError(f"start_noise must be >= 0 m, got {self.start_noise!r}")
        if self.measurement_noise is not None:  # a float or a tuple of floats
            object.__setattr__(self, "measurement_noise", (
                float(self.measurement_noise) if np.ndim(self.measurement_noise) == 0
                else tuple(float(v) for v in self.measurement_noise)))
            std = np.broadcast_to(np.asarray(self.measurement_noise, float), (STATE_DIM,))
            if not (np.all(np.isfinite(std)) and np.all(std >= 0)):
                raise ValueError(f"measurement_noise must be >= 0 (scalar or 6 values), got "
                                 f"{self.measurement_noise!r}")
        check_motor_tau(self.motor_tau)
        if not isinstance(self.mismatch, PlantMismatch):
            raise TypeError(f"mismatch must be a PlantMismatch, got {self.mismatch!r}")
        if not isinstance(self.arena, Arena):
            raise TypeError(f"arena must be an Arena, got {self.arena!r}")
        if not isinstance(self.bounds, PhysicalBounds):
            raise TypeError(f"bounds must be PhysicalBounds, got {self.bounds!r}")

    @property
    def steps_per_control(self) -> int:
        return whole_multiple("control_dt", self.control_dt, "sim_dt", self.sim_dt)

    @property
    def controls_per_log(self) -> int:
        return whole_multiple("log_dt", self.log_dt, "control_dt", self.control_dt)

    @property
    def delay_steps(self) -> int:
        return 0 if self.delay == 0 else whole_multiple("delay", self.delay, "sim_dt", self.sim_dt)

    @property
    def n_control(self) -> int:
        return max(1, round(self.duration / self.control_dt))

    def noise_std(self) -> np.ndarray | None:
        if self.measurement_noise is None:
            return None
        std = np.broadcast_to(np.asarray(self.measurement_noise, float), (STATE_DIM,)).copy()
        return std if np.any(std > 0) else None

    def summary_header(self, *, controller: str, estimator_dt: float | None, seed,
                       start_state: np.ndarray, noise_std: np.ndarray | None,
                       disturbance) -> dict:
        """The set-up fields of a flight's summary (docs/run-contract.md, *Simulation
        set-up*): the clocks, options and versions this configuration flies with."""
        return {
            "package_version": __version__, "git_commit": git_commit(),
            "controller": controller,
            "backend": self.backend, "sim_dt": self.sim_dt, "control_dt": self.control_dt,
            "log_dt": self.log_dt, "estimator_dt": estimator_dt,
            "delay_ms": self.delay * 1e3, "seed": seed, "start_noise_m": self.start_noise,
            "start_state": start_state.tolist(), "requested_duration_s": float(self.duration),
            "measurement_noise": None if noise_std is None else noise_std.tolist(),
            "mismatch": asdict(self.mismatch), "motor_tau_s": float(self.motor_tau),
            "disturbance": repr(disturbance),
            "contacts": self.contacts, "clearance_sampling": "log samples",
            "crash_detection": CRASH_DETECTION["mujoco" if self.backend == "mujoco"
                                               and self.contacts else "geometric"],
            "arena": self.arena.to_dict(), "physical_bounds": self.bounds.to_dict(),
        }


@dataclass(frozen=True)
class SimulationOptions:
    """The inputs of one run besides its clocks and plant options: the disturbance field
    d(t, x) (None: none), the seed of the random source (start perturbation, measurement
    noise; None: fresh entropy), whether a progress bar is shown (runs longer than 1 s),
    the MJCF file of the plant, the obstacles it is validated against (a task file's
    scene has its own) and the settings of the certificate's check
    (:class:`decm_mj.simulation.certificate.CertificateSettings`)."""

    disturbance: object = DEFAULT_DISTURBANCE
    seed: int | None = None
    progress: bool = False
    model_path: str | os.PathLike = MODEL_PATH
    obstacles: tuple = OBSTACLES
    certificate: CertificateSettings = field(default_factory=CertificateSettings)

    def __post_init__(self) -> None:
        if self.disturbance is not None and not callable(self.disturbance):
            raise TypeError(f"disturbance field must be callable d(t, x) or None, got "
                            f"{self.disturbance!r}")


def build_plant(config: SimulationConfig, options: SimulationOptions):
    """(plant, collision audit, input guard) of a run: the MJCF compiled with the
    configuration's time step, mismatch, contacts and motor lag; the MuJoCo plant
    (``mj_step``) or the ODE plant (RK4 on the same parameters), with the disturbance."""
    from decm_mj.simulation.collision import CollisionAudit
    from decm_mj.simulation.mjcf import compile_model, ctrl_guard, plant_params
    from decm_mj.simulation.mujoco_plant import MujocoPlant
    from decm_mj.simulation.ode_plant import OdePlant

    model = compile_model(options.model_path, config.sim_dt, config.mismatch, config.contacts,
                          motor_tau=config.motor_tau, obstacles=options.obstacles)
    if config.backend == "mujoco":
        plant = MujocoPlant(model, options.disturbance)
    else:
        plant = OdePlant(plant_params(model), config.sim_dt, options.disturbance,
                         motor_tau=config.motor_tau)
    return plant, CollisionAudit(model), ctrl_guard(model)
