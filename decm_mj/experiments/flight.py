"""One flight end to end: its plan, its controller, the closed loop.

:func:`fly` takes a resolved :class:`~decm_mj.experiments.resolve.Flight` and returns a
:class:`RunResult`; ``run_flight(RunSettings(...))`` is ``fly(resolve(settings))``, the
Python face of ``decm-mj run``. The files of docs/run-contract.md are the flight folder's
(:mod:`decm_mj.experiments.flight_files`), its ``summary.json``
:mod:`decm_mj.experiments.flight_summary`. A run that fails part-way (a verdict other than
"ok": docs/run-contract.md, *How a flight ends*) still returns everything it computed, and
so does a run that raised inside user code (``error`` set).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from decm_mj.controllers.registry import BuildContext
from decm_mj.experiments.budget import ResourceLimits, check_flight
from decm_mj.experiments.resolve import Flight, Plan, resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.fileio import git_commit
from decm_mj.simulation.rollout import Rollout
from decm_mj.version import __version__


@dataclass
class RunResult:
    """The outcome of :func:`fly`: the flight, the rollout (with its summary), the plan flown
    (a :class:`~decm_mj.experiments.resolve.Plan`: the planner's result and the reference
    tracked), the provenance and a user-code error (or None)."""

    flight: Flight
    rollout: Rollout
    plan_made: Plan
    provenance: dict = field(default_factory=dict)
    error: BaseException | None = None

    @property
    def settings(self) -> RunSettings:
        return self.flight.settings

    @property
    def plan(self):
        """The planner's result (a PlanResult)."""
        return self.plan_made.result

    @property
    def reference(self):
        """The reference flown (``settings.reference``: a ConsistentReference, or the plan
        held at the goal)."""
        return self.plan_made.reference

    @property
    def metric(self):
        return self.flight.metric

    @property
    def summary(self) -> dict:
        return self.rollout.summary


def scene_options(spec, options, config):
    """The simulation's options and configuration for the task's scene: a task with its own
    obstacles flies in its generated MJCF scene (validated against them) and its arena."""
    from dataclasses import replace

    from decm_mj.params import DEFAULT_ARENA_BOX
    from decm_mj.simulation.mjcf import scene_for
    from decm_mj.simulation.verdicts import Arena

    if spec.is_reference_scene:
        return options, config
    options = replace(options, model_path=scene_for(spec), obstacles=tuple(spec.obstacles))
    if tuple(spec.arena) != DEFAULT_ARENA_BOX:
        config = replace(config, arena=Arena(*spec.arena))
    return options, config


#: Seconds after which the warm-up is taken to be compiling (and says so on the terminal).
COMPILE_NOTICE_AFTER_S = 1.0
#: The controller variants whose hot path this process has already run (see warm_up).
_WARM: set[tuple] = set()


def warm_up(flight: Flight, build, reference) -> float | None:
    """Run a throwaway controller from ``build()`` for two control samples, so that the numba
    kernels of its hot path are compiled (first run after installing or changing the code,
    about a minute) or loaded from numba's on-disk cache (milliseconds) before the flight:
    the flight's wall time, progress-bar ETA and real-time factor then exclude compilation.

    Once per process and controller variant. Returns the warm-up's wall time (s), None when
    the variant was already warm. With ``settings.progress``, a warm-up that takes longer
    than :data:`COMPILE_NOTICE_AFTER_S` says on stderr that it compiles, and how long it took.
    """
    import threading

    from decm_mj.simulation.config import SimulationConfig, SimulationOptions
    from decm_mj.simulation.loop import run_simulation

    settings = flight.settings
    key = (settings.controller, settings.learning != "none", settings.filter_kf is None,
           settings.delay_ms > 0, settings.backend, settings.predictor)
    if key in _WARM:
        return None
    noticed = threading.Event()

    def notice() -> None:
        noticed.set()
        print("compiling the control hot path (numba), once: later runs load it from the "
              "cache ...", file=sys.stderr, flush=True)

    timer = threading.Timer(COMPILE_NOTICE_AFTER_S, notice) if settings.progress else None
    tic = time.perf_counter()
    if timer is not None:
        timer.start()
    try:
        config = SimulationConfig(duration=2 * settings.control_dt, sim_dt=settings.sim_dt,
                                  control_dt=settings.control_dt, log_dt=settings.control_dt,
                                  backend=settings.backend)
        run_simulation(build(), config, SimulationOptions(disturbance=flight.disturbance),
                       x0=flight.task.state(flight.task.actual_start), t0=float(reference.t0))
    finally:
        if timer is not None:
            timer.cancel()
    elapsed = time.perf_counter() - tic
    _WARM.add(key)
    if noticed.is_set():
        print(f"compiled in {elapsed:.1f} s (not counted in the flight's wall time)",
              file=sys.stderr, flush=True)
    return elapsed


