"""``decm-mj train --model NAME``: train a learned disturbance model and print its record.

The recipes and the training pipeline are :mod:`decm_mj.learning.recipes`.
"""

from __future__ import annotations

from pathlib import Path

from decm_mj.learning.export import ExportedMLP
from decm_mj.learning.recipes import describe, train_model


def train_command(model_name: str, out: str | Path | None = None, *, verbose: bool = True,
                  **options) -> Path:
    """Train ``model_name`` (poor / moderate / good) with :func:`train_model` and print its
    record; returns the artifact path. ``options`` go to :func:`train_model`."""
    path = train_model(model_name, out, **options)
    if verbose:
        print(describe(ExportedMLP.load(path), path))
    return path
