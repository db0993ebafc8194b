"""One experiment end to end: plan (cached), controller, closed-loop flight, outputs.

``run_flight(RunSettings(...))`` is the Python face of ``decm-mj run``; it returns a
:class:`RunResult` and :func:`write_outputs` writes the files of docs/run-contract.md
(``summary.json``, ``rollout.npz``, ``recording.rrd``) into a directory. A run that fails
part-way (a verdict other than "ok": docs/run-contract.md, *How a flight ends*) still writes
everything it computed, and so does a run that raised inside user code (status "error";
the exception is re-raised after writing).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from decm_mj.ccm.metric import Metric, load_metric, resolve_metric_path
from decm_mj.controllers.registry import BuildContext, controller_spec
from decm_mj.experiments.settings import RunSettings
from decm_mj.fileio import git_commit, json_default, sha256_file
from decm_mj.learning import LEARNING_CASES, resolve_learning_path
from decm_mj.planning.reference import held_at_goal
from decm_mj.simulation.certificate import (
    CertificateSettings,
    certificate_events,
    certificate_trace,
    rollout_per_sample,
)
from decm_mj.simulation.rollout import Rollout
from decm_mj.version import __version__


@dataclass
class RunResult:
    """The outcome of :func:`run_flight`: the rollout (with its summary), the plan used,
    the planned path (N, 6) and the metric (None for LQR)."""

    settings: RunSettings
    rollout: Rollout
    plan: object
    metric: Metric | None
    provenance: dict = field(default_factory=dict)
    error: BaseException | None = None

    @property
    def summary(self) -> dict:
        return self.rollout.summary




def learned_models(learning: str):
    """(numpy model or None, planner model or None, artifact path or None) of a learning
    case name or a learned-model file path (see :func:`decm_mj.learning.load_learned_model`).
    The planner model's fingerprint (name plus a hash of the weights) keys the cached plan."""
    if learning == "none":
        return None, None, None
    from decm_mj.learning import load_learned_model
    from decm_mj.planning.model import as_network_model

    path = resolve_learning_path(learning)
    model = load_learned_model(learning)
    name = learning if learning in LEARNING_CASES else model.meta.get("name") or "custom"
    return model, as_network_model(model, name=f"learned-{name}"), path


def planner_settings(margin, state_margin: float = 0.0, task=None):
    """The planner settings of a run: the default settings with that clearance margin and,
    when nonzero, that share of the state bounds' intervals kept free (``state_margin``;
    0 leaves the settings, and so the plan's cache key, as they were); for a ``task``
    (TaskSpec) whose horizon bounds or guess waypoint differ from the defaults, the
    task's."""
    from decm_mj.planning.cache import for_task
    from decm_mj.planning.planner import PlannerSettings

    s = (PlannerSettings(margin=margin) if not state_margin
         else PlannerSettings(margin=margin, state_margin=state_margin))
    return s if task is None else for_task(s, task)


def flight_task(settings):
    """The TaskSpec of a run's ``task`` (a built-in name, a task file or a task plugin)."""
    from decm_mj.task_files import resolve_task

    return resolve_task(settings.task)[0]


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


def warm_up(settings: RunSettings, build, reference, x0) -> float | None:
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
        _, options = settings.simulation(2 * settings.control_dt)
        config = SimulationConfig(duration=2 * settings.control_dt, sim_dt=settings.sim_dt,
                                  control_dt=settings.control_dt, log_dt=settings.control_dt,
                                  backend=settings.backend)
        run_simulation(build(), config, SimulationOptions(disturbance=options.disturbance),
                       x0=x0, t0=float(reference.t0))
    finally:
        if timer is not None:
            timer.cancel()
    elapsed = time.perf_counter() - tic
    _WARM.add(key)
    if noticed.is_set():
        print(f"compiled in {elapsed:.1f} s (not counted in the flight's wall time)",
              file=sys.stderr, flush=True)
    return elapsed


def flight_context(settings: RunSettings):
    """(task spec, controller declaration, BuildContext, (metric path, learned-model path,
    plan, plan key)) of a flight: the metric and learned model loaded, the plan made or
    loaded from the cache."""
    from decm_mj.planning.cache import cached_plan

    spec = flight_task(settings)
    declared = settings_controller(settings)
    metric_path = resolve_metric_path(settings.metric) if declared.uses_metric else None
    metric = None if metric_path is None else load_metric(metric_path)
    learned, planner_model, model_path = learned_models(settings.learning)
    plan, plan_key, _ = cached_plan(spec, planner_model, planner_settings(
        settings.margin, settings.state_margin, spec))
    reference = held_at_goal(plan.trajectory, learned)
    context = BuildContext(settings, metric, reference, learned, settings.builder_options())
    return spec, declared, context, (metric_path, model_path, plan, plan_key)


