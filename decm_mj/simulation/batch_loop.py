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

import mujoco
import mujoco.batch as mjbatch
import numba
import numpy as np

from decm_mj.controllers.contraction import _CHUNK, ContractionController
from decm_mj.controllers.step_kernel import add_curve_line
from decm_mj.simulation import batch_kernels as bk
from decm_mj.simulation.batch_fields import NotBatchable, field_program
from decm_mj.simulation.closed_loop import _MAX_ERROR_AFTER, _SETTLED_AFTER
from decm_mj.simulation.config import SimulationConfig, SimulationOptions
from decm_mj.simulation.interrupt import INTERRUPT_FLAG
from decm_mj.simulation.loop import prepare_run
from decm_mj.simulation.mjcf import model_ids
from decm_mj.simulation.rollout import Rollout
from decm_mj.simulation.verdicts import ERROR, INTERRUPTED, Verdict
from decm_mj.types import ControllerFailure

_NAN2 = (math.nan, math.nan)


@dataclass
class BatchItem:
    """One flight for :func:`fly_simulations`: the arguments of ``run_simulation``."""

    controller: object
    config: SimulationConfig
    options: SimulationOptions
    x0: np.ndarray
    t0: float = 0.0
    rng: np.random.Generator | None = None


@dataclass
class BatchOutcome:
    """A flown flight: its rollout (with summary) and the user-code exception that ended it
    (None for a flight that ended on a verdict or flew its horizon)."""

    rollout: Rollout
    error: BaseException | None = None


def batch_obstacle(controller, config: SimulationConfig, options: SimulationOptions
                   ) -> str | None:
    """Why this flight cannot be batched (one sentence), or None when it can."""
    if config.backend != "mujoco":
        return f"backend {config.backend!r}: the batch steps MuJoCo only"
    if not config.contacts:
        return "contacts off: the geometric crash test runs in the unbatched loop"
    if type(controller) is not ContractionController:
        return f"controller {getattr(controller, 'name', controller)!r} has no compiled step"
    if controller.name == "ad-ccm":
        return "ad-ccm: its adaptive term is evaluated in Python"
    learned = controller.learned_model
    if learned is not None and not hasattr(learned, "numba_params"):
        return "the learned model has no compiled kernel"
    if options.progress:
        return "a progress bar is shown by the unbatched loop only"
    try:
        field_program(options.disturbance)
    except NotBatchable as exc:
        return str(exc)
    return None


def layout_key(config: SimulationConfig, options: SimulationOptions) -> tuple:
    """Flights with equal keys can share one batch: the scene, the clocks, the motor lag's
    presence (the model's layout) and the contacts."""
    return (str(options.model_path), tuple(options.obstacles), config.sim_dt,
            config.control_dt, config.log_dt, config.motor_tau > 0, config.contacts)


