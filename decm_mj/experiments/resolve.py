"""A flight resolved once: :func:`resolve` turns :class:`RunSettings` (plain data) into a
:class:`Flight`, and everything that flies, plans, addresses or checks a flight takes it.

Resolving names every thing a flight is made of, once: the task (a built-in, a task file or
a task plugin), the controller's declaration (a built-in or a plugin), the disturbance field
(built with the run's options, sign, scale and seed), the metric and learned-model files,
the plugins' provenance and the :class:`PlanRequest` (the one statement of a plan's
identity). It also makes the checks that need those (a setting that does not apply to the
controller, a field's rejected option), so a bad flight is one ValueError before anything is
planned or flown. It stays cheap (it runs on every point of a campaign's grid): files are
named, not read; the metric and the learned model are loaded on first use and kept
(:class:`Artifact`); no plan is made. The plan and its reference come from the request
(:meth:`PlanRequest.make`), in the driver's preparation step or at the flight's start.

A Flight travels to a worker process as its settings and is resolved there again
(:meth:`Flight.__reduce__`): the worker reads its own copies of the files, and the store's
code-version check guards that both sides run the same code.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from decm_mj.experiments.settings import RunSettings
from decm_mj.fileio import sha256_file


class Artifact:
    """A file a flight reads: named when the flight is resolved (``name``: the setting's
    value, ``path``), loaded by ``load(name)`` on first use and then kept; its SHA-256 is
    computed once too."""

    def __init__(self, name: str, path: Path, load: Callable[[str], Any]) -> None:
        self.name, self.path, self._load = name, Path(path), load

    @cached_property
    def value(self):
        return self._load(self.name)

    @cached_property
    def sha256(self) -> str | None:
        return sha256_file(self.path)

    def __repr__(self) -> str:
        return f"Artifact({self.name!r}, {str(self.path)!r})"


@dataclass(frozen=True)
class Plan:
    """A plan made (or loaded) for a :class:`PlanRequest`: the planner's result, its cache
    key, whether it came from the cache, and the reference the flight tracks."""

    result: Any
    key: str
    hit: bool
    reference: Any
    reference_hit: bool


@dataclass(frozen=True)
class PlanRequest:
    """What a flight's plan and reference are made from, stated once: the ``task`` setting,
    the ``learning`` setting, the planner's ``margin`` and ``state_margin`` and the
    ``reference`` kind (:attr:`identity`; two flights with equal identities fly the same
    plan). ``spec`` is the resolved task and ``learned`` the learned-model file (shared with
    the flight, loaded once)."""

    task: str
    learning: str
    margin: str | float
    state_margin: float
    reference: str
    spec: Any = field(compare=False, repr=False)
    learned: Artifact | None = field(compare=False, repr=False)

    @property
    def identity(self) -> tuple:
        return (self.task, self.learning, self.margin, self.state_margin, self.reference)

    @property
    def learned_model(self):
        return None if self.learned is None else self.learned.value

    def planner_model(self):
        """The planner's disturbance model (:func:`planner_model`)."""
        return planner_model(self.learning, self.learned)

    def planner_settings(self):
        """The default planner settings with this clearance margin and, when nonzero, this
        share of the state bounds' intervals kept free (0 leaves the settings, and so the
        plan's cache key, as they were); the task's horizon bounds or guess waypoint where
        they differ from the defaults."""
        from decm_mj.planning.cache import for_task
        from decm_mj.planning.planner import PlannerSettings

        s = (PlannerSettings(margin=self.margin) if not self.state_margin
             else PlannerSettings(margin=self.margin, state_margin=self.state_margin))
        return for_task(s, self.spec)

    def cached_files(self) -> list[Path]:
        """The cached files of this request that exist (looked up without planning or
        integrating anything): the plan's, and its consistent reference's when the request
        flies one."""
        from decm_mj.planning.cache import default_cache, load_plan, plan_key
        from decm_mj.planning.consistent import find_reference, reference_key

        spec, cache = self.spec, default_cache()
        path = cache.find(plan_key(spec.planned_start, spec.target, self.planner_model(),
                                   self.planner_settings(), obstacles=spec.obstacles))
        if path is None or self.reference != "consistent":
            return [] if path is None else [path]
        trajectory = load_plan(path)[0].trajectory
        reference = find_reference(reference_key(trajectory, self.learned_model),
                                   cache.read_dirs)
        return [path] if reference is None else [path, reference]

    def is_cached(self) -> bool:
        """Whether everything this request makes is in the cache already."""
        return len(self.cached_files()) == (2 if self.reference == "consistent" else 1)

    def make(self, *, interrupted: Callable[[], bool] | None = None) -> Plan:
        """The plan (from the cache, or planned and cached) and the reference the flight
        tracks (:func:`decm_mj.planning.consistent.flight_reference`; a consistent reference
        is cached beside the plan). ``interrupted``: Ctrl-C stops a plan at once."""
        from decm_mj.planning.cache import cached_plan
        from decm_mj.planning.consistent import consistent_reference, flight_reference

        result, key, hit = cached_plan(self.spec, self.planner_model(), self.planner_settings(),
                                       interrupted=interrupted)
        if self.reference == "consistent":
            reference, reference_hit = consistent_reference(result.trajectory,
                                                            self.learned_model)
        else:
            reference = flight_reference(result.trajectory, self.reference, self.learned_model)
            reference_hit = True
        return Plan(result, key, bool(hit), reference, bool(reference_hit))

    def __reduce__(self):  # to a worker: the settings it is made of, resolved there
        return (plan_request, self.identity)


