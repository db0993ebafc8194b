"""The per-control-sample loop behind :func:`decm_mj.simulation.loop.simulate`.

:class:`_Loop` runs steps 1-4 of :mod:`decm_mj.simulation.loop` at every control sample and
keeps its state on the instance, so that a partial result survives a verdict, a user-code
exception or Ctrl-C. :class:`Actuator` holds one control period's command over the physics
steps of the period: one routine for the plain path (the clipped command held), the input
delay (the buffer hands out the input due at each physics step) and the motor lag (the
thrust received read after every physics step).

Hot path: the loop keeps what it reads at every sample in locals; it appends every sample's
monitors to the lists of :class:`decm_mj.simulation.summary.RunStatistics`, which counts
them at the end.
"""

from __future__ import annotations

import math
import time

import numpy as np

from decm_mj.dynamics.body_forces import unmatched_acting
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_DIM, QuadrotorParams
from decm_mj.simulation.certificate import ended_early, static_hypotheses
from decm_mj.simulation.collision import CollisionAudit
from decm_mj.simulation.config import SimulationConfig
from decm_mj.simulation.delay import InputDelayBuffer
from decm_mj.simulation.interrupt import INTERRUPT_FLAG
from decm_mj.simulation.rollout import Rollout, RolloutLog
from decm_mj.simulation.summary import MAX_ERROR_AFTER_S, SETTLED_AFTER_S, RunStatistics
from decm_mj.simulation.verdicts import (
    CONTROLLER_FAILED,
    INTERRUPTED,
    OK,
    Verdict,
    crash_verdict,
    state_verdict,
)
from decm_mj.types import ControllerFailure, ControlOutput

#: Consecutive non-converged geodesics that end a run.
GEODESIC_FAILURE_LIMIT = 5
_MAX_ERROR_AFTER = MAX_ERROR_AFTER_S - 1e-12
_SETTLED_AFTER = SETTLED_AFTER_S - 1e-12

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


