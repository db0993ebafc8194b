"""Many flights at once: :func:`fly_batch` flies resolved flights
(:class:`~decm_mj.experiments.resolve.Flight`, or RunSettings resolved first) through the
batched closed loop (:mod:`decm_mj.simulation.batch_loop`) where it can, the others as
``decm-mj run`` flies them, and returns one :class:`~decm_mj.experiments.flight.RunResult`
each.

A flight is resolved once (:func:`~decm_mj.experiments.resolve.resolve`) and set up as
:func:`~decm_mj.experiments.flight.fly` sets it up (:func:`~decm_mj.experiments.flight.
set_up`: plan, first-sample checks, controller, the simulation's configuration for the
task's scene); the batch replaces only the closed loop, and the result is finished by the
same :func:`~decm_mj.experiments.flight.finish`. :func:`batch_obstacle` says, from the
resolved flight alone (nothing built), why it cannot be batched (None: it can);
:func:`fly_set_up` groups set-up flights by batch layout into batches and flies them on
``threads`` threads (one MuJoCo batch each). A batched flight's rollout and summary are
those of ``run_flight`` except the timing fields (:data:`TIMING_FIELDS`) and a gust's force
(:mod:`decm_mj.simulation.batch_fields`).

Batch size and threads are options of this executor, not run settings: they never enter a
flight's settings or its address.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from decm_mj.experiments.budget import ResourceLimits
from decm_mj.experiments.flight import (
    DEFAULT_LIMITS,
    FlightSetup,
    RunResult,
    closed_loop,
    finish,
    fly,
    scene_options,
    set_up,
)
from decm_mj.experiments.resolve import Flight, resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.simulation import batch_loop
from decm_mj.simulation.batch_loop import BatchItem

#: Summary fields that measure time, not the flight: a batched flight's differ from
#: ``run_flight``'s (its share of the batch's wall time; the compiled step's own time).
TIMING_FIELDS = ("wall_time_s", "realtime_factor", "controller_median_us",
                 "controller_p99_us", "geodesic_median_us", "geodesic_p99_us",
                 "hot_path_warmup_s")
#: Default flights per batch and threads (one MuJoCo batch per thread) of :func:`fly_batch`.
DEFAULT_BATCH_SIZE = 32
DEFAULT_THREADS = 2


def _simulation(flight: Flight):
    """(SimulationConfig, SimulationOptions) of the flight in its task's scene (the duration
    is not known before the plan; it does not decide whether the flight can be batched)."""
    config, options = flight.simulation(flight.settings.duration or 1.0)
    options, config = scene_options(flight.task, options, config)
    return config, options


def batch_obstacle(flight: Flight) -> str | None:
    """Why a resolved flight cannot be batched (one sentence), None when it can: from its
    controller's declaration (a plugin's, or one without a compiled step) and its
    simulation (backend, crash test, progress bar, disturbance field). Nothing is planned or
    built; a flight that passes is checked again on its built controller
    (:func:`decm_mj.simulation.batch_loop.batch_obstacle`) before it is batched."""
    declared = flight.controller
    if declared.user_context:
        return "a plugin controller flies in the unbatched loop"
    if not declared.compiled_step:
        return (f"controller {declared.name!r}: its step is not one compiled call (it "
                "flies in the unbatched loop)")
    return batch_loop.simulation_obstacle(*_simulation(flight))


def batch_group(flight: Flight) -> tuple:
    """A key of flights that can share a batch, from the resolved flight alone: the batch
    layout (scene, clocks, motor lag, contacts), the metric file and the learned model's
    file. :func:`fly_set_up` groups again on the built controllers (the exact key)."""
    config, options = _simulation(flight)
    metric, learned = flight.metric_file, flight.learned_file
    return (batch_loop.layout_key(config, options),
            None if metric is None else str(metric.path),
            None if learned is None else str(learned.path))


def _group_key(setup: FlightSetup) -> tuple:
    """Set-up flights with equal keys share a batch: the layout (scene, clocks, motor lag),
    the metric file and the geodesic discretization, the learned model's weights."""
    c = setup.controller
    learned = c.learned_model
    metric = setup.flight.metric_file
    return (batch_loop.layout_key(setup.config, setup.options), c.solver.coef.shape,
            c._step.fbuf.shape, None if metric is None else str(metric.path),
            None if learned is None else learned.fingerprint())


#: Batch layouts whose compiled kernels this process has run (warm_up's role for batches).
_WARM: set[tuple] = set()
_WARM_LOCK = threading.Lock()


def _warm(setups: Sequence[FlightSetup]) -> float | None:
    """Fly the first flight of a group for two control samples in a batch of its own (a
    fresh controller of its declaration), so that the batch kernels are compiled or loaded
    from numba's cache before the timed batches; once per process and kind of flight.
    Returns the time, or None."""
    from decm_mj.experiments.flight import build_context

    f = setups[0]
    c = f.controller
    key = (c.name, c.learned_model is not None, c._predicting, f.config.delay_steps > 0,
           f.config.motor_tau > 0)
    with _WARM_LOCK:
        if key in _WARM:
            return None
        tic = time.perf_counter()
        short = replace(f.config, duration=2 * f.config.control_dt, log_dt=f.config.control_dt)
        fresh = f.flight.controller.build(build_context(f.flight, f.plan))
        batch_loop.fly_simulations([BatchItem(fresh, short, f.options, f.x0, f.t0)])
        _WARM.add(key)
        return time.perf_counter() - tic