@dataclass(frozen=True, eq=False)
class Flight:
    """One flight resolved (:func:`resolve`): its ``settings``, its ``task`` (TaskSpec), its
    controller's declaration (``controller``, a ControllerSpec), its ``disturbance`` field,
    its plugins' provenance (``plugins``: {kind: PluginSource dict} of those not built in),
    its metric file (``metric_file``: None for a controller without a metric), its
    learned-model file (``learned_file``: None without learning) and its ``plan_request``."""

    settings: RunSettings
    task: Any
    controller: Any
    disturbance: Any
    disturbance_source: Any
    plugins: Mapping[str, dict]
    metric_file: Artifact | None
    learned_file: Artifact | None
    plan_request: PlanRequest

    @property
    def metric(self):
        """The contraction metric (loaded on first use; None for a controller without one)."""
        return None if self.metric_file is None else self.metric_file.value

    @property
    def learned_model(self):
        """The learned model (loaded on first use; None without learning)."""
        return None if self.learned_file is None else self.learned_file.value

    def simulation(self, duration: float):
        """(SimulationConfig, SimulationOptions) of this flight, ``duration`` s long: the
        clocks and plant options (estimator_dt for a controller whose estimator runs at it)
        and the inputs (the disturbance field, the seed, the progress bar, the
        certificate's floor)."""
        from decm_mj.simulation.certificate import CertificateSettings
        from decm_mj.simulation.config import SimulationConfig, SimulationOptions
        from decm_mj.simulation.mjcf import PlantMismatch

        s = self.settings
        config = SimulationConfig(
            duration=duration, sim_dt=s.sim_dt, control_dt=s.control_dt, log_dt=s.log_dt,
            estimator_dt=s.estimator_dt if self.controller.uses_estimator else None,
            delay=s.delay_ms * 1e-3, backend=s.backend, start_noise=s.start_noise,
            measurement_noise=s.measurement_noise, mismatch=s.mismatch or PlantMismatch(),
            motor_tau=s.motor_tau)
        options = SimulationOptions(
            disturbance=self.disturbance, seed=s.seed, progress=s.progress,
            certificate=CertificateSettings(floor_m=s.certificate_floor_m))
        return config, options

    def __reduce__(self):  # to a worker: its settings, resolved there (module docstring)
        return (resolve, (self.settings,))


def _task(name: str):
    """(TaskSpec, PluginSource) of a ``task`` setting; PluginError naming the valid tasks."""
    from decm_mj.plugins import PluginError
    from decm_mj.task_files import TASKS, resolve_task

    try:
        return resolve_task(name)
    except PluginError as exc:
        if not str(exc).startswith("unknown task"):
            raise
        raise PluginError(f"unknown task {name!r}; valid tasks: {', '.join(TASKS.names())}, "
                          "the path of a TOML task file or module:attribute") from None


