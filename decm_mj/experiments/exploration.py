"""Safe exploration: fly the nine exploration tasks with DE-CCM (no learning) and turn the
flights into a training dataset of (x, d_est) pairs (``decm-mj explore``).

The flights fly through the one store of flights (:func:`fly_exploration`: the store's
layout in ``exploration_runs/`` beside the dataset, named by task; a rerun resumes). Each
flight is planned with the nominal model, flown from its planned start with the
paper's disturbance, audited by the MuJoCo collision check, and sampled every
``sample_dt`` (default 10 ms) after the estimator's first sample period (before it the
estimate is 0 and the EEB is b_d). The label is the estimate the controller used (the raw
piecewise-constant estimate: the exploration flights run without a filter); the true d is
kept aside in the dataset for evaluation only. ``label_error_bound`` is the EEB (the
estimator's default, the paper's empirical value): the uniform error bound adds it.

The ``decm-mj explore`` command around these functions is :mod:`decm_mj.commands.explore`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.experiments.settings import RunSettings
from decm_mj.params import EXPLORATION_TASKS, OBSTACLES


@dataclass(frozen=True)
class ExplorationSettings:
    """sample_dt: dataset sampling period (s, a multiple of the 2 ms log period);
    eeb: the label error bound (N); seed: Monte-Carlo seed of the flights (no start noise
    by default); write_runs: keep each flight's recording too (its summary and rollout are
    always in the store); duration: seconds flown per task (None: the plan's arrival time;
    shorter only for smoke tests)."""

    sample_dt: float = 0.01
    eeb: float = EstimatorSettings().eeb
    seed: int = 0
    write_runs: bool = False
    duration: float | None = None


class ExplorationError(RuntimeError):
    """An exploration flight failed or collided: the data would not be safe exploration."""


def exploration_settings(settings: ExplorationSettings = ExplorationSettings()
                         ) -> list[RunSettings]:
    """The run settings of the exploration flights, one per exploration task."""
    return [RunSettings(task=spec.name, controller="de-ccm", learning="none", eeb=settings.eeb,
                        seed=settings.seed, duration=settings.duration)
            for spec in EXPLORATION_TASKS]


def fly_exploration(store_dir: Path, settings: ExplorationSettings = ExplorationSettings(),
                    executor=None):
    """Fly the exploration tasks into the store ``store_dir`` (named by task; a finished
    flight is not flown again) on ``executor`` (default: this process, one after another),
    each checked against the default resource limits first. Returns (the flown flights'
    (settings, rollout) pairs in task order, their summaries, whether Ctrl-C stopped it)."""
    from decm_mj.experiments.budget import check_flight
    from decm_mj.experiments.flight import DEFAULT_LIMITS
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.store.driver import fly_store
    from decm_mj.experiments.store.executors import InlineExecutor
    from decm_mj.experiments.store.folders import stored_summary
    from decm_mj.experiments.store.record_modes import ROLLOUT_ONLY
    from decm_mj.simulation.rollout import Rollout

    flights = [resolve(s) for s in exploration_settings(settings)]
    for flight in flights:
        check_flight(flight, DEFAULT_LIMITS)
    names = [f.settings.task for f in flights]
    run = fly_store(flights, store_dir, executor or InlineExecutor(), names=names,
                    record="all" if settings.write_runs else ROLLOUT_ONLY, progress=False)
    flown, summaries = [], []
    for i in sorted(run.rows):
        row = run.rows[i]
        summary = stored_summary(store_dir, row)
        rollout_path = Path(store_dir) / str(row["directory"]) / "rollout.npz"
        if summary is None or not rollout_path.is_file():
            raise ExplorationError(f"exploration flight {names[i]} could not be flown: "
                                   f"{str(row.get('error')).splitlines()[0]}")
        rollout = Rollout.load(rollout_path)
        print(f"  {names[i]}: status {summary['status']}, collided {summary['collided']}, "
              f"min clearance {summary['min_clearance_m']:.3f} m, {len(rollout)} logged "
              "samples")
        flown.append((flights[i].settings, rollout))
        summaries.append(summary)
    return flown, summaries, run.interrupted


def dataset_from_flights(flights, settings: ExplorationSettings = ExplorationSettings()):
    """The (x, d_est) dataset of the flights ((settings, rollout) pairs), with the true d
    aside and a group per flight."""
    from decm_mj.learning.dataset import Dataset

    xs, labels, d_true, groups = [], [], [], []
    for g, (run, ro) in enumerate(flights):
        log_dt = float(np.median(np.diff(ro.t)))
        step = max(1, round(settings.sample_dt / log_dt))
        keep = np.flatnonzero(ro.t - ro.t[0] >= run.estimator_dt - 1e-12)[::step]
        xs.append(ro.x[keep])
        labels.append(ro.d_est[keep])
        d_true.append(ro.d_true[keep])
        groups.append(np.full(keep.size, g, dtype=np.int64))
    provenance = {
        "generator": "decm_mj.experiments.exploration",
        "tasks": [s.name for s in EXPLORATION_TASKS],
        "controller": "de-ccm", "learning": "none", "seed": settings.seed,
        "sample_dt": settings.sample_dt, "eeb": settings.eeb,
        "run_settings": flights[0][0].to_dict() if flights else {},
    }
    return Dataset(x=np.concatenate(xs), labels=np.concatenate(labels),
                   label_kind="estimated", d_true=np.concatenate(d_true),
                   group=np.concatenate(groups), label_error_bound=settings.eeb,
                   provenance=provenance)


def plot_coverage(dataset, path: Path) -> Path:
    """PNG of the (p_x, p_z) samples over the disturbance intensity map rho."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decm_mj.dynamics.disturbance import disturbance_intensity

    gx, gz = np.meshgrid(np.linspace(-0.5, 10.5, 221), np.linspace(-0.5, 10.5, 221))
    fig, ax = plt.subplots(figsize=(6, 6))
    im = ax.pcolormesh(gx, gz, disturbance_intensity(gx, gz), cmap="viridis", shading="auto")
    fig.colorbar(im, ax=ax, label="disturbance intensity rho")
    for o in OBSTACLES:
        ax.add_patch(plt.Circle(o.center, o.radius, color="k", alpha=0.8))
    ax.scatter(dataset.x[:, 0], dataset.x[:, 1], s=1, c="w", alpha=0.5, label="samples")
    ax.set(xlabel="p_x (m)", ylabel="p_z (m)", aspect="equal",
           title=f"exploration data: {len(dataset)} samples, 9 flights")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["ExplorationError", "ExplorationSettings", "dataset_from_flights",
           "exploration_settings", "fly_exploration", "plot_coverage"]