def _model_key(config: SimulationConfig, options: SimulationOptions) -> tuple:
    """Flights with equal keys fly identical compiled models."""
    return (*layout_key(config, options), config.mismatch, config.motor_tau)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class _Flights:
    """The arrays of one batch (flight first) and the Python objects of each flight."""

    def __init__(self, items: Sequence[BatchItem], persistent: bool = True) -> None:
        self.items = list(items)
        n = len(self.items)
        self.wall_start: list[float] = []
        self.loops, self.plants, self.headers = [], [], []
        for item in self.items:
            reason = batch_obstacle(item.controller, item.config, item.options)
            if reason is not None:
                raise NotBatchable(reason)
            self.wall_start.append(time.perf_counter())
            loop, plant, header = prepare_run(item.controller, item.config, item.options,
                                              x0=item.x0, t0=item.t0, rng=item.rng)
            loop.start_controller()
            self.loops.append(loop)
            self.plants.append(plant)
            self.headers.append(header)
        keys = {layout_key(it.config, it.options) for it in self.items}
        if len(keys) != 1:
            raise ValueError(f"flights of one batch must share the scene, clocks and motor "
                             f"lag presence; got {len(keys)} layouts")
        cfg0 = self.items[0].config
        self.S, self.L = cfg0.steps_per_control, cfg0.controls_per_log
        self._build_batch(persistent)
        self._build_arrays()
        self.errors: list[BaseException | None] = [None] * n
        #: flights whose failed control step was timed (one more command time than samples)
        self.failed_step = np.zeros(n, dtype=bool)
        self.done = np.zeros(n, dtype=bool)

    # -- MuJoCo ---------------------------------------------------------------------------
    def _build_batch(self, persistent: bool) -> None:
        models = [p.model for p in self.plants]
        keys = [_model_key(it.config, it.options) for it in self.items]
        first = {}
        for k, m in zip(keys, models, strict=True):
            first.setdefault(k, m)
        self.batch = mjbatch.Batch(models[0], len(models), 1, persistent=persistent)
        if len(first) > 1:  # mismatch / motor lag values: each flight on its own model
            self.batch.set_models([first[k] for k in keys])
        self.batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        state = self.batch.state
        base = state.__array_interface__["data"][0]

        def offset(name: str) -> int:
            view = self.batch.bind(name)
            return (view.__array_interface__["data"][0] - base) // state.itemsize

        ids = model_ids(models[0])
        lay = np.zeros(bk.L_SIZE, dtype=np.int64)
        lay[bk.L_TIME] = offset("time")
        lay[bk.L_QPOS] = offset("qpos") + ids.qpos_adr[0]
        lay[bk.L_QVEL] = offset("qvel") + ids.dof_adr[0]
        lay[bk.L_CTRL] = offset("ctrl")
        lay[bk.L_XFRC] = offset("xfrc_applied") + 6 * ids.body
        lay[bk.L_ACT1], lay[bk.L_ACT2] = ids.actuators
        lay[bk.L_S], lay[bk.L_L], lay[bk.L_CHUNK] = self.S, self.L, _CHUNK
        if tuple(ids.qpos_adr) != (ids.qpos_adr[0], ids.qpos_adr[0] + 1, ids.qpos_adr[0] + 2) \
                or tuple(ids.dof_adr) != (ids.dof_adr[0], ids.dof_adr[0] + 1, ids.dof_adr[0] + 2):
            raise ValueError("the batched loop needs px, pz, phi in consecutive qpos / qvel")
        self._lay = lay
        self.state = state
        self.ncon = self.batch.bind("ncon")
        self.force = self.batch.bind("actuator_force")
        self._act = self.batch.bind("act")
        self._scratch_data = mujoco.MjData(models[0]) if persistent else None
        for f, (loop, plant) in enumerate(zip(self.loops, self.plants, strict=True)):
            row = state[f]
            x = loop.x0  # StateView.write
            phi = float(x[2])
            c, s = math.cos(phi), math.sin(phi)
            q, v = lay[bk.L_QPOS], lay[bk.L_QVEL]
            row[lay[bk.L_TIME]] = float(loop.t0)
            row[q], row[q + 1], row[q + 2] = x[0], x[1], phi
            row[v] = c * x[3] - s * x[4]
            row[v + 1] = s * x[3] + c * x[4]
            row[v + 2] = x[5]
            if plant.lagged:  # set_motor_thrust: the thrust starts at hover
                for a, value in zip(ids.actuators, loop.hover, strict=True):
                    adr = int(plant.model.actuator_actadr[a])
                    if adr >= 0:
                        self._act[f, adr] = float(value)

    # -- arrays -------------------------------------------------------------------------
    def _build_arrays(self) -> None:
        items, loops = self.items, self.loops
        n = len(items)
        ctrls = [it.controller for it in items]
        c0 = ctrls[0]
        sv0 = c0.solver
        for c in ctrls[1:]:
            if (c.solver.coef.shape != sv0.coef.shape or c._step.fbuf.shape != c0._step.fbuf.shape
                    or c._step.ibuf.shape != c0._step.ibuf.shape):
                raise ValueError("flights of one batch must share the metric and the geodesic "
                                 "discretization")
        learned = [c.learned_model for c in ctrls if c.learned_model is not None]
        if learned and len({id(lm) for lm in learned}) != 1:
            raise ValueError("flights of one batch must share one learned model (or none)")
        act, mlp_table, mlp = (learned[0].numba_params if learned
                               else (0, np.zeros((1, 4), dtype=np.int64), np.zeros(1)))
        programs = [field_program(it.options.disturbance) for it in items]
        Ks = [it.config.n_control for it in items]
        kc = max(Ks) + 1
        cap = max(k // self.L + 3 for k in Ks)
        m = sv0.coef.shape[0]
        C = _CHUNK
        any_noise = any(lp.noise_std is not None for lp in loops)
        any_pred = any(c._predicting for c in ctrls)
        q_cap = max(it.config.delay_steps // self.S + 2 for it in items)
        n_modes = max(1, max(p.gust.shape[1] for p in programs))
        shapes = {
            "fl_f": (n, bk.F_SIZE), "coef": (n, m, 6), "factor": (n, *sv0.factor.shape),
            "work": (n, sv0.work.size), "gout": (n, sv0.out.size),
            "est": (n, c0._step_state[5].size), "fbuf": (n, c0._step.fbuf.size),
            "pbuf": (n, max(c._pbuf.size for c in ctrls)), "tab_xdot": (n, C, 6),
            "noise": (n, C if any_noise else 1, 6), "q_u": (n, q_cap, 2),
            "params": (n, programs[0].params.size), "gust": (n, 4, n_modes),
            "xm": (n, 6), "u": (n, 2), "dout": (n, 2), "dhat": (n, 2),
            "s_energy": (n, kc), "s_eeb": (n, kc), "s_x": (n, kc, 6), "s_d": (n, kc, 4),
            "s_dp": (n, kc, 2), "s_eoh": (n, kc), "s_pred": (n, kc if any_pred else 1, 6),
            "s_cmd_us": (n, kc + 1), "s_geo_us": (n, kc),
            "l_t": (n, cap), "l_x": (n, cap, 6), "l_xr": (n, cap, 6), "l_u": (n, cap, 2),
            "l_uc": (n, cap, 2), "l_ur": (n, cap, 2), "l_e": (n, cap), "l_dt": (n, cap, 2),
            "l_dl": (n, cap, 2), "l_de": (n, cap, 2), "l_eeb": (n, cap),
            "l_coef": (n, cap, m, 6), "l_xs": (n, cap, 6), "l_xl": (n, cap, 6),
            "fl_i": (n, bk.I_SIZE), "istate": (n, sv0.istate.size),
            "ibuf": (n, c0._step.ibuf.size), "q_step": (n, q_cap), "lay": (bk.LAY_SIZE,),
            "s_flags": (n, kc), "l_flags": (n, cap),
            "now_x": (n, C, 6), "now_u": (n, C, 2), "tab_x": (n, C, 6), "tab_u": (n, C, 2),
            "tab_dref": (n, C, 2), "zeros2": (2,), "mlp": mlp.shape, "mlp_table": mlp_table.shape,
        }
        self.buffers = _Buffers(shapes)
        v = self.buffers.views
        for name, view in v.items():
            setattr(self, name, view)
        self.lay[:bk.L_SIZE] = self._lay
        self.lay[bk.L_ACTIVATION] = act
        self.mlp[:] = mlp
        self.mlp_table[:] = mlp_table
        for f, c in enumerate(ctrls):
            sv = c.solver
            self.coef[f], self.factor[f], self.work[f] = sv.coef, sv.factor, sv.work
            self.gout[f], self.istate[f] = sv.out, sv.istate
            self.est[f] = c._step_state[5]
            self.fbuf[f], self.ibuf[f] = c._step.fbuf, c._step.ibuf
            self.pbuf[f, :c._pbuf.size] = c._pbuf
        self.tab_start = 0
        self._refresh(list(range(n)), 0, tabulate=False)
        for f, p in enumerate(programs):
            self.params[f] = p.params
            self.gust[f, :, :p.gust.shape[1]] = p.gust
        self.fl_f[:] = math.nan
        for f, (it, loop, c, prog, plant) in enumerate(zip(items, loops, ctrls, programs,
                                                            self.plants, strict=True)):
            cfg = it.config
            fi, ff = self.fl_i[f], self.fl_f[f]
            fi[bk.I_ACTIVE] = 1
            fi[bk.I_K] = cfg.n_control
            fi[bk.I_OK] = 1
            fi[bk.I_HIT] = -1
            fi[bk.I_LOG_LAG] = -1
            fi[bk.I_DELAY] = cfg.delay_steps
            fi[bk.I_KIND], fi[bk.I_MODE], fi[bk.I_BODY] = prog.kind, prog.mode, int(prog.body)
            fi[bk.I_LAGGED] = int(plant.lagged)
            fi[bk.I_LEARNED] = int(c.learned_model is not None)
            fi[bk.I_PREDICTING] = int(c._predicting)
            fi[bk.I_ESTIMATING] = int(c._estimating)
            fi[bk.I_NOISE] = int(loop.noise_std is not None)
            ff[bk.F_T0] = loop.t0
            ff[bk.F_DT_C], ff[bk.F_DT_S] = cfg.control_dt, cfg.sim_dt
            ff[bk.F_INV_DT] = c._inv_dt
            ff[bk.F_COST] = 0.0
            ff[bk.F_HOVER:bk.F_HOVER + 2] = loop.hover
            ff[bk.F_LO:bk.F_LO + 2] = loop.guard_lo
            ff[bk.F_HI:bk.F_HI + 2] = loop.guard_hi
            ff[bk.F_ARM] = plant.callback._arm
            ff[bk.F_LIMITS:bk.F_LIMITS + 7] = loop._limits
            ff[bk.F_STD:bk.F_STD + 6] = 0.0 if loop.noise_std is None else loop.noise_std
            ff[bk.F_BAPP:bk.F_BAPP + 2] = tuple(float(h) for h in loop.hover)
        self.kc, self.cap = kc, cap
        self.samples = tuple(v[name] for name in (
            "s_energy", "s_eeb", "s_x", "s_d", "s_flags", "s_dp", "s_eoh", "s_pred",
            "s_cmd_us", "s_geo_us"))
        self.logs = tuple(v[name] for name in (
            "l_t", "l_x", "l_xr", "l_u", "l_uc", "l_ur", "l_e", "l_dt", "l_dl", "l_de",
            "l_eeb", "l_flags", "l_coef", "l_xs", "l_xl"))
        self.ids_out = np.zeros(n, dtype=np.int32)

    def _refresh(self, flights, k: int, tabulate: bool = True) -> None:
        """The reference tables (and noise draws) of samples k .. k + CHUNK - 1 from each
        flight's controller (its own tabulation, at the samples ``command`` does it)."""
        for f in flights:
            c = self.items[f].controller
            if tabulate:
                c._tabulate(k)
            self.now_x[f], self.now_u[f] = c._now_x, c._now_u
            self.tab_x[f], self.tab_u[f] = c._tab_x, c._tab_u
            self.tab_xdot[f], self.tab_dref[f] = c._tab_xdot, c._tab_dref
            loop = self.loops[f]
            if loop.noise_std is not None:
                self.noise[f] = loop.rng.standard_normal((_CHUNK, 6))
        self.tab_start = k


#: The dtype of each buffer group of batch_kernels.ARRAYS.
_DTYPES = {"F": np.float64, "I": np.int64, "U": np.uint8, "R": np.float64, "RI": np.int64}


class _Buffers:
    """The flat buffers of a batch (:mod:`decm_mj.simulation.batch_kernels`): one per
    group of :data:`~decm_mj.simulation.batch_kernels.ARRAYS`, each array a view at an
    offset aligned to 64 bytes; ``spec`` (A_COUNT, 6) their offsets and shapes; ``args`` the
    buffers as the kernels take them (R and RI read-only views)."""

    def __init__(self, shapes: dict) -> None:
        spec = np.zeros((bk.A_COUNT, bk.SPEC_WIDTH), dtype=np.int64)
        sizes = dict.fromkeys(_DTYPES, 0)
        where = {}
        for i, (name, group) in enumerate(bk.ARRAYS):
            shape = tuple(int(d) for d in shapes[name])
            size = int(np.prod(shape))
            o = -(-sizes[group] // 64) * 64
            spec[i, 0], spec[i, 1] = o, len(shape)
            spec[i, 2:2 + len(shape)] = shape
            sizes[group] = o + size
            where[name] = (group, o, size, shape)
        self.arrays = {g: np.zeros(max(1, sizes[g]), dtype=dt) for g, dt in _DTYPES.items()}
        self.views = {name: self.arrays[g][o:o + size].reshape(shape)
                      for name, (g, o, size, shape) in where.items()}
        readonly = {}
        for g in ("R", "RI"):
            readonly[g] = self.arrays[g].view()
            readonly[g].setflags(write=False)
        self.spec = _readonly(spec)
        a = self.arrays
        self.args = (a["F"], a["I"], a["U"], readonly["R"], readonly["RI"], self.spec)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())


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
        step = fl.batch.step
        advance = _entry(bk.advance, (0, 0, 0, *args, state, ncon, force, ids_out))
        g = 0
        while self.active:
            interrupt = 0
            if g % S == 0:
                k = g // S
                interrupt = int(INTERRUPT_FLAG[0])
                if k - fl.tab_start >= _CHUNK and not interrupt:
                    fl._refresh(np.flatnonzero(fl_i[:, bk.I_ACTIVE]).tolist(), k)
            flagged, stepping = advance(g, fl.tab_start, interrupt, *args, state, ncon, force,
                                        ids_out)
            if flagged:
                self._handle(g)
                stepping = bk.stepping_ids(args[1], args[5], ids_out)
            if stepping:
                step(ids_out[:stepping])
            g += 1

    # -- flags ---------------------------------------------------------------------------
    def _handle(self, g: int) -> None:
        fl = self.fl
        fl_i = fl.fl_i
        while True:
            cleared = []
            for f in np.flatnonzero(fl_i[:, bk.I_PY]).tolist():
                bits = int(fl_i[f, bk.I_PY])
                fl_i[f, bk.I_PY] = 0
                if bits & bk.PY_CONTACT:
                    self._contact(f)
                if bits & bk.PY_VERDICT:
                    if not self._verdict(f, g):
                        cleared.append(f)
                if bits & bk.PY_STEP_ERROR:
                    self._step_error(f, g)
                if bits & bk.PY_INTERRUPTED:  # Ctrl-C (closed_loop _fly): ends here
                    t = self._t(f, g)
                    fl.loops[f].verdict = Verdict(INTERRUPTED,
                                                  "interrupted by the user (Ctrl-C)", t)
                if bits & bk.PY_FINAL:
                    self._finish(f)
            if not cleared:
                return
            flagged, _ = bk.phase2(np.array(cleared, dtype=np.int64), g, fl.tab_start,
                                   *fl.buffers.args, fl.state, fl.ids_out)
            if not flagged:
                return

    def _finish(self, f: int) -> None:
        fl = self.fl
        fl.fl_i[f, bk.I_ACTIVE] = 0
        fl.fl_i[f, bk.I_STEPPED] = 0
        if not fl.done[f]:
            fl.done[f] = True
            self.active -= 1

    def _contact(self, f: int) -> None:
        """The obstacle of the contact flight f's last physics step found (its MjData's
        contact list, as Actuator.hold reads it), and the speed at its period's sample."""
        fl = self.fl
        data = fl.batch.get_data(f, fl._scratch_data)
        hit = fl.loops[f].audit.contact_obstacle(data)
        fl.fl_i[f, bk.I_PENDING] = 0
        if hit is not None:
            fl.fl_i[f, bk.I_HIT] = hit
            kc = int(fl.fl_i[f, bk.I_K_HOLD])
            vx, vz = fl.samples[2][f, kc, 3:5].tolist()
            fl.fl_f[f, bk.F_HIT_SPEED] = math.hypot(vx, vz)

    def _t(self, f: int, g: int) -> float:
        loop = self.fl.loops[f]
        return loop.t0 + (g // self.fl.S) * loop.config.control_dt

    def _verdict(self, f: int, g: int) -> bool:
        """The verdict of a flagged sample (closed_loop _sample_verdict); True when it ends
        the flight (the final state logged)."""
        fl = self.fl
        loop = fl.loops[f]
        t = self._t(f, g)
        xl = fl.fl_f[f, bk.F_X:bk.F_X + 6].tolist()
        hit = int(fl.fl_i[f, bk.I_HIT])
        verdict = loop._sample_verdict(xl, t, None if hit < 0 else hit,
                                       float(fl.fl_f[f, bk.F_HIT_SPEED]))
        if verdict is None:
            return False
        loop.verdict = verdict
        self._log_final(f, t, xl, use_out=bool(fl.fl_i[f, bk.I_HAS_OUT]), converged=True)
        self._finish(f)
        return True

    def _log_final(self, f: int, t: float, xl: list[float], use_out: bool,
                   converged: bool) -> None:
        """closed_loop _log_final into the batch's log arrays (clearance audited later)."""
        fl = self.fl
        ff = fl.fl_f[f]
        (l_t, l_x, l_xr, l_u, l_uc, l_ur, l_e, l_dt, l_dl, l_de, l_eeb, l_flags, _, _,
         _) = fl.logs
        r = int(fl.fl_i[f, bk.I_LOG_N])
        xr = ff[bk.F_OXR:bk.F_OXR + 6] if use_out else ff[bk.F_LXR:bk.F_LXR + 6]
        ur = ff[bk.F_OUR:bk.F_OUR + 2] if use_out else ff[bk.F_LUR:bk.F_LUR + 2]
        l_t[f, r] = t
        l_x[f, r] = xl
        l_xr[f, r] = xr
        l_u[f, r] = ff[bk.F_APP:bk.F_APP + 2]
        l_uc[f, r] = ff[bk.F_UC:bk.F_UC + 2]
        l_ur[f, r] = ur
        l_e[f, r] = math.nan
        l_dt[f, r] = _NAN2
        l_dl[f, r] = _NAN2
        l_de[f, r] = _NAN2
        l_eeb[f, r] = math.nan
        l_flags[f, r] = (bk.ROW_CONV | bk.ROW_RRE) if converged else 0
        fl.fl_i[f, bk.I_LOG_N] = r + 1

    def _step_error(self, f: int, g: int) -> None:
        """A control step that returned an error code: the controller's own exception
        (ContractionController._raise_step_error), a controller failure or user error."""
        fl = self.fl
        code = int(fl.fl_i[f, bk.I_CODE])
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
            xl = fl.fl_f[f, bk.F_X:bk.F_X + 6].tolist()
            self._log_final(f, t, xl, use_out=False, converged=False)
        except Exception as exc:  # user code: the flight ends with status "error"
            fl.errors[f] = exc
        else:
            raise RuntimeError(f"step code {code} raised no error")
        fl.fl_i[f, bk.I_CODE] = 0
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
    steps = [int(fl.fl_i[f, bk.I_STEP]) for f in range(len(fl.items))]
    total = max(1, sum(steps))
    out = []
    for f in range(len(fl.items)):
        out.append(_result(fl, f, wall * steps[f] / total))
    return out


def _result(fl: _Flights, f: int, wall_share: float) -> BatchOutcome:
    item, loop, plant = fl.items[f], fl.loops[f], fl.plants[f]
    c = item.controller
    fi, ff = fl.fl_i[f], fl.fl_f[f]
    n = int(fi[bk.I_N_MON])
    (s_energy, s_eeb, s_x, s_d, s_flags, s_dp, s_eoh, s_pred, s_cmd_us,
     s_geo_us) = fl.samples
    cfg = item.config
    # the per-sample lists of RunStatistics (closed_loop _fly appends them)
    stats = loop.stats
    flags = s_flags[f, :n]
    stats.energy[:] = s_energy[f, :n].tolist()
    t_rel = (loop.t0 + np.arange(n) * cfg.control_dt) - loop.t0
    stats.t_rel[:] = t_rel.tolist()
    n_cmd = n + int(fl.failed_step[f])
    stats.command_us[:] = s_cmd_us[f, :n_cmd].astype(float).tolist()
    stats.states = array("d", s_x[f, :n].tobytes())
    stats.saturated_flags[:] = ((flags & bk.SAT) != 0).tolist()
    stats.rre_ok[:] = ((flags & bk.RRE) != 0).tolist()
    stats.geodesic_ok[:] = ((flags & bk.GEO) != 0).tolist()
    stats.guard_clipped[:] = ((flags & bk.GUARD) != 0).tolist()
    stats.eeb[:] = s_eeb[f, :n].tolist()
    stats.disturbances = array("d", s_d[f, :n].tobytes())
    if n:
        hypot = math.hypot
        errors = np.array([hypot(a, b) for a, b in s_dp[f, :n].tolist()])
        stats.final_position_error = float(errors[-1])
        for attr, after in (("max_position_error", _MAX_ERROR_AFTER),
                            ("max_settled_error", _SETTLED_AFTER)):
            vals = errors[t_rel >= after]
            best = float(vals.max()) if vals.size else 0.0
            setattr(stats, attr, best if best > 0.0 else 0.0)
    # the failures the kernel recorded (closed_loop _fail), at their sample's time
    fail = int(fi[bk.I_FAIL])
    if fail != bk.FAIL_NONE and loop.verdict is None:
        t = loop.t0 + int(fi[bk.I_FAIL_K]) * cfg.control_dt
        if fail == bk.FAIL_NONFINITE:
            u1, u2 = ff[bk.F_UC:bk.F_UC + 2].tolist()
            loop._fail(t, f"the controller returned a non-finite input {[u1, u2]}")
        else:
            loop._fail(t, f"geodesic failed on {bk.GEODESIC_FAILURE_LIMIT} consecutive "
                          "control samples")
    loop.record_actuation(int(fi[bk.I_STEP]), float(ff[bk.F_COST]), int(fi[bk.I_CONTACTS]),
                          int(fi[bk.I_CLIPPED]))
    _fill_log(fl, f)
    # the controller's per-sample lists and its buffers, as if it had flown alone
    c.geodesic_us = s_geo_us[f, :n].astype(float).tolist()
    c._end_of_hold = s_eoh[f, :n].tolist()
    if c._predicting:
        c._predicted = array("d", s_pred[f, :n].tobytes())
    _sync_controller(fl, f)
    plant.callback.calls = int(fi[bk.I_STEP])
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
    n = int(fl.fl_i[f, bk.I_LOG_N])
    r = log.rollout
    for name, src in (("t", l_t), ("x", l_x), ("x_ref", l_xr), ("u", l_u), ("u_cmd", l_uc),
                      ("u_ref", l_ur), ("energy", l_e), ("d_true", l_dt),
                      ("d_learned", l_dl), ("d_est", l_de), ("eeb", l_eeb)):
        getattr(r, name)[:n] = src[f, :n]
    flags = l_flags[f, :n]
    r.saturated[:n] = (flags & bk.ROW_SAT) != 0
    r.geodesic_converged[:n] = (flags & bk.ROW_CONV) != 0
    r.rre_satisfied[:n] = (flags & bk.ROW_RRE) != 0
    sample = (flags & bk.ROW_SAMPLE) != 0
    log.n = n
    pending = []
    for i in range(n):
        x = r.x[i]
        if sample[i]:
            if math.isfinite(x[0]) and math.isfinite(x[1]):
                pending.append(i)
        else:
            r.clearance[i] = loop._clearance(np.array(x))
    loop.pending_audit = pending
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
           "layout_key"]
