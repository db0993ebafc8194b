"""``decm-mj explore``: fly the exploration tasks and write the training dataset.

The flights, the dataset and the coverage plot are :mod:`decm_mj.experiments.exploration`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from decm_mj.experiments.exploration import (
    ExplorationError,
    ExplorationSettings,
    dataset_from_flights,
    fly_exploration,
    plot_coverage,
)
from decm_mj.params import EXPLORATION_TASKS


def explore_command(out: str | None = None,
                    settings: ExplorationSettings | None = None) -> int:
    """``decm-mj explore``: fly, audit, write the dataset (default: the learner's
    exploration dataset path), a coverage PNG and the flights' summaries."""
    # the learner's default path; imported here because decm_mj.learning.recipes loads torch
    from decm_mj.learning.dataset import DEFAULT_EXPLORATION_DATASET

    settings = settings if settings is not None else ExplorationSettings()
    path = Path(out) if out is not None else DEFAULT_EXPLORATION_DATASET
    run_dir = path.parent / "exploration_runs" if settings.write_runs else None
    print(f"flying {len(EXPLORATION_TASKS)} exploration tasks with DE-CCM (no learning)")
    results, summaries = fly_exploration(run_dir, settings)
    bad = [s["task"] for s in summaries if s["status"] != "ok" or s["collided"]]
    if bad:
        raise ExplorationError(f"exploration flights failed or collided: {bad}; no dataset "
                               "written")
    dataset = dataset_from_flights(results, settings)
    dataset.save(path)
    png = plot_coverage(dataset, path.with_suffix(".png"))
    table = [{k: s.get(k) for k in ("task", "status", "collided", "min_clearance_m",
                                    "cost_J", "final_position_error_m")} for s in summaries]
    path.with_suffix(".json").write_text(json.dumps(
        {"n_samples": len(dataset), "flights": table}, indent=2))
    err = np.abs(dataset.labels - dataset.d_true).max()
    print(f"wrote {path} ({len(dataset)} samples; max |d_est - d_true| = {err:.4f} N), {png}")
    return 0


__all__ = ["explore_command"]