def build_context(flight: Flight, plan: Plan) -> BuildContext:
    """What the flight's controller is built from (its declaration's builder)."""
    return BuildContext(flight.settings, flight.metric, plan.reference, flight.learned_model,
                        flight.settings.builder_options(), flight.task)


def _plugin_name(kind: str, name: str, options) -> str:
    """How a message names a plugin: its kind, its name and the options it was given."""
    return f"{kind} {name!r}" + (f" with options {dict(options)}" if options else "")


def check_first_samples(flight: Flight, build, reference) -> None:
    """Before a flight, the first sample of its plugins on instances that will not fly: a
    controller that is not built in is built (``build()``), reset and asked for its first
    command at the reference's start time and the task's actual start; a disturbance field
    that is not built in is evaluated there. PluginError (one line, exit 2: nothing is
    flown or written) naming the plugin, the call, its own message and where it raised,
    for a reset or first command that raises or returns an unusable or non-finite output
    (:func:`decm_mj.controllers.plugin.check_first_sample`) and for a field that raises or
    returns a non-finite value (:func:`decm_mj.dynamics.catalog.check_field_at`)."""
    from decm_mj.controllers.plugin import check_first_sample
    from decm_mj.dynamics.catalog import check_field_at
    from decm_mj.plugins import PluginError

    s, spec = flight.settings, flight.task
    t0, x0 = float(reference.t0), spec.state(spec.actual_start)
    try:
        if "controller" in flight.plugins:
            check_first_sample(build(), _plugin_name("controller", s.controller,
                                                     s.controller_options),
                               t0, x0, s.control_dt)
        if "disturbance" in flight.plugins:
            check_field_at(flight.disturbance, _plugin_name("disturbance", s.disturbance,
                                                            s.disturbance_options), t0, x0)
    except PluginError as exc:
        raise PluginError(f"{exc}; nothing was flown") from exc.__cause__


def check_plugins(flight: Flight) -> None:
    """Build the flight's controller once without flying and try its plugins' first sample
    (:func:`check_first_samples`): a campaign's check of its plugins before any flight.
    PluginError for a factory that raises, rejects an option or returns no controller, and
    for a failing first sample."""
    from decm_mj.simulation.interrupt import interrupt_requested

    plan = flight.plan_request.make(interrupted=interrupt_requested)
    context = build_context(flight, plan)

    def build():
        return flight.controller.build(context)

    build()
    check_first_samples(flight, build, plan.reference)


#: The limits run_flight checks by default (decm_mj.experiments.budget).
DEFAULT_LIMITS = ResourceLimits()


def provenance(flight: Flight, plan: Plan) -> dict:
    """The summary's ``provenance`` block: the code, the files read (with their SHA-256),
    the plan's and the reference's cache keys, the plugins, the Python version."""
    metric, learned = flight.metric_file, flight.learned_file
    return {
        "package_version": __version__,
        "git_commit": git_commit(),
        "metric_file": None if metric is None else str(metric.path),
        "metric_sha256": None if metric is None else metric.sha256,
        "learned_model_file": None if learned is None else str(learned.path),
        "learned_model_sha256": None if learned is None else learned.sha256,
        "plan_key": plan.key,
        "reference_key": getattr(plan.reference, "key", None) or None,
        "plugins": dict(flight.plugins),
        "python": sys.version.split()[0],
    }


def _plan_conditions(flight: Flight, plan: Plan, start_state) -> dict:
    from decm_mj.controllers.builders import estimator_settings
    from decm_mj.experiments.plan_conditions import plan_conditions

    metric, learned = flight.metric_file, flight.learned_file
    return plan_conditions(
        plan.result, start_state, flight.metric, flight.learned_model,
        estimator_settings(flight.settings), (str(metric.path), metric.sha256),
        (flight.settings.learning, None if learned is None else learned.sha256))


