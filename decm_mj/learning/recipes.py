"""How each named learned model is made: build the data, train, check, evaluate, save.

:func:`train_model` is the library function behind ``decm-mj train --model NAME``.
Recipes (one per trained model; "none" is the zero model and needs no training):

* ``good``: the true d (``true_disturbance``, sign -1 unless asked otherwise) on a regular
  grid of the learning domain, spacing 0.2 in every input coordinate (600 831 samples),
* ``moderate``: all samples of the exploration dataset (estimated labels),
* ``poor``: the first exploration flight only (group 0; without a group column, the first
  ninth of the samples).

Every artifact records: architecture, L and the certified product of exact spectral norms
(<= L, checked here), input scaling, data provenance (file hash, size, label kind),
training record, RMSE per component against the true d on a held-out uniform sample of the
learning domain (and the zero model's), and the uniform error bound (labels + EEB, and with
the true d kept aside when the dataset has it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from decm_mj.dynamics.disturbance import DEFAULT_SIGN, true_disturbance
from decm_mj.fileio import sha256_file, user_cache_dir
from decm_mj.learning import (
    LEARNED_DIR,
    LEARNING_CASES,
    TRAINED_MODEL_NAMES,
    USER_LEARNED_DIR,
)
from decm_mj.learning.dataset import (
    DEFAULT_EXPLORATION_DATASET,
    Dataset,
    DatasetError,
    grid_states,
    true_label_dataset,
)
from decm_mj.learning.domain import LEARNING_DOMAIN, sample_domain_states
from decm_mj.learning.export import ExportedMLP
from decm_mj.learning.network import NetworkConfig
from decm_mj.learning.train import TrainingConfig, train_network
from decm_mj.learning.ueb import uniform_error_bound
from decm_mj.params import DisturbanceBounds

#: Seed offset of the held-out evaluation sample (distinct from any training seed).
EVALUATION_SEED = 20_261_213


def model_path(name: str) -> Path:
    """The shipped artifact of a trained model, ``decm_mj/data/learned/<name>.npz`` (what
    ``load_learned_model(name)`` reads; written only by the developer command
    ``decm-mj train --model NAME --to-package``)."""
    check_model_name(name, TRAINED_MODEL_NAMES)
    return LEARNED_DIR / f"{name}.npz"


def user_model_path(name: str) -> Path:
    """Where ``decm-mj train --model NAME`` writes without ``--out``:
    ``learned/<name>.npz`` in the user cache (:func:`decm_mj.fileio.user_cache_dir`; read
    back, also from the old ``models/`` folder, by
    :func:`decm_mj.learning.user_learned_model`)."""
    check_model_name(name, TRAINED_MODEL_NAMES)
    return user_cache_dir(USER_LEARNED_DIR, f"{name}.npz")


def check_model_name(name: str, valid: tuple[str, ...] = LEARNING_CASES) -> str:
    if name not in valid:
        raise ValueError(f"unknown learned model {name!r}; valid: {', '.join(valid)}")
    return name


#: The learner's architecture for every trained model (measured on this machine, one thread):
#: * tanh, not the authors' softplus: both are smooth and 1-Lipschitz, but softplus has
#:   slope <= 1/2 wherever it is not nearly linear, so a spectral-normalized softplus
#:   network leaves most of its Lipschitz budget unused (10 epochs on 50k samples, L = 4:
#:   RMSE 0.116 softplus against 0.026 tanh);
#: * width 64: wider layers learn worse under the per-layer norm budget (same test: 0.032
#:   for 128-128-64-16, 0.055 for the authors' 256-256-64-8) and cost more in the planner
#:   and the control loop (9.7k parameters against 83k);
#: * L = 4 = the paper's L_d (the true d has Lipschitz constant 3.44 on the domain). On the
#:   good data, L = 4 / 5 / 6 (150 / 100 / 100 epochs) gave held-out RMSE 0.0084 / 0.0041 /
#:   0.0027 but uniform error bounds 2.15 / <= 2.27 / <= 2.35 N: the bound is dominated by
#:   (L_d + L) times the data's covering radius, so the smallest L that fits well wins.
DEFAULT_NETWORK = NetworkConfig(hidden=(64, 64, 64, 16), activation="tanh", lipschitz=4.0)
DEFAULT_TRAINING = TrainingConfig(max_epochs=150, batch_size=1024, learning_rate=3e-3,
                                  lr_patience=6, patience=20)


@dataclass(frozen=True)
class ModelRecipe:
    """How one named model is built: data selection, network and training settings."""

    name: str
    description: str
    network: NetworkConfig = DEFAULT_NETWORK
    training: TrainingConfig = DEFAULT_TRAINING
    grid_spacing: float | None = None          # true-d grid (good)
    groups: tuple[int, ...] | None = None      # flights kept (poor); None: all
    fallback_fraction: float = 1.0             # share kept when there is no group column


RECIPES: dict[str, ModelRecipe] = {
    "good": ModelRecipe("good", "true d on a grid of the learning domain", grid_spacing=0.2),
    "moderate": ModelRecipe("moderate", "all nine exploration flights, estimated labels"),
    "poor": ModelRecipe("poor", "one exploration flight, estimated labels", groups=(0,),
                        fallback_fraction=1.0 / 9.0),
}




def build_dataset(recipe: ModelRecipe, dataset_path: Path | None, seed: int,
                  sign: float = DEFAULT_SIGN) -> tuple[Dataset, dict]:
    """The training data of a recipe and a record of where they came from."""
    if recipe.grid_spacing is not None:
        x = grid_states(recipe.grid_spacing, np.random.default_rng(seed))
        data = true_label_dataset(x, sign, provenance={
            "generator": "decm_mj.learning.dataset.grid_states", "grid_spacing":
                recipe.grid_spacing, "seed": seed, "domain": [list(LEARNING_DOMAIN.lower),
                                                              list(LEARNING_DOMAIN.upper)]})
        return data, {"source": "generated", **data.provenance}
    path = Path(dataset_path) if dataset_path is not None else DEFAULT_EXPLORATION_DATASET
    if not path.exists():
        raise DatasetError(
            f"the {recipe.name!r} model trains on the exploration dataset {path}, which does "
            f"not exist; generate it with `decm-mj explore` (or pass dataset=PATH)")
    full = Dataset.load(path)
    record = {"source": str(path), "sha256": sha256_file(path), "n_file": len(full),
              "label_kind": full.label_kind, "label_error_bound": full.label_error_bound,
              "file_provenance": full.provenance}
    if recipe.groups is None:
        return full, record
    if full.group is not None:
        data = full.groups(recipe.groups)
        record["selection"] = f"groups {list(recipe.groups)}"
    else:
        n = max(2, math.ceil(len(full) * recipe.fallback_fraction))
        data = full.subset(np.arange(min(n, len(full))), note=f"first {n} samples")
        record["selection"] = f"first {n} of {len(full)} samples (no group column)"
    return data, record


def rmse_on_states(model, x: np.ndarray, sign: float = DEFAULT_SIGN) -> dict:
    """RMSE per component (N) of a model against the true d at states x (N, 6) (e.g. along a
    plan), the largest error, and the zero model's RMSE there for reference."""
    x = np.asarray(x, dtype=float)
    d = true_disturbance(x, sign)
    err = np.asarray(model(x)) - d
    return {"rmse": np.sqrt((err ** 2).mean(axis=0)).tolist(),
            "max_abs_error": float(np.abs(err).max()),
            "zero_model_rmse": np.sqrt((d ** 2).mean(axis=0)).tolist()}


