"""Many flights at once: :func:`fly_batch` flies resolved flights through the batched closed
loop (:mod:`decm_mj.simulation.batch_loop`) where it can, the others as ``decm-mj run``
flies them, and returns one :class:`~decm_mj.experiments.flight.RunResult` each.

:func:`resolve_flight` does what :func:`~decm_mj.experiments.flight.run_flight` does before
the simulation (the task, the metric, the learned model, the cached plan, the controller,
the simulation's configuration and options for the task's scene); :func:`batch_obstacle`
says why a resolved flight cannot be batched (None: it can); :func:`fly_batch` groups the
batchable flights by scene and clocks into batches of ``batch_size`` flights, flies the
batches on ``threads`` threads (one MuJoCo batch each), and finishes every flight as
``run_flight`` does (the controller's summary fields, the plan conditions). A batched
flight's rollout and summary are those of ``run_flight`` except the timing fields
(:data:`TIMING_FIELDS`) and a gust's force (:mod:`decm_mj.simulation.batch_fields`).

Batch size and threads are options of this executor, not run settings: they never enter a
flight's settings or its address.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from decm_mj.experiments.flight import (
    RunResult,
    flight_context,
    run_flight,
    scene_options,
)
from decm_mj.experiments.settings import RunSettings
from decm_mj.fileio import git_commit, sha256_file
from decm_mj.simulation import batch_loop
from decm_mj.simulation.batch_loop import BatchItem
from decm_mj.simulation.config import SimulationConfig, SimulationOptions
from decm_mj.version import __version__

#: Summary fields that measure time, not the flight: a batched flight's differ from
#: ``run_flight``'s (its share of the batch's wall time; the compiled step's own time).
TIMING_FIELDS = ("wall_time_s", "realtime_factor", "controller_median_us",
                 "controller_p99_us", "geodesic_median_us", "geodesic_p99_us",
                 "hot_path_warmup_s")
#: Default flights per batch and threads (one MuJoCo batch per thread).
DEFAULT_BATCH_SIZE = 32
DEFAULT_THREADS = 2


@dataclass
class ResolvedFlight:
    """What :func:`~decm_mj.experiments.flight.run_flight` resolves before flying: the
    settings, the task spec, the controller's declaration, the build context (metric,
    reference, learned model), the controller, the simulation's configuration and options,
    the start state and time, and the artifacts' paths, plan and plan key."""

    settings: RunSettings
    spec: object
    declared: object
    context: object
    controller: object
    config: SimulationConfig
    options: SimulationOptions
    x0: np.ndarray
    t0: float
    metric_path: object
    model_path: object
    plan: object
    plan_key: str


def resolve_flight(settings: RunSettings) -> ResolvedFlight:
    """Resolve one flight as run_flight does (a bad metric or learned-model file raises its
    ValueError here)."""
    spec, declared, context, (metric_path, model_path, plan, plan_key) = flight_context(
        settings)
    reference = context.reference
    controller = declared.build(context)
    duration = settings.duration if settings.duration is not None else (
        reference.t_final - reference.t0)
    config, options = settings.simulation(duration)
    options, config = scene_options(spec, options, config)
    return ResolvedFlight(settings, spec, declared, context, controller, config, options,
                          spec.state(spec.actual_start), float(reference.t0), metric_path,
                          model_path, plan, plan_key)


def batch_obstacle(flight: ResolvedFlight) -> str | None:
    """Why a resolved flight cannot be batched (one sentence), None when it can."""
    if flight.declared.user_context:
        return "a plugin controller flies in the unbatched loop"
    return batch_loop.batch_obstacle(flight.controller, flight.config, flight.options)


def _group_key(flight: ResolvedFlight) -> tuple:
    """Flights with equal keys share a batch: the layout (scene, clocks, motor lag), the
    metric file and the geodesic discretization, the learned model's weights."""
    c = flight.controller
    learned = c.learned_model
    return (batch_loop.layout_key(flight.config, flight.options), c.solver.coef.shape,
            c._step.fbuf.shape, str(flight.metric_path),
            None if learned is None else learned.fingerprint())


def _provenance(flight: ResolvedFlight) -> dict:
    """run_flight's provenance block."""
    return {
        "package_version": __version__,
        "git_commit": git_commit(),
        "metric_file": None if flight.metric_path is None else str(flight.metric_path),
        "metric_sha256": sha256_file(flight.metric_path),
        "learned_model_file": None if flight.model_path is None else str(flight.model_path),
        "learned_model_sha256": sha256_file(flight.model_path),
        "plan_key": flight.plan_key,
        "plugins": flight.settings.plugin_sources(),
        "python": sys.version.split()[0],
    }


