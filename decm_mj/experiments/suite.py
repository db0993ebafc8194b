"""The paper's experiment suite: which flights ``decm-mj paper`` runs.

The experiment list (:func:`build_experiments`) is a tuple of :class:`Experiment`: a named
:class:`~decm_mj.experiments.flight.RunSettings`, its output subdirectory ``runs/<name>``
and the studies (groups) it belongs to. Runs with equal settings are merged (one flight
serves several studies, e.g. task 1 / DE-CCM / none is a tracking, disturbance, energy and
cost run).

Studies (paper section V and the appendix), ``SuiteConfig`` fields:

* ``tracking``: tasks x learning cases with DE-CCM, task 1 with CCM, RCCM and Ad-CCM under
  each learning case (fig:results-diff-learning); the same runs feed ``disturbance``
  (fig:disturbance), ``energy`` (fig:energy) and ``cost`` (fig:cost_diff_learning);
* ``delay``: input delays x {DE-CCM, RCCM} x learning, k_f = 30 (fig:delays);
* ``filter``: 10 ms delay, no learning, DE-CCM, k_f sweep and no filter (fig:filters);
  ``filter-nodelay``: the same sweep without delay (the appendix's "no difference" remark);
* ``exploration``: the nine exploration flights, DE-CCM, no learning (fig:safe_explore);
* beyond the paper: ``montecarlo`` (seeded start perturbations), ``ode`` (the tracking runs
  on the ODE backend), ``robustness`` (measurement noise, 10 % mass mismatch),
  ``control-dt`` (control period study), ``margin-paper`` (the authors' 0.2 m margin).

Running the list is :mod:`decm_mj.experiments.pool`; the records it produces are
:mod:`decm_mj.experiments.records`; the ``paper`` command is :mod:`decm_mj.commands.paper`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.flight import RunSettings
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import DEFAULT_TIME_STEPS, EXPLORATION_TASKS, NAVIGATION_TASKS
from decm_mj.simulation.mjcf import PlantMismatch

_TASK_NAMES = tuple(t.name for t in NAVIGATION_TASKS)
#: The proposed controller; the other contraction controllers are its baselines.
PROPOSED = CONTRACTION_CONTROLLERS[0]
BASELINES = tuple(c for c in CONTRACTION_CONTROLLERS if c != PROPOSED)


# ------------------------------------------------------------------ the list
@dataclass(frozen=True)
class SuiteConfig:
    """Which cases the experiment list contains (frozen; :data:`FULL` and :data:`QUICK`).

    Durations in s (None = the plan's arrival time); delays in ms; k_f in rad/s (None = no
    filter); control_dt_cases are (control_dt, estimator_dt, sim_dt) in s; montecarlo_runs
    maps a controller to the number of seeds per task (seeds 0..N-1) with start_noise m.
    Baselines fly task 1 under every case of baseline_learning (the paper's figure) and the
    other baseline_tasks without learning (the tasks 1-3 acceptance table).
    """

    name: str
    tracking_tasks: tuple[str, ...] = _TASK_NAMES
    learning: tuple[str, ...] = LEARNING_CASES
    baselines: tuple[str, ...] = BASELINES
    baseline_learning: tuple[str, ...] = LEARNING_CASES
    baseline_tasks: tuple[str, ...] = _TASK_NAMES
    tracking_duration: float | None = None
    delays_ms: tuple[float, ...] = (10.0, 30.0)
    delay_controllers: tuple[str, ...] = (PROPOSED, "rccm")
    delay_learning: tuple[str, ...] = LEARNING_CASES
    delay_filter_kf: float = 30.0
    filter_delay_ms: float = 10.0
    filter_kfs: tuple[float | None, ...] = (1.0, 5.0, 10.0, 30.0, 50.0, 100.0, 200.0, None)
    filter_nodelay_kfs: tuple[float | None, ...] = (1.0, 30.0, 200.0, None)
    study_duration: float | None = None
    exploration: bool = True
    montecarlo_tasks: tuple[str, ...] = _TASK_NAMES
    montecarlo_runs: tuple[tuple[str, int], ...] = tuple(
        (c, 20 if c == PROPOSED else 10) for c in CONTRACTION_CONTROLLERS)
    start_noise: float = 0.5
    ode_tracking: bool = True
    ode_only_none: bool = False
    robustness: bool = True
    measurement_noise: float = 1e-3
    mass_mismatch: float = 1.1
    control_dt_cases: tuple[tuple[float, float, float], ...] = (
        (1e-4, 2e-3, 1e-4), (2e-4, 2e-3, 2e-4), (5e-4, 2e-3, 1e-4), (1e-3, 2e-3, 2e-4),
        (2e-3, 2e-3, 2e-4), (4e-3, 4e-3, 2e-4))
    margin_paper_tasks: tuple[str, ...] = _TASK_NAMES
    record_all: bool = True

    def __post_init__(self) -> None:
        for ctrl, n in self.montecarlo_runs:
            if not (isinstance(n, int) and n >= 0):
                raise ValueError(f"Monte-Carlo run count for {ctrl!r} must be an integer "
                                 f">= 0, got {n!r}")
        if not (math.isfinite(self.start_noise) and self.start_noise >= 0):
            raise ValueError(f"start_noise must be >= 0 m, got {self.start_noise!r}")


#: The full suite (``decm-mj paper``): sized for < 30 minutes on 2 cores.
FULL = SuiteConfig(name="full")
#: ``decm-mj paper --quick``: task 1 without learning, shorter horizons (CI, < 5 minutes).
QUICK = SuiteConfig(
    name="quick", tracking_tasks=("task1",), learning=("none",), baselines=("ccm", "rccm"),
    baseline_learning=("none",), baseline_tasks=("task1",), delays_ms=(10.0,),
    delay_learning=("none",),
    filter_kfs=(30.0, 200.0, None), filter_nodelay_kfs=(), study_duration=4.0,
    exploration=False, montecarlo_tasks=("task1",), montecarlo_runs=(("de-ccm", 2),),
    ode_only_none=True, robustness=False,
    control_dt_cases=((2e-4, 2e-3, 2e-4), (2e-3, 2e-3, 2e-4)), margin_paper_tasks=(),
    record_all=False)


@dataclass(frozen=True)
class Experiment:
    """One flight of the suite: ``name`` is its output subdirectory below ``runs/``;
    ``groups`` the studies that use it; ``recording`` whether recording.rrd is written."""

    name: str
    settings: RunSettings
    groups: tuple[str, ...]
    recording: bool = True

    def __post_init__(self) -> None:
        if not self.name or self.name.startswith("/") or ".." in self.name.split("/"):
            raise ValueError(f"experiment name must be a relative path, got {self.name!r}")


def _kf_name(kf: float | None) -> str:
    """The k_f part of a filter run's directory name ("30", "none")."""
    return "none" if kf is None else f"{kf:g}"


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:g}ms"


