"""``decm-mj explore``: fly the exploration tasks and write the training dataset.

The flights, the dataset and the coverage plot are :mod:`decm_mj.experiments.exploration`.
The dataset goes to ``--out`` (default ``datasets/exploration.npz`` in the user cache,
:func:`decm_mj.fileio.user_cache_dir`); the flights to the store ``exploration_runs/``
beside it (the common layout of :mod:`decm_mj.experiments.store`; a rerun resumes); the
shipped dataset is replaced only with the developer flag ``--to-package``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from decm_mj.experiments.exploration import (
    ExplorationError,
    ExplorationSettings,
    dataset_from_flights,
    fly_exploration,
    plot_coverage,
)
from decm_mj.experiments.outputs import check_output_file
from decm_mj.fileio import user_cache_dir
from decm_mj.params import EXPLORATION_TASKS


def default_out() -> Path:
    """``datasets/exploration.npz`` in the user cache."""
    return user_cache_dir("datasets", "exploration.npz")


def explore_command(out: str | None = None,
                    settings: ExplorationSettings | None = None, *,
                    to_package: bool = False) -> int:
    """``decm-mj explore``: fly, audit, write the dataset (``out``, default
    :func:`default_out`; ``to_package``: the shipped dataset), a coverage PNG and a JSON
    table of the flights beside it."""
    # the learner's path; imported here because decm_mj.learning.recipes loads torch
    from decm_mj.learning.dataset import DEFAULT_EXPLORATION_DATASET

    if to_package and out is not None:
        raise ValueError("give either --out or --to-package, not both")
    settings = settings if settings is not None else ExplorationSettings()
    path = DEFAULT_EXPLORATION_DATASET if to_package else (
        Path(out) if out is not None else default_out())
    path = check_output_file(path, "--out", suffix=".npz")
    store = path.parent / "exploration_runs"
    print(f"flying {len(EXPLORATION_TASKS)} exploration tasks with DE-CCM (no learning) -> "
          f"{store}")
    flights, summaries, interrupted = fly_exploration(store, settings)
    if interrupted:
        print("decm-mj explore: interrupted; no dataset written", file=sys.stderr)
        return 130
    bad = [s["task"] for s in summaries if s["status"] != "ok" or s["collided"]]
    if bad:
        raise ExplorationError(f"exploration flights failed or collided: {bad}; no dataset "
                               "written")
    dataset = dataset_from_flights(flights, settings)
    dataset.save(path)
    png = plot_coverage(dataset, path.with_suffix(".png"))
    table = [{k: s.get(k) for k in ("task", "status", "collided", "min_clearance_m",
                                    "cost_J", "final_position_error_m")} for s in summaries]
    path.with_suffix(".json").write_text(json.dumps(
        {"n_samples": len(dataset), "flights": table}, indent=2))
    err = np.abs(dataset.labels - dataset.d_true).max()
    print(f"wrote {path} ({len(dataset)} samples; max |d_est - d_true| = {err:.4f} N), {png}")
    return 0


__all__ = ["default_out", "explore_command"]