def held_out_rmse(model, n: int = 20_000, seed: int = EVALUATION_SEED,
                  sign: float = DEFAULT_SIGN) -> dict:
    """:func:`rmse_on_states` on n states uniform over the learning domain (seeded)."""
    x = sample_domain_states(n, np.random.default_rng(seed))
    return {"n": n, "seed": seed, **rmse_on_states(model, x, sign)}


def train_model(model_name: str, out: str | Path | None = None,
                dataset: str | Path | None = None, seed: int = 0,
                  lipschitz: float | None = None, max_epochs: int | None = None,
                  disturbance_sign: float = DEFAULT_SIGN, progress: bool = True,
                  threads: int = 1, eval_samples: int = 20_000,
                  network: NetworkConfig | None = None, training: TrainingConfig | None = None,
                  ueb_options: dict | None = None) -> Path:
    """Train the named model and write its artifact to ``out`` (default
    :func:`user_model_path`; the package's own models are never written by default).

    dataset: the exploration dataset for moderate/poor (default
    :data:`DEFAULT_EXPLORATION_DATASET`); lipschitz overrides L; network / training override
    the recipe's settings; ueb_options go to :func:`~decm_mj.learning.ueb.sup_cone_field`.
    Returns the artifact path.
    """
    check_model_name(model_name, TRAINED_MODEL_NAMES)
    recipe = RECIPES[model_name]
    net_config = network or recipe.network
    if lipschitz is not None:
        net_config = replace(net_config, lipschitz=lipschitz)
    train_config = replace(training or recipe.training, seed=seed, progress=progress,
                           threads=threads)
    if max_epochs is not None:
        train_config = replace(train_config, max_epochs=max_epochs)
    data, data_record = build_dataset(recipe, dataset, seed, disturbance_sign)
    sign = float(data.provenance.get("disturbance_sign", disturbance_sign))
    start = time.perf_counter()
    result = train_network(data.inputs, data.labels, net_config, train_config)
    model = result.model
    certified = model.lipschitz_bound()
    if not certified <= net_config.lipschitz:
        raise RuntimeError(f"Lipschitz check failed: product of spectral norms {certified!r} "
                           f"exceeds L = {net_config.lipschitz!r}")
    metrics = {"held_out": held_out_rmse(model, eval_samples, EVALUATION_SEED + seed, sign)}
    fitted = np.asarray(model(data.x))
    metrics["train_rmse_vs_labels"] = np.sqrt(((fitted - data.labels) ** 2).mean(0)).tolist()
    if data.d_true is not None:
        metrics["train_rmse_vs_true"] = np.sqrt(((fitted - data.d_true) ** 2).mean(0)).tolist()
    bounds = DisturbanceBounds()
    ueb = uniform_error_bound(model, data.x, data.labels, lipschitz_d=bounds.lipschitz,
                              lipschitz_dhat=certified, bound_d=bounds.bound,
                              label_error_bound=data.label_error_bound, **(ueb_options or {}))
    ueb_record = {"labels_plus_eeb": ueb.to_dict(),
                  "note": ("value: the paper's Remark, max over the domain of min_i "
                           "(r_i + (L_d + L_dhat) ||z - z_i||), residuals r_i at the data from "
                           "the labels (with estimated labels the EEB, label_error_bound, is "
                           "added to every residual); trivial_bound = b_d + sup ||d_hat||; "
                           "tightest = the smaller")}
    if data.label_kind == "estimated" and data.d_true is not None:
        oracle = uniform_error_bound(model, data.x, data.d_true, lipschitz_d=bounds.lipschitz,
                                     lipschitz_dhat=certified, **(ueb_options or {}))
        ueb_record["true_labels"] = oracle.to_dict()
    from decm_mj.version import __version__

    meta = {
        "name": model_name, "description": recipe.description,
        "lipschitz": {"setting": net_config.lipschitz, "certified": certified,
                      "layer_spectral_norms": model.spectral_norms(),
                      "method": "product of exact spectral norms (SVD) of the exported "
                                "float64 weights on physical inputs (input scaling folded "
                                "into the first layer)"},
        "network": net_config.to_dict(), "training": train_config.to_dict(),
        "training_record": result.record(), "data": data_record,
        "n_train_samples": len(data), "disturbance_sign": sign,
        "metrics": metrics, "ueb": ueb_record, "ueb_value": ueb.value,
        "ueb_tightest": ueb.tightest,
        "versions": {"decm_mj": __version__, "torch": torch.__version__,
                     "numpy": np.__version__},
        "command": f"decm-mj train --model {model_name}",
        "total_seconds": time.perf_counter() - start,
    }
    model = ExportedMLP(model.weights, model.biases, model.activation, meta)
    path = Path(out) if out is not None else user_model_path(model_name)
    model.save(path)
    return path


