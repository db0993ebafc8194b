"""The closed-loop simulation: ``decm_mj.simulate(...)``, the Python face of ``decm-mj run``.

Timing (docs/run-contract.md): the plant advances in physics steps of ``sim_dt``; the
controller is sampled every ``control_dt`` (a multiple of sim_dt) and its command is held
(zero-order hold) until the next sample; the estimator period ``estimator_dt`` is the
controller's business (validated here to be a multiple of control_dt); arrays are logged
every ``log_dt`` (a multiple of control_dt) plus the final sample. Summary integrals and
counts are accumulated at every control sample.

Per control sample k at t_k = t0 + k control_dt:

1. read the true state x_k; end the flight with a verdict
   (:mod:`decm_mj.simulation.verdicts`) if it diverged (non-finite, or a speed beyond the
   physical bounds), flipped (|phi| >= pi/2) or crashed (centre outside the arena; a MuJoCo
   contact in the previous control period; on the ODE backend a geometric overlap at x_k);
2. the controller sees x_k (+ optional Gaussian measurement noise) and returns a
   :class:`decm_mj.types.ControlOutput` (its ``u`` is the *commanded* input);
3. the *applied* input is the command delayed by ``delay`` seconds
   (:class:`decm_mj.simulation.delay.InputDelayBuffer`; before the first delayed command arrives the
   plant receives the nominal hover input m g / 2 per rotor), then clipped to the motors'
   ctrlrange (the last guard, counted in ``guard_clipped_samples``); with ``motor_tau > 0``
   the rotors lag it through MuJoCo's first-order filter (docs/run-contract.md), and the
   logged ``u`` and the cost J are the thrust received (``actuator_force``), ``u_cmd`` the
   command, which the controller's estimator keeps using;
4. the plant steps control_dt / sim_dt times; the disturbance d(t, x) is applied in every
   physics step (MuJoCo: by the control callback as an external wrench; ODE: inside RK4).

Backends: ``"mujoco"`` (``mj_step``, Euler), ``"ode"`` (RK4 on the analytic model), same loop.

A verdict ends the run early and keeps everything computed so far: the physical ones of
step 1, and ``controller_failed`` (the controller raised
:class:`decm_mj.types.ControllerFailure`, e.g. a metric not positive definite at the state;
5 consecutive non-converged geodesics; a non-finite command). The returned Rollout is
truncated (its last row is the final state) and its summary has ``status``, ``reason`` (one
sentence), ``end_time_s`` and, for a crash, ``crash`` = {time_s, obstacle, impact_speed_m_s}
(the speed of the centre at the sample that saw the crash). Leaving the certified set X does
not end a run (see the summary's ``certificate`` block). Other exceptions raised by user
code (controller, disturbance field) propagate unchanged (same object) to the caller; the
partial Rollout up to the last completed sample is attached to the exception as
``exc.partial_rollout`` (summary status "error").

Ctrl-C: while :func:`decm_mj.simulation.interrupt.deferred_interrupts` is active (the
``decm-mj`` commands that fly), SIGINT sets a flag that the loop checks at every control
sample: the flight ends there with status "interrupted" and everything computed. Without it a
KeyboardInterrupt propagates like a user-code exception (partial rollout attached, status
"interrupted").

Clearance: the MuJoCo collision audit (``decm_mj.simulation.collision``) at every *logged* sample
(``min_clearance_m`` is the minimum over logged samples); ``collided`` is true if any logged
clearance is negative or MuJoCo reported a contact at any control sample. The audit of the
logged states runs in one batch when the result is assembled (also for partial results),
inside the run's wall time.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np

from decm_mj.params import (
    DEFAULT_MOTOR_TAU,
    DEFAULT_TIME_STEPS,
    STATE_DIM,
    QuadrotorParams,
    whole_multiple,
)
from decm_mj.simulation.certificate import CertificateSettings
from decm_mj.simulation.closed_loop import GEODESIC_FAILURE_LIMIT, _Loop
from decm_mj.simulation.config import (
    BACKENDS,
    DEFAULT_DISTURBANCE,
    SimulationConfig,
    SimulationOptions,
    build_plant,
)
from decm_mj.simulation.mjcf import (
    MODEL_PATH,
    PlantMismatch,
)
from decm_mj.simulation.rollout import Rollout
from decm_mj.simulation.verdicts import (
    DEFAULT_ARENA,
    DEFAULT_BOUNDS,
    ERROR,
    INTERRUPTED,
    Arena,
    PhysicalBounds,
    Verdict,
)
from decm_mj.types import Reference


def simulate(controller, reference: Reference | None = None, x0: Sequence[float] | None = None,
             disturbance=DEFAULT_DISTURBANCE, duration: float | None = None,
             sim_dt: float = DEFAULT_TIME_STEPS.sim_dt,
             control_dt: float = DEFAULT_TIME_STEPS.control_dt,
             log_dt: float = DEFAULT_TIME_STEPS.log_dt,
             estimator_dt: float | None = None, delay: float = 0.0, backend: str = "mujoco",
             seed: int | None = None, rng: np.random.Generator | None = None,
             start_noise: float = 0.0, mismatch: PlantMismatch | None = None,
             measurement_noise: float | Sequence[float] | None = None, t0: float | None = None,
             progress: bool = False, contacts: bool = True, arena: Arena = DEFAULT_ARENA,
             bounds: PhysicalBounds = DEFAULT_BOUNDS, model_path: str | os.PathLike = MODEL_PATH,
             motor_tau: float = DEFAULT_MOTOR_TAU,
             certificate: CertificateSettings | None = None) -> Rollout:
    """Fly ``controller`` in closed loop and return the logged :class:`Rollout`.

    The keywords make a :class:`SimulationConfig` and :class:`SimulationOptions` (defaults
    plus the ones given), flown by :func:`run_simulation`.

    Parameters
    ----------
    controller : a :class:`decm_mj.types.Controller` (``reset(t0, x0, control_dt)``,
        ``command(t, x) -> ControlOutput``, attribute ``rate`` (1/s, nan if none), optional
        ``last_geodesic`` (S, 6) logged into ``Rollout.geodesic``, optional ``estimator_dt``
        validated like the argument).
    reference : optional; supplies the defaults of t0 (reference.t0), x0 (the reference's
        initial state) and duration (t_final - t0). The logged x_ref/u_ref are the
        controller's ``ControlOutput.x_ref``/``u_ref``.
    x0 : start state (6,) (before the start perturbation).
    disturbance : a field d(t, x) (``decm_mj.dynamics.disturbance``), default the paper's field with
        sign -1; None for no disturbance.
    duration : simulated time (s), rounded to a whole number of control periods.
    sim_dt, control_dt, log_dt, estimator_dt : s; see the module docstring.
    delay : input delay (s, a multiple of sim_dt); hover input before the first delayed
        command.
    backend : "mujoco" or "ode".
    seed, rng : the random source (an explicit Generator wins over the seed) for the start
        perturbation (p_x, p_z each uniform in [-start_noise, start_noise] m) and the
        measurement noise (Gaussian, std scalar or (6,), on the state the controller sees).
    mismatch : plant scale factors (mass, inertia, arm), applied to the MJCF before compiling
        and to the ODE model; the controller keeps its own (nominal) model.
    progress : show a tqdm progress bar (only for runs longer than 1 s).
    contacts : MuJoCo contact forces on/off (off: the first overlap is still a crash,
        found by the geometric test as on the ODE backend).
    arena, bounds : the arena box and the physical bounds of the verdicts
        (:mod:`decm_mj.simulation.verdicts`).
    motor_tau : the rotors' first-order thrust lag time constant (s; 0 = ideal thrust),
        modelled in MuJoCo (and the same filter on the ODE backend); see step 3 above.
    certificate : the settings of the summary's certificate block (floor, tolerance).

    Returns the Rollout (arrays of docs/run-contract.md, ``summary`` a JSON-able dict).
    Raises ValueError for invalid settings (naming the value) and for a start outside the
    arena; user-code exceptions propagate with ``exc.partial_rollout`` attached.
    """
    options = SimulationOptions(disturbance=disturbance, seed=seed, progress=progress,
                                model_path=model_path,
                                certificate=certificate or CertificateSettings())
    if t0 is None:
        t0 = float(reference.t0) if reference is not None else 0.0
    if duration is None:
        if reference is None:
            raise ValueError("give a duration (or a reference to take it from)")
        duration = float(reference.t_final) - t0
    if x0 is None:
        if reference is None:
            raise ValueError("give a start state x0 (or a reference to take it from)")
        x0 = np.asarray(reference.sample(np.array([t0]))[0][0], dtype=float)
    config = SimulationConfig(
        duration=duration, sim_dt=sim_dt, control_dt=control_dt, log_dt=log_dt,
        estimator_dt=estimator_dt, delay=delay, backend=backend, start_noise=start_noise,
        measurement_noise=measurement_noise,
        mismatch=mismatch or PlantMismatch(), contacts=contacts, arena=arena, bounds=bounds,
        motor_tau=motor_tau)
    return run_simulation(controller, config, options, x0=x0, t0=t0, rng=rng)


def run_simulation(controller, config: SimulationConfig,
                   options: SimulationOptions, *, x0: Sequence[float],
                   t0: float = 0.0, rng: np.random.Generator | None = None) -> Rollout:
    """Fly ``controller`` from ``x0`` at ``t0`` (s) with a validated configuration (see
    :func:`simulate`, whose keyword arguments build ``config`` and ``options``); ``rng``
    wins over ``options.seed``."""
    wall_start = time.perf_counter()
    loop, plant, header = prepare_run(controller, config, options, x0=x0, t0=t0, rng=rng)
    try:
        with plant.activate():
            loop.run(options.progress)
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):
            verdict = Verdict(INTERRUPTED, "interrupted by the user (Ctrl-C)",
                              loop.t0 + loop.simulated)
        else:
            verdict = Verdict(ERROR, f"{type(exc).__name__}: {exc}", loop.t0 + loop.simulated)
        partial = loop.result(header, wall_start, verdict)
        try:
            exc.partial_rollout = partial
        except AttributeError:  # exceptions without a __dict__
            pass
        raise
    return loop.result(header, wall_start)


def prepare_run(controller, config: SimulationConfig, options: SimulationOptions, *,
                x0: Sequence[float], t0: float = 0.0,
                rng: np.random.Generator | None = None):
    """The set-up of :func:`run_simulation` before the flight: the controller checked, the
    random source, the plant, collision audit and input guard, the perturbed start, the
    summary header and the per-sample loop (:class:`decm_mj.simulation.closed_loop._Loop`).
    Returns (loop, plant, header); the batched loop (:mod:`decm_mj.simulation.batch_loop`)
    flies the same set-up."""
    if not (callable(getattr(controller, "command", None))
            and callable(getattr(controller, "reset", None))):
        raise TypeError(f"controller {controller!r} lacks command(t, x) / reset(t0, x0, dt)")
    x0 = np.array(x0, dtype=float)
    if x0.shape != (STATE_DIM,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be a finite state of shape (6,), got {x0!r}")
    controller_estimator_dt = getattr(controller, "estimator_dt", None)
    if controller_estimator_dt is not None:
        whole_multiple("controller estimator_dt", float(controller_estimator_dt), "control_dt",
                  config.control_dt)
    rng = rng if rng is not None else np.random.default_rng(options.seed)
    plant, audit, guard = build_plant(config, options)

    x_start = x0.copy()
    if config.start_noise > 0:
        x_start[:2] += rng.uniform(-config.start_noise, config.start_noise, size=2)
    config.arena.check_start(x_start)
    noise_std = config.noise_std()

    header = config.summary_header(
        controller=getattr(controller, "name", type(controller).__name__),
        estimator_dt=(config.estimator_dt if config.estimator_dt is not None
                      else controller_estimator_dt),
        seed=options.seed, start_state=x_start, noise_std=noise_std,
        disturbance=options.disturbance)
    loop = _Loop(controller, plant, audit, guard, config, t0, x_start, rng, noise_std,
                 QuadrotorParams(), options.disturbance)
    loop.stats.certificate_settings = options.certificate
    loop.stats.estimator_dt = header["estimator_dt"]
    return loop, plant, header


__all__ = ["BACKENDS", "DEFAULT_DISTURBANCE", "GEODESIC_FAILURE_LIMIT", "SimulationConfig",
           "SimulationOptions", "prepare_run", "run_simulation", "simulate"]