def check_controller(settings: RunSettings):
    """Build the flight's controller once without flying (a campaign's check of its plugins
    before any flight); returns it. PluginError for a factory that raises, rejects an
    option or returns no controller."""
    _, declared, context, _ = flight_context(settings)
    return declared.build(context)


def run_flight(settings: RunSettings) -> RunResult:
    """Load the metric and the learned model, plan (or load the cached plan), build the
    controller its declaration (:mod:`decm_mj.controllers.registry`) describes and fly the
    task. A bad metric or learned-model file raises its ValueError before anything is
    planned or flown.

    An exception raised by user code inside the flight propagates with the partial rollout
    attached (``exc.partial_rollout``).
    """
    from decm_mj.simulation.loop import run_simulation

    spec, declared, context, (metric_path, model_path, plan, plan_key) = flight_context(
        settings)
    metric, reference = context.metric, context.reference

    def build():
        return declared.build(context)

    # a user's controller has no numba hot path to compile
    warmup_s = None if declared.user_context else warm_up(settings, build, reference,
                                                          spec.state(spec.actual_start))
    controller = build()
    duration = settings.duration if settings.duration is not None else (
        reference.t_final - reference.t0)
    provenance = {
        "package_version": __version__,
        "git_commit": git_commit(),
        "metric_file": None if metric_path is None else str(metric_path),
        "metric_sha256": sha256_file(metric_path),
        "learned_model_file": None if model_path is None else str(model_path),
        "learned_model_sha256": sha256_file(model_path),
        "plan_key": plan_key,
        "plugins": settings.plugin_sources(),
        "python": sys.version.split()[0],
    }
    config, options = settings.simulation(duration)
    options, config = scene_options(spec, options, config)
    error = None
    try:
        rollout = run_simulation(controller, config, options,
                                 x0=spec.state(spec.actual_start), t0=float(reference.t0))
    except Exception as exc:  # user code failed: keep the partial rollout, then re-raise
        rollout = getattr(exc, "partial_rollout", None)
        if rollout is None:
            raise
        error = exc
    rollout.summary.update(declared.summary_fields(controller, settings))
    rollout.summary["hot_path_warmup_s"] = warmup_s
    block = rollout.summary.get("certificate")
    if isinstance(block, dict) and metric is not None:
        from decm_mj.controllers.builders import estimator_settings
        from decm_mj.experiments.plan_conditions import plan_conditions

        block["plan_conditions"] = plan_conditions(
            plan, rollout.summary["start_state"], metric, context.learned_model,
            estimator_settings(settings), (str(metric_path), sha256_file(metric_path)),
            (settings.learning, sha256_file(model_path)))
    result = RunResult(settings, rollout, plan, metric, provenance, error)
    return result


def settings_controller(settings: RunSettings):
    """The declaration of the run's controller."""
    return controller_spec(settings.controller)


#: Version of the layout of summary.json (CHANGELOG.md lists the changes).
SUMMARY_SCHEMA_VERSION = 4
#: Keys of the simulation's summary that write_outputs states once elsewhere (provenance,
#: or the settings at the top of the file).
_STATED_ELSEWHERE = ("package_version", "git_commit", "controller", "backend", "sim_dt",
                     "control_dt", "log_dt", "estimator_dt", "delay_ms", "seed",
                     "start_noise_m")


def flight_summary(result: RunResult) -> dict:
    """The content of summary.json (docs/run-contract.md): each quantity once, null where it
    does not apply (a setting or monitor its controller's declaration does not use),
    ``schema_version`` first."""
    s = result.settings
    spec = settings_controller(s)
    sim = {k: v for k, v in result.rollout.summary.items() if k not in _STATED_ELSEWHERE}
    stated = {"assumed_delay_ms": s.assumed_delay_in_effect_ms(), **spec.setting_values(s)}

    def setting(name: str):
        if not spec.applies(name):
            return None
        return stated[name] if name in stated else getattr(s, name)

    summary = {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "task": s.task, "controller": s.controller,
        "law": setting("law"), "robust_term": setting("robust_term"),
        "learning": s.learning, "metric": setting("metric"),
        "delay_ms": s.delay_ms, "filter_kf": setting("filter_kf"),
        "eeb": setting("eeb"), "seed": s.seed, "start_noise_m": s.start_noise,
        "sim_dt": s.sim_dt, "control_dt": s.control_dt,
        "estimator_dt": setting("estimator_dt"),
        "log_dt": s.log_dt, "margin": s.margin, "state_margin": s.state_margin,
        "disturbance_name": s.disturbance, "disturbance_options": dict(s.disturbance_options),
        "disturbance_sign": s.disturbance_sign if s.disturbance == "paper" else None,
        "disturbance_scale": s.disturbance_scale,
        "controller_options": dict(s.controller_options),
        # the supervisor's block (its switches) replaces this one when it flew
        "supervisor": {"mode": s.supervisor},
        "backend": s.backend,
        "adaptation_gain": setting("adaptation_gain"),
        "predictor": setting("predictor"), "assumed_delay_ms": setting("assumed_delay_ms"),
        "assumed_motor_tau_s": (setting("assumed_motor_tau") if s.predictor != "none"
                                else None),
        "actuation": s.actuation,
        "plan_cost_J": result.plan.cost_J,
        "arrival_time_s": result.plan.arrival_time_s,
        "plan_margin_m": result.plan.margin_m,
        **sim,
        "provenance": result.provenance,
    }
    if not spec.uses_eeb:
        summary["eeb_violations"] = None
    if not spec.uses_metric:
        for key in ("rre_violations", "geodesic_failures"):
            summary[key] = None
    return summary


