"""Deterministic training of the spectral-normalized MLP (float32), with early stopping.

Adam on the mean squared error of both components, minibatches drawn by a seeded
generator, a held-out validation split (its size a setting) for early stopping and a
plateau learning-rate schedule; the best validation state is restored at the end. The
trained network is then finalized (float64, exact spectral-norm correction) and exported.
Two runs with the same data, configuration and seed give identical weights (single
thread, deterministic algorithms).
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from tqdm.auto import tqdm

from decm_mj.learning.domain import INPUT_DIM, OUTPUT_DIM
from decm_mj.learning.export import ExportedMLP
from decm_mj.learning.network import SNMLP, NetworkConfig


@dataclass(frozen=True)
class TrainingConfig:
    """Optimisation settings.

    seed: initialisation, split and minibatch order; max_epochs: passes over the training
    split; batch_size: samples per step; learning_rate: Adam's initial step; min_learning_rate:
    the plateau schedule stops halving below it; lr_patience: epochs without a validation
    improvement before the rate is halved; patience: epochs without improvement before
    stopping early; validation_fraction: share of the samples held out; threads: torch
    threads (1 or 2 on this machine); progress: show a tqdm bar.
    """

    seed: int = 0
    max_epochs: int = 300
    batch_size: int = 256
    learning_rate: float = 3e-3
    min_learning_rate: float = 1e-5
    lr_patience: int = 8
    patience: int = 30
    validation_fraction: float = 0.1
    threads: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("max_epochs", "batch_size", "lr_patience", "patience"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("learning_rate", "min_learning_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (0.0 < self.validation_fraction < 1.0):
            raise ValueError(
                f"validation_fraction must lie in (0, 1), got {self.validation_fraction!r}")
        if self.threads not in (1, 2):
            raise ValueError(f"threads must be 1 or 2 on this machine, got {self.threads!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class TrainingResult:
    """The finalized torch network, its float64 export and the training record.

    history: per epoch, training and validation MSE (N^2) and the learning rate;
    best_epoch: the epoch whose state was restored (0-based); train_seconds: wall time.
    """

    network: SNMLP
    model: ExportedMLP
    history: dict = field(default_factory=dict)
    best_epoch: int = 0
    best_validation_mse: float = float("nan")
    epochs_run: int = 0
    stopped_early: bool = False
    train_seconds: float = 0.0
    n_train: int = 0
    n_validation: int = 0

    def record(self) -> dict:
        """JSON-able summary for the artifact's provenance."""
        return {
            "best_epoch": self.best_epoch, "best_validation_mse": self.best_validation_mse,
            "epochs_run": self.epochs_run, "stopped_early": self.stopped_early,
            "train_seconds": self.train_seconds, "n_train": self.n_train,
            "n_validation": self.n_validation,
            "final_train_mse": self.history["train_mse"][-1] if self.history else None,
        }


@contextlib.contextmanager
def _torch_settings(threads: int):
    """Single- (or two-) thread deterministic torch for the duration of the block."""
    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)


def split_indices(n: int, validation_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded random split of range(n) into (train, validation) index arrays."""
    if n < 2:
        raise ValueError(f"need at least 2 samples to split off a validation set, got {n}")
    n_val = min(n - 1, max(1, round(n * validation_fraction)))
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def _mse(net: SNMLP, z: torch.Tensor, y: torch.Tensor, batch: int = 8192) -> float:
    with torch.no_grad():
        total = 0.0
        for i in range(0, z.shape[0], batch):
            total += float(((net(z[i:i + batch]) - y[i:i + batch]) ** 2).sum())
    return total / (z.shape[0] * OUTPUT_DIM)


def train_network(z: np.ndarray, labels: np.ndarray, net_config: NetworkConfig,
                  config: TrainingConfig = TrainingConfig(),
                  meta: dict | None = None) -> TrainingResult:
    """Train an SN-MLP on inputs z (N, 4) and labels (N, 2) N; return the finalized result.

    meta is stored in the exported model (with the network and training settings added).
    """
    z = np.asarray(z, dtype=float)
    labels = np.asarray(labels, dtype=float)
    if z.ndim != 2 or z.shape[1] != INPUT_DIM:
        raise ValueError(f"training inputs must have shape (N, {INPUT_DIM}), got {z.shape}")
    if labels.shape != (z.shape[0], OUTPUT_DIM):
        raise ValueError(
            f"labels must have shape ({z.shape[0]}, {OUTPUT_DIM}), got {labels.shape}")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(labels))):
        raise ValueError("training inputs or labels contain non-finite values")
    tr, va = split_indices(z.shape[0], config.validation_fraction, config.seed)
    start = time.perf_counter()
    with _torch_settings(config.threads):
        net = SNMLP(net_config, seed=config.seed)
        zt = torch.tensor(z[tr], dtype=torch.float32)
        yt = torch.tensor(labels[tr], dtype=torch.float32)
        zv = torch.tensor(z[va], dtype=torch.float32)
        yv = torch.tensor(labels[va], dtype=torch.float32)
        opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
        gen = torch.Generator().manual_seed(config.seed + 1)
        history = {"train_mse": [], "validation_mse": [], "learning_rate": []}
        best = (math.inf, -1, None)
        lr = config.learning_rate
        since_best = since_lr = 0
        stopped = False
        bar = tqdm(range(config.max_epochs), desc="train", unit="epoch",
                   disable=not config.progress, leave=False)
        for epoch in bar:
            net.train()
            perm = torch.randperm(zt.shape[0], generator=gen)
            total = 0.0
            for i in range(0, zt.shape[0], config.batch_size):
                idx = perm[i:i + config.batch_size]
                opt.zero_grad(set_to_none=True)
                loss = ((net(zt[idx]) - yt[idx]) ** 2).mean()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * idx.shape[0]
            net.eval()
            val = _mse(net, zv, yv)
            history["train_mse"].append(total / zt.shape[0])
            history["validation_mse"].append(val)
            history["learning_rate"].append(lr)
            bar.set_postfix(train=f"{total / zt.shape[0]:.2e}", val=f"{val:.2e}", lr=f"{lr:.1e}")
            if val < best[0]:
                best = (val, epoch, copy.deepcopy(net.state_dict()))
                since_best = since_lr = 0
            else:
                since_best += 1
                since_lr += 1
            if since_best >= config.patience:
                stopped = True
                break
            if since_lr >= config.lr_patience:
                since_lr = 0
                if lr / 2 < config.min_learning_rate:
                    stopped = True
                    break
                lr /= 2
                for g in opt.param_groups:
                    g["lr"] = lr
        bar.close()
        net.load_state_dict(best[2])
        norms = net.finalize()
    seconds = time.perf_counter() - start
    model_meta = dict(meta or {})
    model_meta["network"] = net_config.to_dict()
    model_meta["training"] = config.to_dict()
    model_meta["layer_spectral_norms"] = norms
    model = ExportedMLP.from_network(net, meta=model_meta)
    return TrainingResult(
        network=net, model=model, history=history, best_epoch=best[1],
        best_validation_mse=best[0], epochs_run=len(history["train_mse"]),
        stopped_early=stopped, train_seconds=seconds, n_train=len(tr), n_validation=len(va))


__all__ = ["TrainingConfig", "TrainingResult", "split_indices", "train_network"]