def finish_flight(flight: ResolvedFlight, rollout, error: BaseException | None,
                  warmup_s: float | None = None) -> RunResult:
    """The RunResult of a flown flight, finished as run_flight finishes it: the
    controller's summary fields, the warm-up time and the plan conditions."""
    settings, metric = flight.settings, flight.context.metric
    rollout.summary.update(flight.declared.summary_fields(flight.controller, settings))
    rollout.summary["hot_path_warmup_s"] = warmup_s
    block = rollout.summary.get("certificate")
    if isinstance(block, dict) and metric is not None:
        from decm_mj.controllers.builders import estimator_settings
        from decm_mj.experiments.plan_conditions import plan_conditions

        block["plan_conditions"] = plan_conditions(
            flight.plan, rollout.summary["start_state"], metric, flight.context.learned_model,
            estimator_settings(settings), (str(flight.metric_path),
                                           sha256_file(flight.metric_path)),
            (settings.learning, sha256_file(flight.model_path)))
    return RunResult(settings, rollout, flight.plan, metric, _provenance(flight), error)


#: Batch layouts whose compiled kernels this process has run (warm_up's role for batches).
_WARM: set[tuple] = set()
_WARM_LOCK = threading.Lock()


def _warm(flights: Sequence[ResolvedFlight]) -> float | None:
    """Fly the first flight of a group for two control samples in a batch of its own, so
    that the batch kernels are compiled or loaded from numba's cache before the timed
    batches; once per process and kind of flight. Returns the time, or None."""
    f = flights[0]
    c = f.controller
    key = (c.name, c.learned_model is not None, c._predicting, f.config.delay_steps > 0,
           f.config.motor_tau > 0)
    with _WARM_LOCK:
        if key in _WARM:
            return None
        tic = time.perf_counter()
        from dataclasses import replace

        short = replace(f.config, duration=2 * f.config.control_dt, log_dt=f.config.control_dt)
        batch_loop.fly_simulations([BatchItem(f.declared.build(f.context), short, f.options,
                                              f.x0, f.t0)])
        _WARM.add(key)
        return time.perf_counter() - tic


def fly_group(flights: Sequence[ResolvedFlight], *, numba_threads: int = 1
              ) -> list[RunResult]:
    """Fly flights that share a batch layout as ONE batch; one RunResult each, in order."""
    warmup = _warm(flights)
    outcomes = batch_loop.fly_simulations(
        [BatchItem(f.controller, f.config, f.options, f.x0, f.t0) for f in flights],
        threads=numba_threads)
    return [finish_flight(f, o.rollout, o.error, warmup if i == 0 else None)
            for i, (f, o) in enumerate(zip(flights, outcomes, strict=True))]


def fly_batch(flights: Sequence[ResolvedFlight | RunSettings], *,
              batch_size: int = DEFAULT_BATCH_SIZE, threads: int = DEFAULT_THREADS,
              numba_threads: int = 1) -> list[RunResult]:
    """Fly every flight (RunSettings are resolved first) and return one RunResult each, in
    order: the batchable ones in batches of at most ``batch_size`` flights of one layout,
    ``threads`` batches at a time (each on its own thread: the compiled control steps and
    MuJoCo's batch release the GIL; ``numba_threads`` threads inside each batch's control
    step), the others one by one through run_flight. A flight whose user code raised has
    its exception in ``RunResult.error`` (the partial rollout kept), as run_flight reports
    it."""
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise ValueError(f"batch_size must be a whole number >= 1, got {batch_size!r}")
    if not (isinstance(threads, int) and threads >= 1):
        raise ValueError(f"threads must be a whole number >= 1, got {threads!r}")
    resolved = [f if isinstance(f, ResolvedFlight) else resolve_flight(f) for f in flights]
    results: list[RunResult | None] = [None] * len(resolved)
    groups: dict[tuple, list[int]] = {}
    for i, f in enumerate(resolved):
        if batch_obstacle(f) is None:
            groups.setdefault(_group_key(f), []).append(i)
        else:
            results[i] = _unbatched(f)
    chunks = []
    for members in groups.values():
        # at most batch_size flights each, as many chunks as a multiple of the threads (when
        # there are flights enough), even sizes: no thread idles while another flies two
        n_chunks = -(-len(members) // batch_size)
        n_chunks = min(len(members), -(-n_chunks // threads) * threads)
        size = -(-len(members) // n_chunks)
        chunks += [members[j:j + size] for j in range(0, len(members), size)]

    def fly(chunk: list[int]) -> None:
        for i, r in zip(chunk, fly_group([resolved[i] for i in chunk],
                                         numba_threads=numba_threads), strict=True):
            results[i] = r

    if threads == 1 or len(chunks) == 1:
        for chunk in chunks:
            fly(chunk)
    else:
        with ThreadPoolExecutor(min(threads, len(chunks))) as pool:
            for future in [pool.submit(fly, chunk) for chunk in chunks]:
                future.result()
    return results  # type: ignore[return-value]


def _unbatched(flight: ResolvedFlight) -> RunResult:
    """Today's path for a flight the batch does not fly."""
    return run_flight(flight.settings)


__all__ = ["DEFAULT_BATCH_SIZE", "DEFAULT_THREADS", "TIMING_FIELDS", "ResolvedFlight",
           "batch_obstacle", "finish_flight", "fly_batch", "fly_group", "resolve_flight"]
