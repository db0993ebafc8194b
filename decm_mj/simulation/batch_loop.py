"""The batched closed loop: many flights of one scene stepped together on MuJoCo's batch API.

:func:`fly_simulations` flies N :class:`BatchItem` (a controller, its SimulationConfig and
SimulationOptions, the start x0 at t0: what :func:`decm_mj.simulation.loop.run_simulation`
takes) as one ``mujoco.batch.Batch`` (one simulation per flight, persistent: each keeps its
own MjData, so a flight's contact list can be read) and returns, per flight, the Rollout
``run_simulation`` returns and the user-code exception that ended it, if any.

Per physics step one compiled call (:func:`decm_mj.simulation.batch_kernels.advance`)
serves every active flight: at a control sample the state read, the verdict test, the
measurement noise, the controller's compiled step on the flight's own buffers, the delay
buffer, the motor guard and the disturbance wrench; then one ``Batch.step`` over the
flights that step. MuJoCo's physics callback is not used (the batch refuses Python
callbacks): the input and the wrench are written into each simulation's state row before
the step, from the state the callback would see (for the Euler integrator the same values:
the callback runs at the start of the step, before anything changes). The set-up of every
flight (plant, audit, start, header, the controller's reset) is that of ``run_simulation``
(:func:`~decm_mj.simulation.loop.prepare_run`), and the result is assembled by the same
:meth:`decm_mj.simulation.closed_loop._Loop.result` from the same per-sample values, so a
batched flight's rollout and summary are those of the unbatched loop. Exceptions:

* timing fields (``wall_time_s``: the flight's share of the batch's wall time by physics
  steps, ``realtime_factor``, ``controller_median_us`` / ``controller_p99_us``: the
  compiled control step's own time, no Python call around it);
* a gust field's force (its modes summed in index order, not by BLAS:
  :mod:`decm_mj.simulation.batch_fields`).

What the batch accepts (:func:`batch_obstacle`): the MuJoCo backend with contacts, a
contraction controller other than Ad-CCM (its adaptive term is Python), a learned model
with a compiled kernel or none, a shipped disturbance field; every flight of one call must
share the model layout (scene, motor lag or not) and the clocks. Mismatched plants run on
their own compiled models (``Batch.set_models``). No progress bar.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from decm_mj.controllers.certificate_inputs import SharedDefects
from decm_mj.controllers.contraction import _CHUNK
from decm_mj.controllers.step_kernel import add_curve_line
from decm_mj.simulation import batch_kernels as bk
from decm_mj.simulation import batch_layout as lo
from decm_mj.simulation.batch_arrays import (
    BatchItem,
    NotBatchable,
    _Flights,
    batch_obstacle,
    layout_key,
    simulation_obstacle,
)
from decm_mj.simulation.closed_loop import _MAX_ERROR_AFTER, _SETTLED_AFTER
from decm_mj.simulation.interrupt import INTERRUPT_FLAG
from decm_mj.simulation.rollout import Rollout
from decm_mj.simulation.verdicts import ERROR, INTERRUPTED, Verdict
from decm_mj.types import ControllerFailure

_NAN2 = (math.nan, math.nan)


@dataclass
class BatchOutcome:
    """A flown flight: its rollout (with summary) and the user-code exception that ended it
    (None for a flight that ended on a verdict or flew its horizon)."""

    rollout: Rollout
    error: BaseException | None = None


def fly_simulations(items: Sequence[BatchItem], *, threads: int = 1,
                    persistent: bool = True) -> list[BatchOutcome]:
    """Fly the flights of ``items`` as one batch (see the module docstring); ``threads``:
    numba threads for the compiled control steps (the MuJoCo batch steps on this thread).
    Returns one BatchOutcome per item, in order. NotBatchable for a flight the batch does
    not fly (:func:`batch_obstacle`), ValueError for flights that cannot share a batch."""
    if not items:
        return []
    wall = time.perf_counter()
    previous = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    try:
        fl = _Flights(items, persistent)
        _Driver(fl).run()
    finally:
        numba.set_num_threads(previous)
    wall = time.perf_counter() - wall
    return _results(fl, wall)


class _Driver:
    """The per-physics-step loop over a batch and the Python side of its flags."""

    def __init__(self, fl: _Flights) -> None:
        self.fl = fl
        self.active = len(fl.items)

    def run(self) -> None:
        fl = self.fl
        fl_i, S, args, ids_out = fl.fl_i, fl.S, fl.buffers.args, fl.ids_out
        state, ncon, force = fl.state, fl.ncon, fl.force
        step, nsim = fl.batch.step, fl.batch.nsim
        advance = _entry(bk.advance, (0, 0, 0, *args, state, ncon, force, ids_out))
        g = 0
        while self.active:
            interrupt = 0
            if g % S == 0:
                k = g // S
                interrupt = int(INTERRUPT_FLAG[0])
                if k - fl.tab_start >= _CHUNK and not interrupt:
                    fl._refresh(np.flatnonzero(fl_i[:, lo.I_ACTIVE]).tolist(), k)
            flagged, stepping = advance(g, fl.tab_start, interrupt, *args, state, ncon, force,
                                        ids_out)
            if flagged:
                self._handle(g)
                stepping = bk.stepping_ids(args[1], args[5], ids_out)
            if stepping == nsim:  # every simulation (ids_out is then 0..nsim-1): no id
                step()            # list to validate at every step
            elif stepping:
                step(ids_out[:stepping])
            g += 1

    # -- flags ---------------------------------------------------------------------------
    def _handle(self, g: int) -> None:
        fl = self.fl
        fl_i = fl.fl_i
        while True:
            cleared = []
            for f in np.flatnonzero(fl_i[:, lo.I_PY]).tolist():
                bits = int(fl_i[f, lo.I_PY])
                fl_i[f, lo.I_PY] = 0
                if bits & lo.PY_CONTACT:
                    self._contact(f)
                if bits & lo.PY_VERDICT:
                    if not self._verdict(f, g):
                        cleared.append(f)
                if bits & lo.PY_STEP_ERROR:
                    self._step_error(f, g)
                if bits & lo.PY_INTERRUPTED:  # Ctrl-C (closed_loop _fly): ends here
                    t = self._t(f, g)
                    fl.loops[f].verdict = Verdict(INTERRUPTED,
                                                  "interrupted by the user (Ctrl-C)", t)
                if bits & lo.PY_FINAL:
                    self._finish(f)
            if not cleared:
                return
            flagged, _ = bk.phase2(np.array(cleared, dtype=np.int64), g, fl.tab_start,
                                   *fl.buffers.args, fl.state, fl.ids_out)
            if not flagged:
                return

    def _finish(self, f: int) -> None:
        fl = self.fl
        fl.fl_i[f, lo.I_ACTIVE] = 0
        fl.fl_i[f, lo.I_STEPPED] = 0
        if not fl.done[f]:
            fl.done[f] = True
            self.active -= 1

    def _contact(self, f: int) -> None:
        """The obstacle of the contact flight f's last physics step found (its MjData's
        contact list, as Actuator.hold reads it), and the speed at its period's sample."""
        fl = self.fl
        data = fl.batch.get_data(f, fl._scratch_data)
        hit = fl.loops[f].audit.contact_obstacle(data)
        fl.fl_i[f, lo.I_PENDING] = 0
        if hit is not None:
            fl.fl_i[f, lo.I_HIT] = hit
            kc = int(fl.fl_i[f, lo.I_K_HOLD])
            vx, vz = fl.samples[2][f, kc, 3:5].tolist()
            fl.fl_f[f, lo.F_HIT_SPEED] = math.hypot(vx, vz)

    def _t(self, f: int, g: int) -> float:
        loop = self.fl.loops[f]
        return loop.t0 + (g // self.fl.S) * loop.config.control_dt

    def _verdict(self, f: int, g: int) -> bool:
        """The verdict of a flagged sample (closed_loop _sample_verdict); True when it ends
        the flight (the final state logged)."""
        fl = self.fl
        loop = fl.loops[f]
        t = self._t(f, g)
        xl = fl.fl_f[f, lo.F_X:lo.F_X + 6].tolist()
        hit = int(fl.fl_i[f, lo.I_HIT])
        verdict = loop._sample_verdict(xl, t, None if hit < 0 else hit,
                                       float(fl.fl_f[f, lo.F_HIT_SPEED]))
        if verdict is None:
            return False
        loop.verdict = verdict
        self._log_final(f, t, xl, use_out=bool(fl.fl_i[f, lo.I_HAS_OUT]), converged=True)
        self._finish(f)
        return True

    def _log_final(self, f: int, t: float, xl: list[float], use_out: bool,
                   converged: bool) -> None:
        """closed_loop _log_final into the batch's log arrays (clearance audited later)."""
        fl = self.fl
        ff = fl.fl_f[f]
        (l_t, l_x, l_xr, l_u, l_uc, l_ur, l_e, l_dt, l_dl, l_de, l_eeb, l_flags, _, _,
         _) = fl.logs
        r = int(fl.fl_i[f, lo.I_LOG_N])
        xr = ff[lo.F_OXR:lo.F_OXR + 6] if use_out else ff[lo.F_LXR:lo.F_LXR + 6]
        ur = ff[lo.F_OUR:lo.F_OUR + 2] if use_out else ff[lo.F_LUR:lo.F_LUR + 2]
        l_t[f, r] = t
        l_x[f, r] = xl
        l_xr[f, r] = xr
        l_u[f, r] = ff[lo.F_APP:lo.F_APP + 2]
        l_uc[f, r] = ff[lo.F_UC:lo.F_UC + 2]
        l_ur[f, r] = ur
        l_e[f, r] = math.nan
        l_dt[f, r] = _NAN2
        l_dl[f, r] = _NAN2
        l_de[f, r] = _NAN2
        l_eeb[f, r] = math.nan
        l_flags[f, r] = (lo.ROW_CONV | lo.ROW_RRE) if converged else 0
        fl.fl_i[f, lo.I_LOG_N] = r + 1

    def _step_error(self, f: int, g: int) -> None:
        """A control step that returned an error code: the controller's own exception
        (ContractionController._raise_step_error), a controller failure or user error."""
        fl = self.fl
        code = int(fl.fl_i[f, lo.I_CODE])
        loop = fl.loops[f]
        t = self._t(f, g)
        if code == -100:
            raise RuntimeError(f"internal error: the controller's sample index of t = {t} "
                               "differs from the loop's")
        c = fl.items[f].controller
        _sync_controller(fl, f)
        i = g // fl.S - fl.tab_start
        x = fl.xm[f].copy()
        d_hat = (c._learned(x) if c.learned_model is not None else c._zeros2)
        try:
            c._raise_step_error(code, t, x, c._tab_x[i], d_hat)
        except ControllerFailure as exc:
            fl.failed_step[f] = True
            loop._fail(t, f"the controller failed: {exc}")
            xl = fl.fl_f[f, lo.F_X:lo.F_X + 6].tolist()
            self._log_final(f, t, xl, use_out=False, converged=False)
        except Exception as exc:  # user code: the flight ends with status "error"
            fl.errors[f] = exc
        else:
            raise RuntimeError(f"step code {code} raised no error")
        fl.fl_i[f, lo.I_CODE] = 0
        self._finish(f)


def _entry(dispatcher, args):
    """The compiled entry point of a numba dispatcher for these arguments (compiled or
    loaded from the cache on first use): calling it skips the dispatcher's typing of every
    argument at every call."""
    types = tuple(numba.typeof(a) for a in args)
    if types not in dispatcher.overloads:
        dispatcher.compile(types)
    return dispatcher.overloads[types].entry_point


def _sync_controller(fl: _Flights, f: int) -> None:
    """Copy flight f's buffers from the batch back into its controller (its state as if it
    had flown alone)."""
    c = fl.items[f].controller
    sv = c.solver
    sv.coef[:] = fl.coef[f]
    sv.factor[:] = fl.factor[f]
    sv.work[:] = fl.work[f]
    sv.out[:] = fl.gout[f]
    sv.istate[:] = fl.istate[f]
    c._step_state[5][:] = fl.est[f]
    c._step.fbuf[:] = fl.fbuf[f]
    c._step.ibuf[:] = fl.ibuf[f]
    c._pbuf[:] = fl.pbuf[f, :c._pbuf.size]


def _results(fl: _Flights, wall: float) -> list[BatchOutcome]:
    """Assemble every flight's Rollout with _Loop.result from the batch's arrays."""
    steps = [int(fl.fl_i[f, lo.I_STEP]) for f in range(len(fl.items))]
    total = max(1, sum(steps))
    shared = SharedDefects()  # the flights of one reference weigh its defect once
    controllers = [item.controller for item in fl.items
                   if hasattr(item.controller, "shared_defects")]
    for c in controllers:
        c.shared_defects = shared
    try:
        return [_result(fl, f, wall * steps[f] / total) for f in range(len(fl.items))]
    finally:
        for c in controllers:
            c.shared_defects = None


def _doubles(values: np.ndarray) -> array:
    """values as the typed array RunStatistics accumulates (float64, one copy)."""
    return array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def _flags(flags: np.ndarray, bit: int) -> array:
    """Whether each sample's flag word has ``bit``, as RunStatistics' 0 / 1 bytes."""
    return array("b", ((flags & bit) != 0).astype(np.int8).tobytes())


def _result(fl: _Flights, f: int, wall_share: float) -> BatchOutcome:
    item, loop, plant = fl.items[f], fl.loops[f], fl.plants[f]
    c = item.controller
    fi, ff = fl.fl_i[f], fl.fl_f[f]
    n = int(fi[lo.I_N_MON])
    (s_energy, s_eeb, s_x, s_d, s_flags, s_dp, s_eoh, s_pred, s_cmd_us,
     s_geo_us) = fl.samples
    cfg = item.config
    # the per-sample lists of RunStatistics (closed_loop _fly appends them)
    stats = loop.stats
    flags = s_flags[f, :n]
    stats.energy = _doubles(s_energy[f, :n])
    t_rel = (loop.t0 + np.arange(n) * cfg.control_dt) - loop.t0
    stats.t_rel = _doubles(t_rel)
    n_cmd = n + int(fl.failed_step[f])
    stats.command_us = _doubles(s_cmd_us[f, :n_cmd])
    stats.states = _doubles(s_x[f, :n])
    stats.saturated_flags = _flags(flags, lo.SAT)
    stats.rre_ok = _flags(flags, lo.RRE)
    stats.geodesic_ok = _flags(flags, lo.GEO)
    stats.guard_clipped = _flags(flags, lo.GUARD)
    stats.eeb = _doubles(s_eeb[f, :n])
    stats.disturbances = array("d", s_d[f, :n].tobytes())
    if n:
        hypot = math.hypot
        dp = s_dp[f, :n]  # math.hypot as the unbatched loop takes it, per sample
        errors = np.fromiter(map(hypot, dp[:, 0].tolist(), dp[:, 1].tolist()), float, n)
        stats.final_position_error = float(errors[-1])
        for attr, after in (("max_position_error", _MAX_ERROR_AFTER),
                            ("max_settled_error", _SETTLED_AFTER)):
            vals = errors[t_rel >= after]
            best = float(vals.max()) if vals.size else 0.0
            setattr(stats, attr, best if best > 0.0 else 0.0)
    # the failures the kernel recorded (closed_loop _fail), at their sample's time
    fail = int(fi[lo.I_FAIL])
    if fail != lo.FAIL_NONE and loop.verdict is None:
        t = loop.t0 + int(fi[lo.I_FAIL_K]) * cfg.control_dt
        if fail == lo.FAIL_NONFINITE:
            u1, u2 = ff[lo.F_UC:lo.F_UC + 2].tolist()
            loop._fail(t, f"the controller returned a non-finite input {[u1, u2]}")
        else:
            loop._fail(t, f"geodesic failed on {lo.GEODESIC_FAILURE_LIMIT} consecutive "
                          "control samples")
    loop.record_actuation(int(fi[lo.I_STEP]), float(ff[lo.F_COST]), int(fi[lo.I_CONTACTS]),
                          int(fi[lo.I_CLIPPED]))
    _fill_log(fl, f)
    # the controller's per-sample lists and its buffers, as if it had flown alone
    c.geodesic_us = _doubles(s_geo_us[f, :n])
    c._end_of_hold = _doubles(s_eoh[f, :n])
    if c._predicting:
        c._predicted = array("d", s_pred[f, :n].tobytes())
    _sync_controller(fl, f)
    plant.callback.calls = int(fi[lo.I_STEP])
    error = fl.errors[f]
    verdict = None
    if error is not None:
        verdict = Verdict(ERROR, f"{type(error).__name__}: {error}", loop.t0 + loop.simulated)
    rollout = loop.result(fl.headers[f], fl.wall_start[f], verdict)
    summary = rollout.summary
    summary["wall_time_s"] = wall_share
    summary["realtime_factor"] = loop.simulated / wall_share if wall_share > 0 else None
    if error is not None:
        try:
            error.partial_rollout = rollout
        except AttributeError:
            pass
    return BatchOutcome(rollout, error)


def _fill_log(fl: _Flights, f: int) -> None:
    """The batch's log rows of flight f into its loop's RolloutLog, the geodesic samples
    of its logged control samples (ContractionController.last_geodesic's operations) and
    the rows whose clearance is audited (closed_loop _audit_pending; a final row's own)."""
    loop, c = fl.loops[f], fl.items[f].controller
    log = loop.log
    (l_t, l_x, l_xr, l_u, l_uc, l_ur, l_e, l_dt, l_dl, l_de, l_eeb, l_flags, l_coef, l_xs,
     l_xl) = fl.logs
    n = int(fl.fl_i[f, lo.I_LOG_N])
    r = log.rollout
    for name, src in (("t", l_t), ("x", l_x), ("x_ref", l_xr), ("u", l_u), ("u_cmd", l_uc),
                      ("u_ref", l_ur), ("energy", l_e), ("d_true", l_dt),
                      ("d_learned", l_dl), ("d_est", l_de), ("eeb", l_eeb)):
        getattr(r, name)[:n] = src[f, :n]
    flags = l_flags[f, :n]
    r.saturated[:n] = (flags & lo.ROW_SAT) != 0
    r.geodesic_converged[:n] = (flags & lo.ROW_CONV) != 0
    r.rre_satisfied[:n] = (flags & lo.ROW_RRE) != 0
    sample = (flags & lo.ROW_SAMPLE) != 0
    log.n = n
    x = r.x[:n]
    for i in np.flatnonzero(~sample).tolist():  # final rows: their own audit
        r.clearance[i] = loop._clearance(np.array(x[i]))
    audited = sample & np.isfinite(x[:, 0]) & np.isfinite(x[:, 1])
    loop.pending_audit = np.flatnonzero(audited).tolist()
    if n and sample[0]:
        geo = None
        basis, curve_t = c._curve_basis, c._curve_t
        for i in np.flatnonzero(sample).tolist():
            g = basis @ l_coef[f, i]
            add_curve_line(l_xs[f, i], l_xl[f, i], curve_t, g)
            if geo is None:
                geo = np.full((log.capacity, *g.shape), np.nan)
            geo[i] = g
        log.geodesic = geo


__all__ = ["BatchItem", "BatchOutcome", "NotBatchable", "batch_obstacle", "fly_simulations",
           "layout_key", "simulation_obstacle"]
