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
   (:class:`decm_mj.delay.InputDelayBuffer`; before the first delayed command arrives the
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

Clearance: the MuJoCo collision audit (``decm_mj.collision``) at every *logged* sample
(``min_clearance_m`` is the minimum over logged samples); ``collided`` is true if any logged
clearance is negative or MuJoCo reported a contact at any control sample. The audit of the
logged states runs in one batch when the result is assembled (also for partial results),
inside the run's wall time.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence

import numpy as np

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import (
    DEFAULT_MOTOR_TAU,
    DEFAULT_TIME_STEPS,
    STATE_DIM,
    QuadrotorParams,
    whole_multiple,
)
from decm_mj.simulation.certificate import CertificateSettings, static_hypotheses
from decm_mj.simulation.collision import CollisionAudit
from decm_mj.simulation.config import (
    BACKENDS,
    DEFAULT_DISTURBANCE,
    SimulationConfig,
    SimulationOptions,
    build_plant,
)
from decm_mj.simulation.delay import InputDelayBuffer
from decm_mj.simulation.interrupt import INTERRUPT_FLAG
from decm_mj.simulation.mjcf import (
    MODEL_PATH,
    PlantMismatch,
)
from decm_mj.simulation.rollout import Rollout, RolloutLog
from decm_mj.simulation.summary import MAX_ERROR_AFTER_S, SETTLED_AFTER_S, RunStatistics
from decm_mj.simulation.verdicts import (
    CONTROLLER_FAILED,
    DEFAULT_ARENA,
    DEFAULT_BOUNDS,
    ERROR,
    INTERRUPTED,
    OK,
    Arena,
    PhysicalBounds,
    Verdict,
    crash_verdict,
    state_verdict,
)
from decm_mj.types import ControllerFailure, Reference

#: Consecutive non-converged geodesics that end a run.
GEODESIC_FAILURE_LIMIT = 5
_MAX_ERROR_AFTER = MAX_ERROR_AFTER_S - 1e-12

_NAN2 = np.full(2, np.nan)
_NAN6 = np.full(STATE_DIM, np.nan)
_ZERO = {2: np.zeros(2), STATE_DIM: np.zeros(STATE_DIM)}
for _a in (_NAN2, _NAN6, *_ZERO.values()):
    _a.setflags(write=False)


def _as_vector(value, n: int, what: str) -> np.ndarray:
    """value as a float array (n,) (zeros for None); ValueError naming a wrong shape."""
    if value is None:
        return _ZERO[n]
    if type(value) is np.ndarray and value.shape == (n,) and value.dtype == np.float64:
        return value
    v = np.asarray(value, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"controller output {what} has shape {v.shape}, expected ({n},)")
    return v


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
    disturbance : a field d(t, x) (``decm_mj.disturbance``), default the paper's field with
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
                 QuadrotorParams())
    loop.stats.static = static_hypotheses(config, controller, noise_std)
    loop.stats.certificate_settings = options.certificate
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


