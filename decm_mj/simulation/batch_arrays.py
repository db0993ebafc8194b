"""The set-up of a batch of flights for the batched closed loop
(:mod:`decm_mj.simulation.batch_loop`): which flights a batch accepts, the MuJoCo batch with
each flight's start state, and the batch's arrays (the flat buffers of
:mod:`decm_mj.simulation.batch_kernels`) filled from each flight's controller, loop and
disturbance field.

Each flight is set up as :func:`decm_mj.simulation.loop.run_simulation` sets it up
(:func:`~decm_mj.simulation.loop.prepare_run`: plant, collision audit, guard, start
perturbation, summary header, the per-sample loop; then the controller's reset); the MuJoCo
batch's state rows get the start as ``MujocoPlant.reset`` writes it into its MjData.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import mujoco.batch as mjbatch
import numpy as np

from decm_mj.controllers.contraction import _CHUNK, ContractionController
from decm_mj.simulation import batch_layout as bk
from decm_mj.simulation.batch_fields import NotBatchable, field_program
from decm_mj.simulation.config import SimulationConfig, SimulationOptions
from decm_mj.simulation.loop import prepare_run
from decm_mj.simulation.mjcf import model_ids


@dataclass
class BatchItem:
    """One flight for :func:`fly_simulations`: the arguments of ``run_simulation``."""

    controller: object
    config: SimulationConfig
    options: SimulationOptions
    x0: np.ndarray
    t0: float = 0.0
    rng: np.random.Generator | None = None


def batch_obstacle(controller, config: SimulationConfig, options: SimulationOptions
                   ) -> str | None:
    """Why this flight cannot be batched (one sentence), or None when it can."""
    if type(controller) is not ContractionController:
        return f"controller {getattr(controller, 'name', controller)!r} has no compiled step"
    if controller.name == "ad-ccm":
        return "ad-ccm: its adaptive term is evaluated in Python"
    learned = controller.learned_model
    if learned is not None and not hasattr(learned, "numba_params"):
        return "the learned model has no compiled kernel"
    return simulation_obstacle(config, options)


def simulation_obstacle(config: SimulationConfig, options: SimulationOptions) -> str | None:
    """Why a flight of this configuration cannot be batched whatever its controller (one
    sentence: the backend, the crash test, a progress bar, a disturbance field the batch
    has no compiled form of), or None."""
    if config.backend != "mujoco":
        return f"backend {config.backend!r}: the batch steps MuJoCo only"
    if not config.contacts:
        return "contacts off: the geometric crash test runs in the unbatched loop"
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


def _weights(model) -> tuple:
    """A learned model's compiled form as bytes (equal for equal weights)."""
    act, table, params = model.numba_params
    return act, table.tobytes(), params.tobytes()


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _shapes(n, ctrls, loops, programs, S, L, learned, configs) -> dict:
    """The shape of every array of a batch of n flights (batch_layout.ARRAYS)."""
    c0 = ctrls[0]
    sv0 = c0.solver
    mlp, mlp_table = learned
    Ks = [cfg.n_control for cfg in configs]
    kc = max(Ks) + 1
    cap = max(k // L + 3 for k in Ks)
    m = sv0.coef.shape[0]
    C = _CHUNK
    any_noise = any(lp.noise_std is not None for lp in loops)
    any_pred = any(c._predicting for c in ctrls)
    q_cap = max(cfg.delay_steps // S + 2 for cfg in configs)
    n_modes = max(1, max(p.gust.shape[1] for p in programs))
    return {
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
                    or c._step.ibuf.shape != c0._step.ibuf.shape):  # each flight keeps its own
                # buffers (metric, settings), so equal shapes are all a batch needs
                raise ValueError("flights of one batch must share the metric and the geodesic "
                                 "discretization")
        learned = [c.learned_model for c in ctrls if c.learned_model is not None]
        if learned and len({_weights(lm) for lm in learned}) != 1:
            raise ValueError("flights of one batch must share one learned model (or none)")
        act, mlp_table, mlp = (learned[0].numba_params if learned
                               else (0, np.zeros((1, 4), dtype=np.int64), np.zeros(1)))
        programs = [field_program(it.options.disturbance) for it in items]
        shapes = _shapes(n, ctrls, loops, programs, self.S, self.L, (mlp, mlp_table),
                         [it.config for it in items])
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
        self.kc, self.cap = shapes["s_energy"][1], shapes["l_t"][1]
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


#: The dtype of each buffer group of batch_layout.ARRAYS.
_DTYPES = {"F": np.float64, "I": np.int64, "U": np.uint8, "R": np.float64, "RI": np.int64}


class _Buffers:
    """The flat buffers of a batch (:mod:`decm_mj.simulation.batch_kernels`): one per
    group of :data:`~decm_mj.simulation.batch_layout.ARRAYS`, each array a view at an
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


__all__ = ["BatchItem", "NotBatchable", "batch_obstacle", "layout_key", "simulation_obstacle"]
