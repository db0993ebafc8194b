"""Training data for the learner: states, labels and the true disturbance kept aside.

A :class:`Dataset` holds N samples:

* ``x`` (N, 6): states [p_x, p_z, phi, v_x, v_z, phidot] (the model sees indices 0, 1, 3, 4);
* ``labels`` (N, 2): the per-rotor force the learner fits, N: the true d (``label_kind``
  ``"true"``) or the disturbance estimator's output (``"estimated"``);
* ``d_true`` (N, 2) or None: the true d at the samples, for evaluation only (never trained on);
* ``group`` (N,) int or None: which flight (or segment) each sample came from;
* ``label_error_bound``: a bound on ||labels - d_true|| (the EEB for estimated labels, 0 for
  true labels), which the uniform error bound adds;
* ``provenance``: a JSON-able dict (tasks, seeds, settings, generator).

File format (``.npz``): the arrays above plus a JSON ``meta`` string with ``format``,
``columns`` (the column names of x, labels and d_true), ``label_kind``,
``label_error_bound`` and ``provenance``. :meth:`Dataset.load` checks all of it and raises
a :class:`DatasetError` that names the problem.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from decm_mj.dynamics.disturbance import DEFAULT_SIGN, true_disturbance
from decm_mj.fileio import PACKAGE_DATA_DIR, atomic_savez, json_default
from decm_mj.learning.domain import INPUT_INDICES, LEARNING_DOMAIN
from decm_mj.params import INPUT_DIM as ROTOR_DIM
from decm_mj.params import STATE_DIM, STATE_NAMES, STATE_SET, Box

DATASET_FORMAT = "decm-mj-dataset/1"
LABEL_KINDS = ("true", "estimated")
LABEL_COLUMNS = ("d1", "d2")
COLUMNS = {"x": list(STATE_NAMES), "labels": list(LABEL_COLUMNS), "d_true": list(LABEL_COLUMNS)}

#: The shipped exploration dataset (the moderate and poor models train on it).
DEFAULT_EXPLORATION_DATASET = PACKAGE_DATA_DIR / "datasets" / "exploration.npz"


class DatasetError(ValueError):
    """A dataset that is empty, corrupt, malformed or of an unexpected layout."""


class DatasetColumnsError(DatasetError):
    """A dataset whose columns are not the ones the learner expects."""


class DatasetMissingError(DatasetError, FileNotFoundError):
    """The dataset file does not exist."""


@dataclass(frozen=True)
class Dataset:
    """Samples (x, labels) with provenance; see the module docstring for the fields."""

    x: np.ndarray
    labels: np.ndarray
    label_kind: str
    d_true: np.ndarray | None = None
    group: np.ndarray | None = None
    label_error_bound: float = 0.0
    provenance: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.label_kind not in LABEL_KINDS:
            raise DatasetError(
                f"unknown label kind {self.label_kind!r}; valid: {', '.join(LABEL_KINDS)}")
        x = np.array(self.x, dtype=float)
        labels = np.array(self.labels, dtype=float)
        if x.ndim != 2 or x.shape[1] != STATE_DIM:
            raise DatasetColumnsError(
                f"states x must have shape (N, {STATE_DIM}) with columns {list(STATE_NAMES)},"
                f" got {x.shape}")
        n = x.shape[0]
        if n == 0:
            raise DatasetError("the dataset is empty (0 samples)")
        if labels.shape != (n, ROTOR_DIM):
            raise DatasetColumnsError(
                f"labels must have shape ({n}, {ROTOR_DIM}) with columns "
                f"{list(LABEL_COLUMNS)}, got {labels.shape}")
        _check_finite("x", x)
        _check_finite("labels", labels)
        arrays = {"x": x, "labels": labels}
        if self.d_true is not None:
            d_true = np.array(self.d_true, dtype=float)
            if d_true.shape != (n, ROTOR_DIM):
                raise DatasetColumnsError(
                    f"d_true must have shape ({n}, {ROTOR_DIM}), got {d_true.shape}")
            _check_finite("d_true", d_true)
            arrays["d_true"] = d_true
        if self.group is not None:
            group = np.array(self.group)
            if group.shape != (n,) or not np.issubdtype(group.dtype, np.integer):
                raise DatasetError(
                    f"group must be an integer array of shape ({n},), got {group.dtype} "
                    f"{group.shape}")
            arrays["group"] = group.astype(np.int64)
        bound = self.label_error_bound
        if not (isinstance(bound, (int, float)) and math.isfinite(bound) and bound >= 0):
            raise DatasetError(f"label_error_bound must be a finite number >= 0, got {bound!r}")
        if self.label_kind == "true" and bound != 0:
            raise DatasetError(
                f"true labels have label_error_bound 0, got {bound!r} (use label_kind "
                "'estimated' for estimator outputs)")
        for name, arr in arrays.items():
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "label_error_bound", float(bound))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def inputs(self) -> np.ndarray:
        """Network inputs z (N, 4) = x[:, [0, 1, 3, 4]]."""
        return self.x[:, list(INPUT_INDICES)]

    def subset(self, index: np.ndarray, note: str | None = None) -> Dataset:
        """The samples selected by an index or boolean mask (provenance notes the slice)."""
        index = np.asarray(index)
        prov = dict(self.provenance)
        if note:
            prov["subset"] = note
        sel = index if index.dtype != bool else np.flatnonzero(index)
        if sel.size == 0:
            raise DatasetError(f"the subset {note or ''} selects no samples")
        return Dataset(
            self.x[sel], self.labels[sel], self.label_kind,
            None if self.d_true is None else self.d_true[sel],
            None if self.group is None else self.group[sel], self.label_error_bound, prov)

    def groups(self, ids) -> Dataset:
        """The samples of the given group ids (e.g. flights); DatasetError if there are none."""
        if self.group is None:
            raise DatasetError("this dataset has no group column to select flights from")
        ids = [int(i) for i in np.atleast_1d(ids)]
        return self.subset(np.isin(self.group, ids), note=f"groups {ids}")

    def in_domain(self, domain: Box = LEARNING_DOMAIN) -> np.ndarray:
        """Boolean (N,): whether each sample's inputs lie in the (learning) domain."""
        return domain.contains(self.inputs)

    def to_meta(self) -> dict:
        return {
            "format": DATASET_FORMAT, "columns": {k: v for k, v in COLUMNS.items()
                                                  if k != "d_true" or self.d_true is not None},
            "label_kind": self.label_kind, "label_error_bound": self.label_error_bound,
            "n_samples": len(self), "provenance": self.provenance,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the dataset atomically (temp file renamed into place)."""
        path = Path(path)
        arrays = {"x": self.x, "labels": self.labels}
        if self.d_true is not None:
            arrays["d_true"] = self.d_true
        if self.group is not None:
            arrays["group"] = self.group
        meta = json.dumps(self.to_meta(), sort_keys=True, default=json_default)
        atomic_savez(path, meta=np.array(meta), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Dataset:
        """Read and validate a dataset file; DatasetError (or a subclass) naming the problem."""
        path = Path(path)
        if not path.exists():
            raise DatasetMissingError(f"dataset file {path} does not exist")
        if path.stat().st_size == 0:
            raise DatasetError(f"dataset file {path} is empty (0 bytes)")
        try:
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                meta = json.loads(str(z["meta"])) if "meta" in files else None
                arrays = {k: z[k] for k in files if k != "meta"}
        except Exception as exc:  # zip, pickle or JSON errors: the file is corrupt
            raise DatasetError(f"dataset file {path} is corrupt: {exc}") from exc
        if not isinstance(meta, dict) or meta.get("format") != DATASET_FORMAT:
            found = meta.get("format") if isinstance(meta, dict) else None
            raise DatasetError(
                f"dataset file {path} has format {found!r}, expected {DATASET_FORMAT!r}")
        columns = meta.get("columns", {})
        for name in ("x", "labels", "d_true"):
            if name in arrays and columns.get(name) != COLUMNS[name]:
                raise DatasetColumnsError(
                    f"dataset file {path}: columns of {name} are {columns.get(name)}, the "
                    f"learner expects {COLUMNS[name]}")
        for name in ("x", "labels"):
            if name not in arrays:
                raise DatasetColumnsError(f"dataset file {path} has no {name!r} array "
                                          f"(arrays: {sorted(arrays)})")
        unknown = set(arrays) - {"x", "labels", "d_true", "group"}
        if unknown:
            raise DatasetColumnsError(f"dataset file {path} has unexpected arrays "
                                      f"{sorted(unknown)}")
        try:
            return cls(arrays["x"], arrays["labels"], meta.get("label_kind"),
                       arrays.get("d_true"), arrays.get("group"),
                       meta.get("label_error_bound", 0.0), meta.get("provenance", {}))
        except DatasetColumnsError as exc:
            raise DatasetColumnsError(f"dataset file {path}: {exc}") from None
        except DatasetError as exc:
            raise DatasetError(f"dataset file {path}: {exc}") from None


def _check_finite(name: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise DatasetError(f"{name} has non-finite values (first at sample {row}: {a[row]})")




def grid_states(spacing: float, rng: np.random.Generator,
                domain: Box = LEARNING_DOMAIN) -> np.ndarray:
    """States (N, 6) on a regular grid of the domain in the inputs, spacing <= ``spacing``.

    Each axis gets the fewest equal steps not exceeding the spacing (m or m/s), boundary
    included; phi and phidot (unseen by the model) are drawn uniform over X.
    """
    if not (isinstance(spacing, (int, float)) and math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"grid spacing must be a positive number, got {spacing!r}")
    axes = [np.linspace(lo, hi, max(2, math.ceil((hi - lo) / spacing - 1e-9) + 1))
            for lo, hi in zip(domain.lo, domain.hi, strict=True)]
    mesh = np.meshgrid(*axes, indexing="ij")
    n = mesh[0].size
    x = np.empty((n, STATE_DIM))
    for j, i in enumerate(INPUT_INDICES):
        x[:, i] = mesh[j].ravel()
    for i in (2, 5):
        x[:, i] = rng.uniform(STATE_SET.lo[i], STATE_SET.hi[i], size=n)
    return x


def true_label_dataset(x: np.ndarray, sign: float = DEFAULT_SIGN,
                       provenance: dict | None = None) -> Dataset:
    """A dataset labelled with the true d (``true_disturbance``) at the states x (N, 6)."""
    d = true_disturbance(np.asarray(x, dtype=float), sign)
    prov = {"labels": "decm_mj.dynamics.disturbance.true_disturbance", "disturbance_sign": sign,
            **(provenance or {})}
    return Dataset(x, d, "true", d_true=d, provenance=prov)


__all__ = [
    "COLUMNS", "DATASET_FORMAT", "LABEL_COLUMNS", "LABEL_KINDS", "Dataset",
    "DatasetColumnsError", "DatasetError", "DatasetMissingError", "grid_states",
    "true_label_dataset",
]