class _Loop:
    """The per-sample loop of :func:`simulate` (state kept so partial results survive)."""

    def __init__(self, controller, plant, audit: CollisionAudit, guard: np.ndarray,
                 config: SimulationConfig, t0: float, x0: np.ndarray,
                 rng: np.random.Generator, noise_std: np.ndarray | None,
                 nominal: QuadrotorParams) -> None:
        self.controller, self.plant, self.audit, self.config = controller, plant, audit, config
        self.t0, self.x0, self.rng, self.noise_std = t0, x0, rng, noise_std
        self.guard_lo = (float(guard[0, 0]), float(guard[1, 0]))
        self.guard_hi = (float(guard[0, 1]), float(guard[1, 1]))
        n = config.n_control
        self.log = RolloutLog(n // config.controls_per_log + 3)
        rate = float(getattr(controller, "rate", math.nan))
        self.stats = RunStatistics(config.control_dt, rate, t0)
        self.hover = PlanarQuadrotor(nominal).hover_input()
        #: the verdict that ended the flight early (None while it goes on / flew the horizon)
        self.verdict: Verdict | None = None
        self.geometric_crash_test = config.backend != "mujoco" or not config.contacts
        self.simulated, self.physics_steps = 0.0, 0
        #: logged rows whose clearance is still to be audited (see :meth:`_audit_pending`)
        self.pending_audit: list[int] = []

    def _fail(self, t: float, reason: str, status: str = CONTROLLER_FAILED) -> None:
        self.verdict = Verdict(status, reason, t)

    def _sample_verdict(self, xl: list[float], t: float, obstacle: int | None,
                        contact_speed: float) -> Verdict | None:
        """The verdict at a control sample whose fast inline check failed, or whose state
        may touch an obstacle: the state's (diverged / flipped / arena), else a crash into
        ``obstacle`` (an index found by MuJoCo's contacts, the impact speed
        ``contact_speed`` that of the sample before the contact forces acted) or found by
        the geometric test (the impact speed that of this sample, the first overlapping)."""
        verdict = state_verdict(xl, t, self.config.arena, self.config.bounds)
        if verdict is not None:
            return verdict
        speed = math.hypot(xl[3], xl[4])
        if obstacle is not None:
            return crash_verdict(t, self.audit.obstacle_names[obstacle], contact_speed,
                                 "MuJoCo contact")
        if self.geometric_crash_test:
            hit = self.audit.overlapping_obstacle(xl[0], xl[1], xl[2])
            if hit is not None:
                return crash_verdict(t, self.audit.obstacle_names[hit], speed,
                                     "geometric overlap")
        return None

    def run(self, progress: bool) -> None:
        """Fly the run (module docstring, steps 1-4 per control sample).

        Hot loop: per-sample counters and sums live in locals and are written back to
        ``self.stats`` (and ``physics_steps``, ``simulated``) in ``finally``, so partial
        results after a failure or an exception are complete.
        """
        cfg, plant, controller, stats, log = (self.config, self.plant, self.controller,
                                              self.stats, self.log)
        K, S, L = cfg.n_control, cfg.steps_per_control, cfg.controls_per_log
        dt_c = cfg.control_dt
        delay_steps = cfg.delay_steps
        buffer = InputDelayBuffer(delay_steps, tuple(self.hover)) if delay_steps else None
        lo1, lo2 = self.guard_lo
        hi1, hi2 = self.guard_hi
        arena, bounds = cfg.arena, cfg.bounds
        a_x0, a_x1, a_z0, a_z1 = arena.x_min, arena.x_max, arena.z_min, arena.z_max
        flip, w_max = bounds.flip_angle, bounds.max_roll_rate
        v2_max = bounds.max_speed ** 2
        # the ODE backend (or MuJoCo without contacts) tests for an overlap at every control
        # sample; the prefilter circles of the audit skip the MuJoCo call far from obstacles
        circles = self.audit.prefilter_circles if self.geometric_crash_test else ()
        contact_obstacle = self.audit.contact_obstacle
        plant_data = getattr(plant, "data", None)
        hit = None  # obstacle index of a MuJoCo contact seen in the latest control period
        hit_speed = math.nan  # the speed at the sample before that contact (m/s)
        states, sat_flags = stats.states, stats.saturated_flags
        monitors = stats.monitors.append  # H5: certificate (rre, geodesic, ||d_est - d||, eeb)
        noise, rng, t0 = self.noise_std, self.rng, self.t0
        lagged = bool(getattr(plant, "lagged", False))
        if lagged:  # the motors' thrust state starts at the initial (hover) thrust
            plant.reset(t0, self.x0, tuple(self.hover))
            read_force = plant.read_force
        else:
            plant.reset(t0, self.x0)
        dt_s = cfg.sim_dt
        controller.reset(t0, self.x0.copy(), dt_c)
        # a controller whose ``estimator`` is None estimates nothing: its d_est / eeb (the
        # learned value, the bound of its law) are not an estimate and its error bound
        estimates = getattr(controller, "estimator", True) is not None
        bar = _progress_bar(progress, cfg.n_control * dt_c)
        bar_every = max(1, K // 200)
        perf = time.perf_counter
        read_list, set_input, step = plant.read_list, plant.set_input, plant.step
        in_contact, last_d = plant.in_contact, plant.last_disturbance
        command = controller.command
        pending_audit = self.pending_audit.append
        array, nan, isfinite, hypot = np.array, math.nan, math.isfinite, math.hypot
        max_error_after = _MAX_ERROR_AFTER
        settled_after, settled = SETTLED_AFTER_S - 1e-12, stats.max_settled_error
        log_next = 0  # the next sample index logged on schedule (k % L == 0)
        u_ref = u_cmd = _NAN2
        x_ref = _NAN6
        applied = (nan, nan)
        out = None
        consecutive_geodesic_failures = 0
        step_index = 0
        ok = True  # self.status == "ok"
        # per-sample accumulators (lists are cheaper than numpy element writes)
        energies, t_rels, ratio_ok, command_us = (stats.energy, stats.t_rel,
                                                  stats.valid_for_ratio, stats.command_us)
        cost_input, max_error, final_error = (stats.cost_input, stats.max_position_error,
                                              stats.final_position_error)
        contacts = clipped = saturations = rre_violations = eeb_violations = 0
        geodesic_failures = 0
        has_eeb = False
        simulated = self.simulated
        interrupt = INTERRUPT_FLAG
        try:
            for k in range(K + 1):
                t = t0 + k * dt_c
                if interrupt[0]:  # Ctrl-C (decm_mj.simulation.interrupt): stop here
                    self.verdict = Verdict(INTERRUPTED, "interrupted by the user (Ctrl-C)", t)
                    break
                xl = read_list()
                px, pz, phi, vx, vz, w = xl
                near = False
                for ox, oz, reach, _ in circles:
                    if hypot(px - ox, pz - oz) <= reach:
                        near = True
                if not (a_x0 <= px <= a_x1 and a_z0 <= pz <= a_z1 and -flip < phi < flip
                        and -w_max <= w <= w_max and vx * vx + vz * vz <= v2_max) \
                        or near or hit is not None:  # the first test also catches nan
                    self.verdict = self._sample_verdict(xl, t, hit, hit_speed)
                if self.verdict is not None:
                    # log the final state with the last references
                    x = array(xl)
                    if out is not None:
                        x_ref = _as_vector(out.x_ref, STATE_DIM, "x_ref")
                        u_ref = _as_vector(out.u_ref, 2, "u_ref")
                    log.row(t, x, x_ref, applied, u_cmd, u_ref, nan, _NAN2, _NAN2, _NAN2,
                            nan, self._clearance(x), False, True, None)
                    break
                # the controller gets its own copy of the state (it may keep or change it)
                x_meas = array(xl) if noise is None else (
                    array(xl) + noise * rng.standard_normal(STATE_DIM))
                tic = perf()
                try:
                    out = command(t, x_meas)
                except ControllerFailure as exc:
                    self._fail(t, f"the controller failed: {exc}")
                    command_us.append((perf() - tic) * 1e6)
                    log.row(t, array(xl), x_ref, applied, u_cmd, u_ref, nan, _NAN2, _NAN2,
                            _NAN2, nan, self._clearance(array(xl)), False, False, None)
                    break
                command_us.append((perf() - tic) * 1e6)
                u_cmd = _as_vector(out.u, 2, "u")
                u1, u2 = u_cmd.tolist()
                if not (isfinite(u1) and isfinite(u2)):
                    self._fail(t, f"the controller returned a non-finite input {[u1, u2]}")
                    ok = False
                if k < K and ok:
                    if buffer is not None:
                        buffer.push(step_index, u1, u2)
                        a1, a2 = buffer.advance(step_index)
                    else:
                        a1, a2 = u1, u2
                    c1 = lo1 if a1 < lo1 else (hi1 if a1 > hi1 else a1)
                    c2 = lo2 if a2 < lo2 else (hi2 if a2 > hi2 else a2)
                    applied = (c1, c2)
                    set_input(c1, c2)
                    step()
                    d1, d2 = last_d[0], last_d[1]
                    if in_contact():
                        contacts += 1
                        hit = contact_obstacle(plant_data)
                        hit_speed = hypot(vx, vz)
                    if c1 != a1 or c2 != a2:
                        clipped += 1
                    if lagged:  # the thrust received, every physics step
                        f1, f2 = read_force()
                        applied = (f1, f2)
                        cost_input += (f1 * f1 + f2 * f2) * dt_s
                        for j in range(1, S):
                            if buffer is not None:
                                b1, b2 = buffer.advance(step_index + j)
                                set_input(lo1 if b1 < lo1 else (hi1 if b1 > hi1 else b1),
                                          lo2 if b2 < lo2 else (hi2 if b2 > hi2 else b2))
                            step()
                            f1, f2 = read_force()
                            cost_input += (f1 * f1 + f2 * f2) * dt_s
                            if hit is None and in_contact():
                                hit = contact_obstacle(plant_data)
                                hit_speed = hypot(vx, vz)
                    elif buffer is None:
                        cost_input += (c1 * c1 + c2 * c2) * dt_c
                        for _ in range(S - 1):
                            step()
                            if hit is None and in_contact():
                                hit = contact_obstacle(plant_data)
                                hit_speed = hypot(vx, vz)
                    else:
                        cost_input += (c1 * c1 + c2 * c2) * dt_c
                        for j in range(1, S):
                            b1, b2 = buffer.advance(step_index + j)
                            set_input(lo1 if b1 < lo1 else (hi1 if b1 > hi1 else b1),
                                      lo2 if b2 < lo2 else (hi2 if b2 > hi2 else b2))
                            step()
                            if hit is None and in_contact():
                                hit = contact_obstacle(plant_data)
                                hit_speed = hypot(vx, vz)
                    step_index += S  # simulated = (k + 1) dt_c, set from it in finally
                else:
                    d1, d2 = plant.disturbance_at(t, array(xl)).tolist()
                # monitors at the control rate
                xr = out.x_ref
                energy = out.energy
                saturated = out.saturated
                converged = out.geodesic_converged
                energies.append(energy)
                sat_flags.append(saturated)
                states.extend(xl)  # with the other per-sample lists (a step may raise)
                t_rel = t - t0
                t_rels.append(t_rel)
                ratio_ok.append(converged and not saturated)
                final_error = hypot(px - xr[0], pz - xr[1])
                if t_rel >= max_error_after and final_error > max_error:
                    max_error = final_error
                settled = max(settled, final_error) if t_rel >= settled_after else settled
                if saturated:
                    saturations += 1
                if not out.rre_satisfied:
                    rre_violations += 1
                d_est_raw, eeb = out.d_est, out.eeb
                err = nan if d_est_raw is None else hypot(d_est_raw[0] - d1, d_est_raw[1] - d2)
                monitors((out.rre_satisfied, converged, err, eeb))  # H5: certificate
                if estimates and d_est_raw is not None and eeb == eeb:
                    has_eeb = True
                    if err > eeb:
                        if not eeb_violations:
                            stats.first_eeb_violation_t = t_rel
                        eeb_violations += 1
                if converged:
                    consecutive_geodesic_failures = 0
                else:
                    geodesic_failures += 1
                    consecutive_geodesic_failures += 1
                    if consecutive_geodesic_failures >= GEODESIC_FAILURE_LIMIT and ok:
                        self._fail(t, f"geodesic failed on {GEODESIC_FAILURE_LIMIT} "
                                   "consecutive control samples")
                        ok = False
                if k == log_next or k == K or not ok:
                    if k == log_next:
                        log_next += L
                    x_ref = _as_vector(xr, STATE_DIM, "x_ref")
                    u_ref = _as_vector(out.u_ref, 2, "u_ref")
                    log.row(t, xl, x_ref, applied, u_cmd, u_ref, float(energy), (d1, d2),
                            _as_vector(out.d_learned, 2, "d_learned"),
                            _as_vector(d_est_raw, 2, "d_est"), float(eeb), nan,
                            bool(saturated), bool(converged),
                            getattr(controller, "last_geodesic", None), out.rre_satisfied)
                    # the clearance of this row: audited in one batch by result() (the state
                    # passed the verdict checks, so it is finite)
                    if isfinite(px) and isfinite(pz):
                        pending_audit(log.n - 1)
                if not ok:
                    break
                if bar is not None and k % bar_every == 0:
                    bar.n = round((step_index // S) * dt_c, 3)
                    bar.refresh()
        finally:
            if step_index:
                simulated = (step_index // S) * dt_c
            stats.cost_input = cost_input
            stats.final_position_error = final_error
            stats.max_position_error, stats.max_settled_error = max_error, settled
            stats.contact_samples += contacts
            stats.guard_clipped_samples += clipped
            stats.saturated_samples += saturations
            stats.rre_violations += rre_violations
            stats.eeb_violations += eeb_violations
            stats.geodesic_failures += geodesic_failures
            stats.has_eeb = stats.has_eeb or has_eeb
            self.physics_steps = step_index
            self.simulated = simulated
            if bar is not None:
                bar.n = round(simulated, 3)
                bar.close()

    def _clearance(self, x: np.ndarray) -> float:
        if not np.all(np.isfinite(x[:3])):
            return math.nan
        return self.audit.clearance(x)

    def _audit_pending(self) -> None:
        """Audit the clearance of the logged rows the loop left pending, from their logged
        states (the same poses, so the same values as auditing in the loop; in one batch the
        audit's code and data stay in cache). Part of the run's wall time."""
        pending, self.pending_audit = self.pending_audit, []
        x, gap, clearance = self.log.rollout.x, self.log.rollout.clearance, self.audit.clearance
        for i in pending:
            gap[i] = clearance(x[i])

    def result(self, header: dict, wall_start: float, verdict: Verdict | None = None
               ) -> Rollout:
        """The Rollout with its summary; ``verdict`` (an exception's) overrides the loop's."""
        self._audit_pending()
        wall = time.perf_counter() - wall_start
        clearance = self.log.rollout.clearance[: self.log.n]
        finite = clearance[np.isfinite(clearance)]
        min_clearance = float(finite.min()) if finite.size else None
        verdict = verdict or self.verdict
        end_time = self.t0 + self.simulated
        if verdict is None:
            status, crash = OK, None
            reason = f"flew the full horizon of {self.simulated:.4g} s"
        else:
            status, reason, crash = verdict.status, verdict.reason, verdict.crash
            end_time = verdict.time_s
        hit_obstacle = crash is not None and crash["obstacle"] in self.audit.obstacle_names
        summary = dict(header)
        summary.update(self.stats.fields(self.simulated))
        summary.update({
            "duration_s": float(self.simulated),
            "physics_steps": int(self.physics_steps),
            "min_clearance_m": min_clearance,
            "collided": bool((min_clearance is not None and min_clearance < 0)
                             or self.stats.contact_samples > 0 or hit_obstacle),
            "contact_samples": int(self.stats.contact_samples),
            "wall_time_s": wall,
            "realtime_factor": self.simulated / wall if wall > 0 else None,
            "status": status,
            "reason": reason,
            "end_time_s": float(end_time),
            "crash": crash,
        })
        if hasattr(self.plant, "callback"):
            summary["callback_calls"] = int(self.plant.callback.calls)
        return self.log.result(summary)


def _progress_bar(enabled: bool, total_s: float):
    if not enabled or total_s <= 1.0:
        return None
    from decm_mj.simulation.progress import simulation_bar  # plain lines off a terminal
    return simulation_bar(round(total_s, 3))


__all__ = ["BACKENDS", "DEFAULT_DISTURBANCE", "GEODESIC_FAILURE_LIMIT", "SimulationConfig",
           "SimulationOptions", "run_simulation", "simulate"]
