"""Safe exploration: fly the nine exploration tasks with DE-CCM (no learning) and turn the
flights into a training dataset of (x, d_est) pairs (``decm-mj explore``).

Each flight is planned with the nominal model, flown from its planned start with the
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
from decm_mj.experiments.flight import RunSettings, run_flight, write_outputs
from decm_mj.params import EXPLORATION_TASKS, OBSTACLES


@dataclass(frozen=True)
class ExplorationSettings:
    """sample_dt: dataset sampling period (s, a multiple of the 2 ms log period);
    eeb: the label error bound (N); seed: Monte-Carlo seed of the flights (no start noise
    by default); write_runs: keep each flight's summary/rollout/recording; duration: seconds
    flown per task (None: the plan's arrival time; shorter only for smoke tests)."""

    sample_dt: float = 0.01
    eeb: float = EstimatorSettings().eeb
    seed: int = 0
    write_runs: bool = False
    duration: float | None = None


class ExplorationError(RuntimeError):
    """An exploration flight failed or collided: the data would not be safe exploration."""


def fly_exploration(out_dir: Path | None, settings: ExplorationSettings = ExplorationSettings()):
    """Fly the exploration tasks; returns (list of RunResult, list of summaries)."""
    from decm_mj.simulation.interrupt import interrupt_requested

    results, summaries = [], []
    for spec in EXPLORATION_TASKS:
        if interrupt_requested():  # Ctrl-C: no new flight
            break
        run = RunSettings(task=spec.name, controller="de-ccm", learning="none",
                          eeb=settings.eeb, seed=settings.seed, duration=settings.duration)
        result = run_flight(run)
        if out_dir is not None and settings.write_runs:
            summary = write_outputs(result, out_dir / "runs" / spec.name, overwrite=True,
                                    written_by="decm-mj explore")
        else:
            summary = dict(result.summary)
        summaries.append(summary)
        results.append(result)
        print(f"  {spec.name}: status {summary['status']}, collided {summary['collided']}, "
              f"min clearance {summary['min_clearance_m']:.3f} m, "
              f"{len(result.rollout)} logged samples")
    return results, summaries


def dataset_from_flights(results, settings: ExplorationSettings = ExplorationSettings()):
    """The (x, d_est) dataset of the flights, with the true d aside and a group per flight."""
    from decm_mj.learning.dataset import Dataset

    xs, labels, d_true, groups = [], [], [], []
    for g, result in enumerate(results):
        ro = result.rollout
        log_dt = float(np.median(np.diff(ro.t)))
        step = max(1, round(settings.sample_dt / log_dt))
        keep = np.flatnonzero(ro.t - ro.t[0] >= result.settings.estimator_dt - 1e-12)[::step]
        xs.append(ro.x[keep])
        labels.append(ro.d_est[keep])
        d_true.append(ro.d_true[keep])
        groups.append(np.full(keep.size, g, dtype=np.int64))
    provenance = {
        "generator": "decm_mj.experiments.exploration",
        "tasks": [s.name for s in EXPLORATION_TASKS],
        "controller": "de-ccm", "learning": "none", "seed": settings.seed,
        "sample_dt": settings.sample_dt, "eeb": settings.eeb,
        "run_settings": results[0].settings.to_dict() if results else {},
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
           "fly_exploration", "plot_coverage"]
