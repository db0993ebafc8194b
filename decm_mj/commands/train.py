"""``decm-mj train --model NAME``: train a learned disturbance model and print its record.

The recipes and the training pipeline are :mod:`decm_mj.learning.recipes`. The artifact is
written to ``--out`` (default ``learned/NAME.npz`` in the user cache,
:func:`decm_mj.learning.recipes.user_model_path`); the shipped models in
``decm_mj/data/learned/`` are replaced only with the developer flag ``--to-package``.
"""

from __future__ import annotations

from pathlib import Path

from decm_mj.learning.export import ExportedMLP
from decm_mj.learning.recipes import describe, model_path, train_model, user_model_path


def resolve_out(model_name: str, out: str | Path | None, to_package: bool) -> Path:
    """The artifact path: ``out``, the shipped path (``to_package``) or the user cache."""
    if to_package and out is not None:
        raise ValueError("give either --out or --to-package, not both")
    if to_package:
        return model_path(model_name)
    return Path(out) if out is not None else user_model_path(model_name)


def train_command(model_name: str, out: str | Path | None = None, *, verbose: bool = True,
                  to_package: bool = False, **options) -> Path:
    """Train ``model_name`` (poor / moderate / good) with :func:`train_model` and print its
    record; returns the artifact path. ``options`` go to :func:`train_model`."""
    from decm_mj.experiments.outputs import check_output_file
    from decm_mj.learning.recipes import TRAINED_MODEL_NAMES, check_model_name

    check_model_name(model_name, TRAINED_MODEL_NAMES)
    path = check_output_file(resolve_out(model_name, out, to_package), "--out", suffix=".npz")
    path = train_model(model_name, path, **options)
    if verbose:
        print(describe(ExportedMLP.load(path), path))
        if not to_package:
            print(f"the shipped {model_name!r} model is unchanged; load this one with "
                  f"decm_mj.load_learned_model({model_name!r}, path={str(path)!r})")
    return path