def _certificate_trace(settings: RunSettings, rollout: Rollout, summary: dict) -> dict:
    """The certificate's conclusion ratio and span hypotheses at the logged samples, for the
    recording: the flight's own trace (every control sample) at the logged times, or for a
    loaded rollout recomputed from its logged arrays."""
    trace = rollout.certificate_trace
    if trace is not None and len(trace["t"]) and len(rollout):
        t = np.asarray(trace["t"], dtype=float)
        logged = np.asarray(rollout.t, dtype=float)
        idx = np.minimum(np.searchsorted(t, logged - 1e-9), len(t) - 1)
        keep = idx[np.abs(t[idx] - logged) < 1e-9]
        return {"t": t[keep], "ratio": np.asarray(trace["ratio"])[keep],
                "applicable": np.asarray(trace["applicable"])[keep],
                "failed_spans": trace["failed_spans"]}
    rate = ((summary.get("certificate") or {}).get("conclusion") or {}).get("rate")
    return certificate_trace(rollout_per_sample(rollout), float(rollout.t[0]) if len(rollout)
                             else 0.0, float("nan") if rate is None else float(rate),
                             CertificateSettings(floor_m=settings.certificate_floor_m))


def write_outputs(result: RunResult, out_dir: str | os.PathLike, *,
                  recording: bool = True, overwrite: bool = False,
                  written_by: str = "decm-mj run") -> dict:
    """Write summary.json, rollout.npz, (optionally) recording.rrd and manifest.json into
    ``out_dir``; returns the summary.

    The files are written into a temporary sibling folder and land together
    (:func:`decm_mj.experiments.outputs.land`): ``out_dir`` never mixes two flights, and a
    folder that holds another flight's results is replaced only with ``overwrite`` (only the
    files its manifest lists are removed). The summary's ``recording`` names the final path.
    """
    from decm_mj.experiments.outputs import check_flight_dir, land, staging_dir, write_manifest

    out = check_flight_dir(out_dir, overwrite)
    s = result.settings
    rollout = result.rollout
    summary = flight_summary(result)
    if result.error is not None:
        summary["status"] = "error"
        summary["reason"] = f"{type(result.error).__name__}: {result.error}"
    staged = staging_dir(out)
    try:
        files = ["rollout.npz", "summary.json"]
        rollout.save(staged / "rollout.npz")
        if recording:
            from decm_mj.recording.rrd import write_recording

            metric = result.metric
            alpha1 = None if metric is None else 1.0 / metric.w_upper
            rate = float("nan") if metric is None else metric.rate
            write_recording(staged / "recording.rrd", rollout, result.plan.trajectory.x,
                            obstacles=flight_task(s).obstacles, rate=rate, alpha1=alpha1,
                            events=certificate_events(summary),
                            certificate=_certificate_trace(result.settings, rollout, summary),
                            metadata={k: v for k, v in summary.items()
                                      if not isinstance(v, dict)})
            summary["recording"] = str(out / "recording.rrd")
            files.append("recording.rrd")
        else:
            summary["recording"] = None
        (staged / "summary.json").write_text(json.dumps(summary, indent=2,
                                                        default=json_default))
        write_manifest(staged, files, written_by, settings=json.loads(
            json.dumps(s.to_dict(), default=json_default)))
        land(staged, out, overwrite)
    finally:
        if staged.exists():
            shutil.rmtree(staged, ignore_errors=True)
    return summary


def run_and_write(settings: RunSettings, out_dir, *, recording: bool = True,
                  overwrite: bool = False, written_by: str = "decm-mj run") -> dict:
    """:func:`run_flight` then :func:`write_outputs`; ``out_dir`` is checked before the
    flight (ValueError: a file, not writable, or another flight's folder without
    ``overwrite``). Re-raises a user-code exception after writing the partial results."""
    from decm_mj.experiments.outputs import check_flight_dir

    check_flight_dir(out_dir, overwrite)
    tic = time.perf_counter()
    result = run_flight(settings)
    summary = write_outputs(result, out_dir, recording=recording, overwrite=overwrite,
                            written_by=written_by)
    summary["total_wall_time_s"] = time.perf_counter() - tic
    if result.error is not None:
        raise result.error
    return summary