def _study_entries(cfg: SuiteConfig) -> list[tuple[str, str, RunSettings]]:
    """(group, name, settings) for every study, in presentation order (duplicates kept)."""
    out: list[tuple[str, str, RunSettings]] = []
    dur = cfg.tracking_duration
    for task in cfg.tracking_tasks:
        for learning in cfg.learning:
            s = RunSettings(task=task, controller=PROPOSED, learning=learning, duration=dur)
            out.append(("tracking", f"tracking/{task}-{PROPOSED}-{learning}", s))
    for ctrl in cfg.baselines:
        for task in cfg.baseline_tasks:
            # task 1 under every learning case (the paper's figure), the others without
            cases = cfg.baseline_learning if task == "task1" else ("none",)
            for learning in cases:
                s = RunSettings(task=task, controller=ctrl, learning=learning, duration=dur)
                out.append(("tracking", f"tracking/{task}-{ctrl}-{learning}", s))
    for learning in ("none", "good"):
        if learning in cfg.learning:
            s = RunSettings(task="task1", learning=learning, duration=dur)
            out.append(("disturbance", f"tracking/task1-{PROPOSED}-{learning}", s))
    for learning in ("none", "poor", "good"):
        if learning in cfg.learning:
            s = RunSettings(task="task1", learning=learning, duration=dur)
            out.append(("energy", f"tracking/task1-{PROPOSED}-{learning}", s))
    for task in cfg.tracking_tasks:
        for learning in cfg.learning:
            s = RunSettings(task=task, learning=learning, duration=dur)
            out.append(("cost", f"tracking/{task}-{PROPOSED}-{learning}", s))
    sdur = cfg.study_duration
    for delay in cfg.delays_ms:
        for ctrl in cfg.delay_controllers:
            for learning in cfg.delay_learning:
                s = RunSettings(task="task1", controller=ctrl, learning=learning,
                                delay_ms=delay, filter_kf=cfg.delay_filter_kf, duration=sdur)
                out.append(("delay", f"delay/{delay:g}ms-{ctrl}-{learning}", s))
    for kf in cfg.filter_kfs:
        s = RunSettings(task="task1", delay_ms=cfg.filter_delay_ms, filter_kf=kf, duration=sdur)
        out.append(("filter", f"filter/{cfg.filter_delay_ms:g}ms-kf-{_kf_name(kf)}", s))
    for kf in cfg.filter_nodelay_kfs:
        s = RunSettings(task="task1", filter_kf=kf, duration=sdur)
        out.append(("filter-nodelay", f"filter/0ms-kf-{_kf_name(kf)}", s))
    if cfg.exploration:
        for spec in EXPLORATION_TASKS:
            s = RunSettings(task=spec.name)
            out.append(("exploration", f"exploration/{spec.name}", s))
    for ctrl, n in cfg.montecarlo_runs:
        for task in cfg.montecarlo_tasks:
            for seed in range(n):
                s = RunSettings(task=task, controller=ctrl, seed=seed,
                                start_noise=cfg.start_noise, duration=dur)
                out.append(("montecarlo", f"montecarlo/{task}-{ctrl}-seed{seed}", s))
    if cfg.ode_tracking:
        for group, name, s in list(out):
            if group == "tracking" and not (cfg.ode_only_none and s.learning != "none"):
                out.append(("ode", name.replace("tracking/", "ode/", 1),
                            replace(s, backend="ode")))
    if cfg.robustness:
        out.append(("robustness", "robustness/task1-measurement-noise",
                    RunSettings(task="task1", measurement_noise=cfg.measurement_noise,
                                duration=dur)))
        out.append(("robustness", "robustness/task1-mass-mismatch",
                    RunSettings(task="task1", mismatch=PlantMismatch(mass=cfg.mass_mismatch),
                                duration=dur)))
    for control_dt, estimator_dt, sim_dt in cfg.control_dt_cases:
        # a multiple of control_dt for every case
        log_dt = max(DEFAULT_TIME_STEPS.log_dt, control_dt)
        s = RunSettings(task="task1", control_dt=control_dt, estimator_dt=estimator_dt,
                        sim_dt=sim_dt, log_dt=log_dt, duration=dur)
        name = f"control-dt/{_ms(control_dt)}-Ts{_ms(estimator_dt)}-sim{_ms(sim_dt)}"
        out.append(("control-dt", name, s))
    for task in cfg.margin_paper_tasks:
        out.append(("margin-paper", f"margin-paper/{task}-{PROPOSED}-none",
                    RunSettings(task=task, margin="paper", duration=dur)))
    return out


def build_experiments(config: SuiteConfig | None = None, *, quick: bool = False
                      ) -> tuple[Experiment, ...]:
    """The experiment list of ``config`` (default :data:`QUICK` if quick else :data:`FULL`).

    Entries with equal settings are merged into the first one (its name, union of groups).
    Recording: every run when ``config.record_all``, otherwise only the first.
    """
    cfg = config or (QUICK if quick else FULL)
    merged: dict[RunSettings, tuple[str, list[str]]] = {}
    names: dict[str, RunSettings] = {}
    for group, name, settings in _study_entries(cfg):
        if settings in merged:
            groups = merged[settings][1]
            if group not in groups:
                groups.append(group)
            continue
        if name in names:
            raise ValueError(f"experiment name {name!r} used for two different settings")
        names[name] = settings
        merged[settings] = (name, [group])
    return tuple(Experiment(name, settings, tuple(groups), cfg.record_all or i == 0)
                 for i, (settings, (name, groups)) in enumerate(merged.items()))


__all__ = ["BASELINES", "FULL", "PROPOSED", "QUICK", "Experiment", "SuiteConfig",
           "build_experiments"]