def check_controller_settings(settings: RunSettings, controller) -> None:
    """ValueError for a setting given to a controller it does not apply to (from the
    controller's declaration), an assumed delay or motor lag without a predictor, the
    supervisor with a predictor, and controller options for a controller that is not a
    plugin's factory."""
    from decm_mj.controllers.registry import controllers_where
    from decm_mj.experiments.setting_kinds import plain

    defaults = RunSettings.__dataclass_fields__
    for name in ("law", "predictor", "assumed_delay_ms", "assumed_motor_tau"):
        value = getattr(settings, name)
        if not controller.applies(name) and value != defaults[name].default:
            raise ValueError(f"{name} {value!r} applies to "
                             f"{', '.join(controllers_where(name))} only, not to "
                             f"{settings.controller}")
    if settings.assumed_delay_ms is not None and settings.predictor == "none":
        raise ValueError(f"assumed delay {plain(settings.assumed_delay_ms)} ms applies with a "
                         "predictor only (predictor 'model')")
    if settings.assumed_motor_tau and settings.predictor == "none":
        raise ValueError(f"assumed motor tau {plain(settings.assumed_motor_tau)} s applies "
                         "with a predictor only (predictor 'model')")
    if settings.supervisor == "on" and settings.predictor != "none":
        raise ValueError(f"supervisor on flies without predictor feedback: its recovery "
                         f"law models no delay (got predictor {settings.predictor!r})")
    if settings.controller_options and not controller.user_context:
        raise ValueError(f"controller options {dict(settings.controller_options)} apply to a "
                         f"plugin controller's factory, not to {settings.controller}")


def planner_model(learning: str, learned: Artifact | None = None):
    """The planner's disturbance model of a ``learning`` setting (None without learning):
    the learned model (``learned``: its file, loaded once; else the setting's file) under a
    name whose fingerprint (name plus a hash of the weights) keys the cached plan."""
    learned = _learned_file(learning) if learned is None else learned
    if learned is None:
        return None
    from decm_mj.learning import LEARNING_CASES
    from decm_mj.planning.model import as_network_model

    model = learned.value
    name = learning if learning in LEARNING_CASES else model.meta.get("name") or "custom"
    return as_network_model(model, name=f"learned-{name}")


def _learned_file(learning: str) -> Artifact | None:
    from decm_mj.learning import load_learned_model, resolve_learning_path

    path = resolve_learning_path(learning)
    return None if path is None else Artifact(learning, path, load_learned_model)


def _metric_file(metric: str, used: bool) -> Artifact | None:
    from decm_mj.ccm.metric import load_metric, resolve_metric_path

    path = resolve_metric_path(metric)  # an unknown name: ValueError, for every controller
    return Artifact(str(path), path, load_metric) if used else None


def resolve(settings: RunSettings) -> Flight:
    """The :class:`Flight` of ``settings`` (module docstring); ValueError (a PluginError for
    a plugin) naming the bad value, before anything is planned or flown; its ``setting``
    attribute names the setting whose value could not be resolved."""
    from decm_mj.controllers.registry import resolve_controller
    from decm_mj.dynamics.catalog import make_disturbance
    from decm_mj.plugins import BUILT_IN

    if not isinstance(settings, RunSettings):
        raise TypeError(f"resolve takes RunSettings, got {type(settings).__name__}")
    s = settings
    with _naming("task"):
        task, task_source = _task(s.task)
    with _naming("controller"):
        controller, controller_source = resolve_controller(s.controller)
    check_controller_settings(s, controller)
    with _naming("disturbance"):
        disturbance, disturbance_source = make_disturbance(
            s.disturbance, s.disturbance_options, sign=s.disturbance_sign,
            scale=s.disturbance_scale, seed=s.seed)
    found = {"controller": controller_source, "disturbance": disturbance_source,
             "task": task_source}
    plugins = {kind: source.to_dict() for kind, source in found.items()
               if source is not None and source.origin != BUILT_IN}
    with _naming("learning"):
        learned = _learned_file(s.learning)
    with _naming("metric"):
        metric = _metric_file(s.metric, controller.uses_metric)
    request = PlanRequest(s.task, s.learning, s.margin, s.state_margin, s.reference, task,
                          learned)
    return Flight(s, task, controller, disturbance, disturbance_source, plugins, metric,
                  learned, request)


@contextmanager
def _naming(setting: str):
    """A ValueError raised while resolving ``setting`` carries its name (``exc.setting``):
    the command line names the flag, a SPEC the flight."""
    try:
        yield
    except ValueError as exc:
        if getattr(exc, "setting", None) is None:
            exc.setting = setting
        raise


def plan_request(task: str, learning: str, margin, state_margin: float,
                 reference: str) -> PlanRequest:
    """The PlanRequest of a plan identity (a worker's copy of the driver's request)."""
    return resolve(RunSettings(task=task, learning=learning, margin=margin,
                               state_margin=state_margin, reference=reference)).plan_request


__all__ = ["Artifact", "Flight", "Plan", "PlanRequest", "check_controller_settings",
           "plan_request", "planner_model", "resolve"]