@dataclass
class FlightSetup:
    """A flight ready for its closed loop (:func:`set_up`): the resolved ``flight``, its
    ``plan``, the ``controller`` built from its declaration, the simulation's ``config`` and
    ``options`` for the task's scene, the start ``x0`` at ``t0`` and the warm-up's wall time
    (s, None when none ran). What :func:`fly` and the batched loop
    (:mod:`decm_mj.experiments.batch_flights`) both fly."""

    flight: Flight
    plan: Plan
    controller: object
    config: object
    options: object
    x0: object
    t0: float
    warmup_s: float | None = None


def set_up(flight: Flight, limits: ResourceLimits | None = DEFAULT_LIMITS, *,
           plan: Plan | None = None, warm: bool = True) -> FlightSetup:
    """Everything before a flight's closed loop: check its estimated memory and compute
    against ``limits`` (:func:`decm_mj.experiments.budget.check_flight`; None: not checked,
    e.g. a store's flight, checked by its driver), make or load the plan (``plan``: one made
    already), try its plugins' first sample, warm the controller's hot path up (``warm``)
    and build the controller its declaration (:mod:`decm_mj.controllers.registry`)
    describes. A flight above the limits, a bad metric or learned-model file raises its
    ValueError before anything is planned or flown."""
    from decm_mj.simulation.interrupt import interrupt_requested

    if limits is not None:
        check_flight(flight, limits)
    flight.metric, flight.learned_model  # noqa: B018 (a bad file: its error before planning)
    # Ctrl-C stops a plan at once, also in the commands that defer it to the flight's samples
    plan = plan or flight.plan_request.make(interrupted=interrupt_requested)
    reference, declared, spec = plan.reference, flight.controller, flight.task
    context = build_context(flight, plan)

    def build():
        return declared.build(context)

    check_first_samples(flight, build, reference)
    # a user's controller has no numba hot path to compile
    warmup_s = None if declared.user_context or not warm else warm_up(flight, build,
                                                                        reference)
    controller = build()
    s = flight.settings
    duration = s.duration if s.duration is not None else reference.t_final - reference.t0
    config, options = flight.simulation(duration)
    options, config = scene_options(spec, options, config)
    return FlightSetup(flight, plan, controller, config, options,
                       spec.state(spec.actual_start), float(reference.t0), warmup_s)


def finish(setup: FlightSetup, rollout, error: BaseException | None = None) -> RunResult:
    """The RunResult of a flown flight: its rollout's summary completed with the
    controller's fields, the warm-up time and Theorem 1's plan conditions."""
    flight, plan = setup.flight, setup.plan
    rollout.summary.update(flight.controller.summary_fields(setup.controller,
                                                            flight.settings))
    rollout.summary["hot_path_warmup_s"] = setup.warmup_s
    block = rollout.summary.get("certificate")
    if isinstance(block, dict) and flight.metric is not None:
        block["plan_conditions"] = _plan_conditions(flight, plan,
                                                    rollout.summary["start_state"])
    return RunResult(flight, rollout, plan, provenance(flight, plan), error)


def closed_loop(setup: FlightSetup) -> RunResult:
    """Fly a set-up flight's closed loop (``run_simulation``) and finish it (:func:`finish`).
    An exception raised by user code inside the flight is kept in ``error`` with the
    partial rollout (an exception without one propagates)."""
    from decm_mj.simulation.loop import run_simulation

    error = None
    try:
        rollout = run_simulation(setup.controller, setup.config, setup.options, x0=setup.x0,
                                 t0=setup.t0)
    except Exception as exc:  # user code failed: keep the partial rollout
        rollout = getattr(exc, "partial_rollout", None)
        if rollout is None:
            raise
        error = exc
    return finish(setup, rollout, error)


def fly(flight: Flight, limits: ResourceLimits | None = DEFAULT_LIMITS, *,
        plan: Plan | None = None) -> RunResult:
    """Set the flight up (:func:`set_up`: limits, plan, controller), fly the task's closed
    loop and finish its summary (:func:`closed_loop`)."""
    return closed_loop(set_up(flight, limits, plan=plan))


def run_flight(settings: RunSettings, limits: ResourceLimits | None = DEFAULT_LIMITS
               ) -> RunResult:
    """:func:`fly` of ``resolve(settings)`` (a bad setting: its ValueError first)."""
    return fly(resolve(settings), limits)


__all__ = ["COMPILE_NOTICE_AFTER_S", "DEFAULT_LIMITS", "FlightSetup", "RunResult",
           "build_context", "check_first_samples", "check_plugins", "closed_loop", "finish",
           "fly", "provenance", "run_flight", "scene_options", "set_up", "warm_up"]