class Actuator:
    """Applies the command of one control sample to the plant over the control period's
    ``steps_per_control`` physics steps (step 3 of :mod:`decm_mj.simulation.loop`).

    The command goes through the input-delay buffer (if ``config.delay_steps`` > 0; the
    hover input ``hover`` before the first delayed command arrives), then is clipped to the
    motors' ctrlrange ``guard_lo``/``guard_hi`` (N per rotor). Accumulated:
    ``cost_input`` (the integral of |u|^2 of the applied input, N^2 s: the clipped input
    over the whole period, or with a motor lag the thrust received, per physics step),
    ``contacts`` (periods whose first physics step found a contact), ``clipped`` (periods
    whose first applied input was clipped), ``step_index`` (physics steps done).
    """

    __slots__ = ("_contact_obstacle", "_data", "_fast", "_in_contact", "_last_d", "_read_force",
                 "_set_input", "_step", "buffer", "clipped", "contacts", "cost_input",
                 "dt_c", "dt_s", "guard", "lagged", "step_index", "steps")

    def __init__(self, plant, config: SimulationConfig, guard_lo: tuple[float, float],
                 guard_hi: tuple[float, float], hover, contact_obstacle) -> None:
        self._set_input, self._step, self._in_contact = (plant.set_input, plant.step,
                                                         plant.in_contact)
        self._last_d = plant.last_disturbance  # a list the plant updates in place
        self.lagged = bool(getattr(plant, "lagged", False))
        self._read_force = plant.read_force if self.lagged else None
        self._contact_obstacle, self._data = contact_obstacle, getattr(plant, "data", None)
        delay_steps = config.delay_steps
        self.buffer = InputDelayBuffer(delay_steps, tuple(hover)) if delay_steps else None
        self.guard = (*guard_lo, *guard_hi)
        self.steps, self.dt_c, self.dt_s = (config.steps_per_control, config.control_dt,
                                            config.sim_dt)
        self.cost_input = 0.0
        self.contacts = self.clipped = self.step_index = 0
        # what hold() reads at every call, in one tuple (one attribute load)
        self._fast = (*self.guard, self.buffer, self.steps, self._set_input, self._step,
                      self._in_contact, self._last_d, self._read_force, self.dt_c)

    def hold(self, u1: float, u2: float
             ) -> tuple[tuple[float, float], float, float, int | None, bool]:
        """Apply the command (u1, u2) N issued now over one control period.

        Returns (the input applied in the period's first physics step: the clipped command,
        or with a motor lag the thrust received; d1, d2: the disturbance applied in that
        step, N per rotor; the obstacle index of the period's first MuJoCo contact or None;
        whether the guard clipped the input of that step).
        """
        (lo1, lo2, hi1, hi2, buffer, steps, set_input, step, in_contact, last_d, read_force,
         dt_c) = self._fast
        n = self.step_index
        if buffer is None:
            a1, a2 = u1, u2
        else:
            buffer.push(n, u1, u2)
            a1, a2 = buffer.advance(n)
        c1 = lo1 if a1 < lo1 else (hi1 if a1 > hi1 else a1)
        c2 = lo2 if a2 < lo2 else (hi2 if a2 > hi2 else a2)
        set_input(c1, c2)
        step()
        d1, d2 = last_d[0], last_d[1]
        hit = None
        if in_contact():
            self.contacts += 1
            hit = self._contact_obstacle(self._data)
        clipped = c1 != a1 or c2 != a2
        if clipped:
            self.clipped += 1
        if read_force is None:
            applied = (c1, c2)
            self.cost_input += (c1 * c1 + c2 * c2) * dt_c
        else:  # the thrust received, every physics step
            f1, f2 = applied = read_force()
            self.cost_input += (f1 * f1 + f2 * f2) * self.dt_s
        if steps > 1:  # the sub-steps: one routine for the plain, delay and motor-lag paths
            for j in range(n + 1, n + steps):
                if buffer is not None:
                    b1, b2 = buffer.advance(j)
                    set_input(lo1 if b1 < lo1 else (hi1 if b1 > hi1 else b1),
                              lo2 if b2 < lo2 else (hi2 if b2 > hi2 else b2))
                step()
                if read_force is not None:
                    f1, f2 = read_force()
                    self.cost_input += (f1 * f1 + f2 * f2) * self.dt_s
                if hit is None and in_contact():
                    hit = self._contact_obstacle(self._data)
        self.step_index = n + steps
        return applied, d1, d2, hit, clipped


