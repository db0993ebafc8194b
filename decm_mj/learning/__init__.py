"""The learned disturbance models d_hat(x) (paper section II-A) and their training.

``load_learned_model(name)`` for name in none / poor / moderate / good returns an
:class:`~decm_mj.learning.export.ExportedMLP`: a callable mapping states (..., 6) to d_hat
(..., 2) in numpy, N per rotor, with ``casadi_expression`` / ``casadi_function`` for the
planner, ``numba_params`` for :func:`~decm_mj.learning.export.mlp_forward` in compiled
control loops, ``lipschitz_bound()`` and ``meta`` (provenance, metrics, the uniform error
bound). "none" is the zero model. The trained models ship in
``decm_mj/data/learned/<name>.npz`` (:data:`LEARNED_DIR`, read-only; ``decm-mj train --model
NAME`` writes a new one to ``learned/<name>.npz`` in the user cache or to ``--out``; load it
with ``load_learned_model(NAME, path=...)``, :func:`user_learned_model` finds it in the cache,
also under the folder name used before, ``models/``; only the developer flag
``--to-package`` replaces a shipped model). "Models" alone means the MuJoCo scenes
(``models/`` at the top of the repository).

Importing this package does not import torch (only training does).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from decm_mj.fileio import PACKAGE_DATA_DIR, user_cache_dir
from decm_mj.learning.dataset import Dataset, DatasetColumnsError, DatasetError, DatasetMissingError
from decm_mj.learning.domain import INPUT_INDICES, LEARNING_DOMAIN

if TYPE_CHECKING:
    from decm_mj.learning.export import ExportedMLP

#: The learning cases: "none" (the zero model) and the three trained models.
LEARNING_CASES = ("none", "poor", "moderate", "good")
#: The models ``decm-mj train --model`` trains (:mod:`decm_mj.learning.recipes`).
TRAINED_MODEL_NAMES = LEARNING_CASES[1:]
#: The names of :mod:`decm_mj.learning.export` (numba), imported on first use.
_EXPORT_NAMES = ("ExportedMLP", "LearnedModelError", "ModelArtifactMissingError", "mlp_forward")


def __getattr__(name: str):
    if name in _EXPORT_NAMES:
        from decm_mj.learning import export

        return getattr(export, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
#: The shipped learned models, ``decm_mj/data/learned/<name>.npz``.
LEARNED_DIR = PACKAGE_DATA_DIR / "learned"
#: The user-cache folder of ``decm-mj train`` (``learned/<name>.npz``) and the one it used
#: before the rename (``models/<name>.npz``), still read.
USER_LEARNED_DIR = "learned"
LEGACY_USER_LEARNED_DIR = "models"


def user_learned_model(name: str) -> Path | None:
    """The model ``decm-mj train --model NAME`` wrote into the user cache: ``learned/<name>.npz``,
    else ``models/<name>.npz`` (the folder's name before the rename), else None."""
    for folder in (USER_LEARNED_DIR, LEGACY_USER_LEARNED_DIR):
        path = user_cache_dir(folder, f"{name}.npz")
        if path.is_file():
            return path
    return None


def resolve_learning_path(learning: str | Path) -> Path | None:
    """The artifact of a learning case (None for ``none``) or of a file path.

    ValueError listing the valid names for a string that is neither a case nor a path
    (a path has a suffix or a directory part, or exists).
    """
    if isinstance(learning, str) and learning in LEARNING_CASES:
        return None if learning == "none" else LEARNED_DIR / f"{learning}.npz"
    path = Path(learning)
    if not path.exists() and isinstance(learning, str) and path.suffix == "" \
            and len(path.parts) == 1:
        raise ValueError(f"unknown learned model {learning!r}; valid: "
                         f"{', '.join(LEARNING_CASES)} or the path of a learned-model file "
                         "written by `decm-mj train --out`")
    return path


def load_learned_model(name: str | Path, path: str | Path | None = None) -> ExportedMLP:
    """The learned model of that name (or the artifact at ``path``), checked on load.

    ``name`` is a learning case (none / poor / moderate / good) or the path of a
    learned-model file (``decm-mj train --out``), whose stored name is then not checked.
    ValueError listing the valid names for an unknown name; ModelArtifactMissingError
    naming ``decm-mj train --model NAME`` when the artifact is absent; LearnedModelError
    for a corrupt file, a file of another architecture, or one whose product of exact
    spectral norms exceeds its recorded Lipschitz bound L.
    """
    from decm_mj.learning.export import ExportedMLP, LearnedModelError

    by_name = isinstance(name, str) and name in LEARNING_CASES
    if name == "none":
        return ExportedMLP.zero()
    if path is None:
        path = resolve_learning_path(name)
    elif not by_name:
        raise ValueError(f"unknown learned model {name!r}; valid: {', '.join(LEARNING_CASES)}")
    file = Path(path)
    hint = f"decm-mj train --model {name}" if by_name else None
    model = ExportedMLP.load(file, regenerate_hint=hint)
    stored = model.meta.get("name")
    if by_name and stored is not None and stored != name:
        raise LearnedModelError(f"learned-model file {file} holds model {stored!r}, not {name!r}")
    setting = (model.meta.get("lipschitz") or {}).get("setting")
    if setting is not None and not model.lipschitz_bound() <= float(setting):
        raise LearnedModelError(
            f"learned-model file {file}: product of spectral norms {model.lipschitz_bound()!r}"
            f" exceeds its Lipschitz bound L = {setting!r}")
    return model


__all__ = [
    "INPUT_INDICES",
    "LEARNED_DIR",
    "LEARNING_CASES",
    "LEARNING_DOMAIN",
    "LEGACY_USER_LEARNED_DIR",
    "TRAINED_MODEL_NAMES",
    "USER_LEARNED_DIR",
    "Dataset",
    "DatasetColumnsError",
    "DatasetError",
    "DatasetMissingError",
    "ExportedMLP",
    "LearnedModelError",
    "ModelArtifactMissingError",
    "load_learned_model",
    "mlp_forward",
    "resolve_learning_path",
    "user_learned_model",
]