def describe(model: ExportedMLP, path: Path | None = None) -> str:
    """A short table of a trained model's record."""
    m = model.meta
    held = m["metrics"]["held_out"]
    u = m["ueb"]["labels_plus_eeb"]
    rows = [
        ("model", m["name"] + (f"  ({path})" if path else "")),
        ("architecture", f"{model.layer_sizes} {model.activation}, {model.n_parameters} params"),
        ("samples", f"{m['n_train_samples']} ({m['data'].get('label_kind', 'true')} labels)"),
        ("L setting / certified", f"{m['lipschitz']['setting']:.4g} / "
                                  f"{m['lipschitz']['certified']:.12g}"),
        ("held-out RMSE (N)", " ".join(f"{v:.4f}" for v in held["rmse"])
         + "   zero model: " + " ".join(f"{v:.4f}" for v in held["zero_model_rmse"])),
        ("max |error| held-out", f"{held['max_abs_error']:.4f}"),
        ("UEB (N)", f"{u['value']:.4f} (attained >= {u['lower']:.4f}; L_d + L_dhat = "
                    f"{u['lipschitz_d'] + u['lipschitz_dhat']:.4g}, EEB {u['label_error_bound']}"
                    f", max residual {u['max_residual']:.4f}, {u['seconds']:.1f} s)"),
    ]
    if u.get("trivial_bound") is not None:
        rows.append(("b_d + sup ||d_hat||", f"{u['trivial_bound']:.4f} (sup ||d_hat|| = "
                                            f"{u['sup_dhat_norm']:.4f}; the smaller bound "
                                            f"holds: {u['tightest']:.4f})"))
    if "true_labels" in m["ueb"]:
        rows.append(("UEB, true d at data", f"{m['ueb']['true_labels']['value']:.4f}"))
    rec = m["training_record"]
    rows.append(("training", f"{rec['epochs_run']} epochs (best {rec['best_epoch']}), "
                             f"{rec['train_seconds']:.1f} s"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


__all__ = [
    "DEFAULT_EXPLORATION_DATASET", "DEFAULT_NETWORK", "DEFAULT_TRAINING", "LEARNED_DIR",
    "RECIPES", "TRAINED_MODEL_NAMES", "ModelRecipe", "build_dataset",
    "check_model_name", "describe", "held_out_rmse", "model_path", "rmse_on_states",
    "train_model", "user_model_path",
]