class _Loop:
    """The per-sample loop of :func:`decm_mj.simulation.loop.simulate` (state kept so partial
    results survive)."""

    def __init__(self, controller, plant, audit: CollisionAudit, guard: np.ndarray,
                 config: SimulationConfig, t0: float, x0: np.ndarray,
                 rng: np.random.Generator, noise_std: np.ndarray | None,
                 nominal: QuadrotorParams, disturbance=None) -> None:
        self.controller, self.plant, self.audit, self.config = controller, plant, audit, config
        self.disturbance = disturbance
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
        self.simulated = 0.0
        self.physics_steps = 0
        #: logged rows whose clearance is still to be audited (see :meth:`_audit_pending`)
        self.pending_audit: list[int] = []
        arena, bounds = config.arena, config.bounds
        #: the inline state check of every sample: arena box, flip angle, roll rate, speed^2
        self._limits = (arena.x_min, arena.x_max, arena.z_min, arena.z_max,
                        bounds.flip_angle, bounds.max_roll_rate, bounds.max_speed ** 2)
        # the ODE backend (or MuJoCo without contacts) tests for an overlap at every control
        # sample; the prefilter circles of the audit skip the MuJoCo call far from obstacles
        self._circles = audit.prefilter_circles if self.geometric_crash_test else ()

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
        """Fly the run (:mod:`decm_mj.simulation.loop`, steps 1-4 per control sample).

        The physics steps and their sums are the :class:`Actuator`'s; ``physics_steps``,
        ``simulated`` and the statistics are written back in ``finally``, so partial results
        after a failure or an exception are complete.
        """
        cfg, plant = self.config, self.plant
        if getattr(plant, "lagged", False):  # the motors' thrust starts at the hover thrust
            plant.reset(self.t0, self.x0, tuple(self.hover))
        else:
            plant.reset(self.t0, self.x0)
        self.start_controller()
        actuator = Actuator(plant, cfg, self.guard_lo, self.guard_hi, self.hover,
                            self.audit.contact_obstacle)
        bar = _progress_bar(progress, cfg.n_control * cfg.control_dt)
        self._every = max(1, cfg.n_control // 200)  # control samples between bar updates
        try:
            self._fly(actuator, bar)
        finally:
            self.record_actuation(actuator.step_index, actuator.cost_input, actuator.contacts,
                                  actuator.clipped)
            if bar is not None:
                bar.n = round(self.simulated, 3)
                bar.close()

    def start_controller(self) -> None:
        """Reset the controller at (t0, x0) and record what it models (the certificate's
        static hypotheses, the predictor's delay, whether it estimates): the start of
        :meth:`run` after the plant's reset (also used by the batched loop,
        :mod:`decm_mj.simulation.batch_loop`)."""
        cfg, controller = self.config, self.controller
        controller.reset(self.t0, self.x0.copy(), cfg.control_dt)
        # what the controller models (delay, motor lag) is set at its reset
        self.stats.static = static_hypotheses(cfg, controller, self.noise_std, self.disturbance)
        self.stats.delay_samples = int(getattr(controller, "law_delay_samples", 0) or 0)
        # a controller whose ``estimator`` is None (after its reset) estimates nothing: its
        # d_est / eeb (the learned value, the bound of its law) are not an estimate and its
        # error bound
        self.stats.estimates = getattr(controller, "estimator", True) is not None

    def record_actuation(self, step_index: int, cost_input: float, contacts: int,
                         clipped: int) -> None:
        """The actuation's totals into the loop and its statistics once the flight ends:
        physics steps done, the input cost (N^2 s), the periods with a contact and with a
        clipped input (the end of :meth:`run`; also used by the batched loop)."""
        stats, cfg = self.stats, self.config
        if step_index:
            self.simulated = (step_index // cfg.steps_per_control) * cfg.control_dt
        stats.cost_input += cost_input
        stats.contact_samples += contacts
        stats.guard_clipped_samples += clipped
        self.physics_steps = step_index

    def _fly(self, actuator: Actuator, bar) -> None:
        """The control samples k = 0..K of :meth:`run` (the final one only logs)."""
        cfg, plant, controller, stats = self.config, self.plant, self.controller, self.stats
        K, S, L, dt_c, t0 = (cfg.n_control, cfg.steps_per_control, cfg.controls_per_log,
                             cfg.control_dt, self.t0)
        a_x0, a_x1, a_z0, a_z1, flip, w_max, v2_max = self._limits
        circles = self._circles
        hold, read_list, command, noise, rng = (actuator.hold, plant.read_list,
                                                controller.command, self.noise_std, self.rng)
        perf, array, nan, isfinite, hypot = (time.perf_counter, np.array, math.nan,
                                             math.isfinite, math.hypot)
        max_error_after, settled_after, bar_every = _MAX_ERROR_AFTER, _SETTLED_AFTER, self._every
        max_error, settled = stats.max_position_error, stats.max_settled_error
        (energies, t_rels, command_us, states, sat_flags, rre_flags, geo_flags, eebs,
         guard_flags, disturbances) = stats.sample_lists()
        clipped = False
        u_ref, u_cmd, x_ref, applied = _NAN2, _NAN2, _NAN6, (nan, nan)
        out, hit, hit_speed = None, None, nan  # contact obstacle index, speed before it (m/s)
        # log_next: the next sample index logged on schedule (k % L == 0)
        log_next, consecutive_geodesic_failures, ok, interrupt = 0, 0, True, INTERRUPT_FLAG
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
                self._log_final(t, xl, out, applied, u_cmd, x_ref, u_ref)
                break
            # the controller gets its own copy of the state (it may keep or change it)
            x_meas = array(xl) if noise is None else (
                array(xl) + noise * rng.standard_normal(STATE_DIM))
            tic = perf()
            try:
                out = command(t, x_meas)
            except ControllerFailure as exc:
                command_us.append((perf() - tic) * 1e6)
                self._fail(t, f"the controller failed: {exc}")
                self._log_final(t, xl, None, applied, u_cmd, x_ref, u_ref, converged=False)
                break
            command_us.append((perf() - tic) * 1e6)
            u_cmd = _as_vector(out.u, 2, "u")
            u1, u2 = u_cmd.tolist()
            if not (isfinite(u1) and isfinite(u2)):
                self._fail(t, f"the controller returned a non-finite input {[u1, u2]}")
                ok = False
            if k < K and ok:
                applied, d1, d2, hit, clipped = hold(u1, u2)
                if hit is not None:
                    hit_speed = hypot(vx, vz)
            else:
                d1, d2 = plant.disturbance_at(t, array(xl)).tolist()
                clipped = False
            # monitors at the control rate (RunStatistics.per_sample)
            xr, energy, saturated, converged, rre = (out.x_ref, out.energy, out.saturated,
                                                     out.geodesic_converged, out.rre_satisfied)
            energies.append(energy)
            sat_flags.append(saturated)
            guard_flags.append(clipped)
            rre_flags.append(rre)
            geo_flags.append(converged)
            states.extend(xl)  # with the other per-sample lists (a step may raise)
            t_rel = t - t0
            t_rels.append(t_rel)
            stats.final_position_error = final_error = hypot(px - xr[0], pz - xr[1])
            if t_rel >= max_error_after and final_error > max_error:
                stats.max_position_error = max_error = final_error
            if t_rel >= settled_after and final_error > settled:
                stats.max_settled_error = settled = final_error
            d_est = out.d_est  # d_check and d_true (H_EEB, the EEB count)
            eebs.append(out.eeb)
            disturbances.extend((nan, nan, d1, d2) if d_est is None
                                else (d_est[0], d_est[1], d1, d2))
            if converged:
                consecutive_geodesic_failures = 0
            else:
                consecutive_geodesic_failures += 1
                if consecutive_geodesic_failures >= GEODESIC_FAILURE_LIMIT and ok:
                    self._fail(t, f"geodesic failed on {GEODESIC_FAILURE_LIMIT} "
                               "consecutive control samples")
                    ok = False
            if k == log_next or k == K or not ok:
                if k == log_next:
                    log_next += L
                x_ref, u_ref = self._log_sample(t, xl, out, applied, u_cmd, (d1, d2))
            if not ok:
                break
            if bar is not None and k % bar_every == 0:
                bar.n = round((actuator.step_index // S) * dt_c, 3)
                bar.refresh()

    def _log_final(self, t: float, xl: list[float], out: ControlOutput | None, applied,
                   u_cmd: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
                   converged: bool = True) -> None:
        """Log the state that ended the flight (no controller output at it: not saturated;
        ``converged`` for the geodesic and RRE flags), with the references of ``out`` (the
        latest output) or, without one, the last logged references."""
        x = np.array(xl)
        if out is not None:
            x_ref = _as_vector(out.x_ref, STATE_DIM, "x_ref")
            u_ref = _as_vector(out.u_ref, 2, "u_ref")
        self.log.row(t, x, x_ref, applied, u_cmd, u_ref, math.nan, _NAN2, _NAN2, _NAN2,
                     math.nan, self._clearance(x), False, converged, None, converged)

    def _log_sample(self, t: float, xl: list[float], out: ControlOutput, applied,
                    u_cmd: np.ndarray, d_true: tuple[float, float]
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Log one control sample; returns its (x_ref, u_ref). The row's clearance is
        audited in one batch by :meth:`result` (the state passed the verdict checks, so it
        is finite)."""
        x_ref = _as_vector(out.x_ref, STATE_DIM, "x_ref")
        u_ref = _as_vector(out.u_ref, 2, "u_ref")
        log = self.log
        log.row(t, xl, x_ref, applied, u_cmd, u_ref, float(out.energy), d_true,
                _as_vector(out.d_learned, 2, "d_learned"), _as_vector(out.d_est, 2, "d_est"),
                float(out.eeb), math.nan, bool(out.saturated), bool(out.geodesic_converged),
                getattr(self.controller, "last_geodesic", None), bool(out.rre_satisfied))
        if math.isfinite(xl[0]) and math.isfinite(xl[1]):
            self.pending_audit.append(log.n - 1)
        return x_ref, u_ref

    def _clearance(self, x: np.ndarray) -> float:
        if not np.all(np.isfinite(x[:3])):
            return math.nan
        return self.audit.clearance(x)

    def _audit_pending(self) -> None:
        """Audit the clearance of the logged rows the loop left pending, from their logged
        states (the same poses, so the same values as auditing in the loop; in one batch the
        audit's code and data stay in cache). Part of the run's wall time."""
        pending, self.pending_audit = self.pending_audit, []
        if pending:
            rows = self.log.rollout
            rows.clearance[pending] = self.audit.clearances(rows.x[pending, :3])

    def _certificate_samples(self) -> None:
        """The controller's per-sample certificate inputs (its optional
        ``certificate_samples(per_sample, t0, control_dt)``: the reference's defect, the
        end-of-hold check, a predictor's true energy, a supervisor's ``not_checked``;
        docs/plugins.md) and the disturbance field's ``unmatched_acting`` (where it can say
        when its body force acts) into the statistics,
        and the logged rows' ``guard_clipped`` and ``reference_defect``. An exception there
        is reported in the certificate block (``samples_error``), never lost with the
        flight."""
        stats, hook = self.stats, getattr(self.controller, "certificate_samples", None)
        per_sample = stats.per_sample()
        n = len(per_sample["t_rel"])
        # where the field's unmatched force acts, per control period (H_matched)
        start = self.t0 + np.asarray(per_sample["t_rel"], dtype=float)
        try:
            acting = unmatched_acting(self.disturbance, start, start + self.config.control_dt)
        except Exception as exc:  # a plugin field's bad answer: reported in the block
            acting, stats.samples_error = None, f"{type(exc).__name__}: {exc}"
        if acting is not None:
            stats.extra_samples = {"unmatched_acting": acting}
        if callable(hook) and n:
            try:
                stats.extra_samples = {**stats.extra_samples,
                                       **hook(per_sample, self.t0, self.config.control_dt)}
            except Exception as exc:  # reported in the block; the flight is kept
                stats.samples_error = f"{type(exc).__name__}: {exc}"
        log = self.log
        rows = log.rollout
        k = np.rint((rows.t[: log.n] - self.t0) / self.config.control_dt).astype(int)
        inside = (k >= 0) & (k < n)
        rows.guard_clipped[: log.n][inside] = per_sample["guard_clipped"][k[inside]]
        defect = stats.extra_samples.get("reference_defect")
        if defect is not None:
            rows.reference_defect[: log.n][inside] = np.asarray(defect, float)[k[inside]]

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
        self._certificate_samples()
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
        ended_early(summary["certificate"], status, float(end_time))
        if hasattr(self.plant, "callback"):
            summary["callback_calls"] = int(self.plant.callback.calls)
        extra = getattr(self.controller, "run_summary", None)  # e.g. a supervisor's block
        if callable(extra):
            summary.update(extra())
        rollout = self.log.result(summary)
        rollout.certificate_trace = self.stats.certificate_trace  # at every control sample
        return rollout


def _progress_bar(enabled: bool, total_s: float):
    if not enabled or total_s <= 1.0:
        return None
    from decm_mj.simulation.progress import simulation_bar  # plain lines off a terminal
    return simulation_bar(round(total_s, 3))


__all__ = ["GEODESIC_FAILURE_LIMIT", "Actuator"]