def fly_group(setups: Sequence[FlightSetup], *, numba_threads: int = 1) -> list[RunResult]:
    """Fly set-up flights that share a batch layout as ONE batch; one RunResult each, in
    order (finished as :func:`~decm_mj.experiments.flight.fly` finishes a flight; the
    warm-up time on the first)."""
    warmup = _warm(setups)
    outcomes = batch_loop.fly_simulations(
        [BatchItem(s.controller, s.config, s.options, s.x0, s.t0) for s in setups],
        threads=numba_threads)
    return [finish(replace(s, warmup_s=warmup if i == 0 else None), o.rollout, o.error)
            for i, (s, o) in enumerate(zip(setups, outcomes, strict=True))]


def even_chunks(members: list, batch_size: int, parts: int) -> list[list]:
    """``members`` cut in order into chunks of at most ``batch_size``, as many as a multiple
    of ``parts`` (when there are members enough), of even sizes: no thread (or worker) idles
    while another flies two."""
    if not members:
        return []
    n_chunks = -(-len(members) // batch_size)
    n_chunks = min(len(members), -(-n_chunks // parts) * parts)
    size = -(-len(members) // n_chunks)
    return [members[j:j + size] for j in range(0, len(members), size)]


def check_batch_options(batch_size, threads) -> None:
    """ValueError naming a batch size or thread count that is not a whole number >= 1."""
    for name, value in (("batch_size", batch_size), ("threads", threads)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")


def fly_set_up(setups: Sequence[FlightSetup], *, batch_size: int = DEFAULT_BATCH_SIZE,
               threads: int = DEFAULT_THREADS, numba_threads: int = 1) -> list[RunResult]:
    """Fly set-up flights (:func:`~decm_mj.experiments.flight.set_up`) and return one
    RunResult each, in order: those whose built controller the batch accepts in batches
    of at most ``batch_size`` flights of one layout, ``threads`` batches at a time (each on
    its own thread: the compiled control steps and MuJoCo's batch release the GIL;
    ``numba_threads`` threads inside each batch's control step), the others through
    the unbatched loop one by one
    (:func:`~decm_mj.experiments.flight.closed_loop`)."""
    check_batch_options(batch_size, threads)
    results: list[RunResult | None] = [None] * len(setups)
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(setups):
        if batch_loop.batch_obstacle(s.controller, s.config, s.options) is None:
            groups.setdefault(_group_key(s), []).append(i)
        else:
            results[i] = closed_loop(s)
    chunks = [c for members in groups.values()
              for c in even_chunks(members, batch_size, threads)]

    def fly_chunk(chunk: list[int]) -> None:
        for i, r in zip(chunk, fly_group([setups[i] for i in chunk],
                                         numba_threads=numba_threads), strict=True):
            results[i] = r

    if threads == 1 or len(chunks) <= 1:
        for chunk in chunks:
            fly_chunk(chunk)
    else:
        with ThreadPoolExecutor(min(threads, len(chunks))) as pool:
            for future in [pool.submit(fly_chunk, chunk) for chunk in chunks]:
                future.result()
    return results  # type: ignore[return-value]


def fly_batch(flights: Sequence[Flight | RunSettings], *,
              batch_size: int = DEFAULT_BATCH_SIZE, threads: int = DEFAULT_THREADS,
              numba_threads: int = 1,
              limits: ResourceLimits | None = DEFAULT_LIMITS) -> list[RunResult]:
    """Fly every flight (RunSettings are resolved first) and return one RunResult each, in
    order: the flights :func:`batch_obstacle` accepts set up once and flown by
    :func:`fly_set_up`, the others one by one through
    :func:`~decm_mj.experiments.flight.fly`; ``limits``: each flight's estimated memory and
    compute (None: not checked). A flight whose user code raised has its exception in
    ``RunResult.error`` (the partial rollout kept), as run_flight reports it."""
    check_batch_options(batch_size, threads)
    resolved = [f if isinstance(f, Flight) else resolve(f) for f in flights]
    results: list[RunResult | None] = [None] * len(resolved)
    batched = []
    for i, f in enumerate(resolved):
        if batch_obstacle(f) is None:
            batched.append(i)
        else:
            results[i] = fly(f, limits)
    setups = [set_up(resolved[i], limits, warm=False) for i in batched]
    for i, r in zip(batched, fly_set_up(setups, batch_size=batch_size, threads=threads,
                                        numba_threads=numba_threads), strict=True):
        results[i] = r
    return results  # type: ignore[return-value]


__all__ = ["DEFAULT_BATCH_SIZE", "DEFAULT_THREADS", "TIMING_FIELDS", "batch_group",
           "batch_obstacle", "check_batch_options", "even_chunks", "fly_batch", "fly_group",
           "fly_set_up"]
