"""A learned model as plain float64 weights: numpy, numba and casadi evaluation, file format.

The model is the MLP d_hat(z) = W_K act(... act(W_1 z + b_1) ...) + b_K on z = [p_x, p_z,
v_x, v_z] (state indices 0, 1, 3, 4); states x (..., 6) map to d_hat (..., 2), N. The
zero model ("none") is the same object with a single zero affine layer, so every consumer
(control loop, numba kernels, planner) handles all learning cases alike.

Three evaluators of one formula (they agree to rounding; tests check 1e-9):

* ``model(x)``: numpy, batched, (..., 6) -> (..., 2);
* :func:`mlp_forward` (numba, one state, no allocation) with ``model.numba_params``;
* ``model.casadi_expression(x_sym)``: a casadi (2, 1) expression of a (6,) SX/MX symbol,
  and ``model.casadi_function()``, the same wrapped as a casadi Function (MX graph with
  dense constant matrices: cheap to build and to differentiate, for the planner).

Artifact: ``.npz`` with ``W0..W{K-1}``, ``b0..b{K-1}`` and a JSON ``meta`` string holding
``format``, ``architecture`` (layer sizes, activation, input indices) and whatever the
trainer records (L, input scaling, provenance, metrics, the uniform error bound).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from decm_mj.fileio import atomic_savez
from decm_mj.learning.domain import INPUT_DIM, INPUT_INDICES, OUTPUT_DIM
from decm_mj.params import STATE_DIM

MODEL_FORMAT = "decm-mj-learned-model/1"
ACTIVATION_CODES = {"softplus": 0, "tanh": 1}


class LearnedModelError(ValueError):
    """A learned-model file that is corrupt or from a different architecture or format."""


class ModelArtifactMissingError(LearnedModelError, FileNotFoundError):
    """The model artifact does not exist (the message names the command regenerating it)."""


def _softplus_np(a: np.ndarray) -> np.ndarray:
    return np.maximum(a, 0.0) + np.log1p(np.exp(-np.abs(a)))


@numba.njit(cache=True, fastmath=False)
def mlp_forward(activation: int, table: np.ndarray, params: np.ndarray, x: np.ndarray,
                out: np.ndarray) -> None:
    """d_hat for one state x (6,) into out (2,). Numba kernel, no allocation beyond scratch.

    table (K, 4) int64 rows (n_in, n_out, weight offset, bias offset) into the flat float64
    params; activation 0 = softplus, 1 = tanh; the inputs are x[0], x[1], x[3], x[4].
    """
    width = 1
    for k in range(table.shape[0]):
        width = max(width, table[k, 0], table[k, 1])
    h = np.empty(width)
    g = np.empty(width)
    h[0], h[1], h[2], h[3] = x[0], x[1], x[3], x[4]
    K = table.shape[0]
    for k in range(K):
        n_in, n_out, wo, bo = table[k, 0], table[k, 1], table[k, 2], table[k, 3]
        for i in range(n_out):
            s = params[bo + i]
            row = wo + i * n_in
            for j in range(n_in):
                s += params[row + j] * h[j]
            if k < K - 1:
                if activation == 0:
                    s = max(s, 0.0) + np.log1p(np.exp(-abs(s)))
                else:
                    s = np.tanh(s)
            g[i] = s
        for i in range(n_out):
            h[i] = g[i]
    out[0] = h[0]
    out[1] = h[1]


@dataclass(frozen=True)
class ExportedMLP:
    """Float64 weights W_k (out, in) and biases b_k (out,) of the learned model.

    activation: ``"softplus"`` or ``"tanh"`` (between layers; the last layer is affine);
    meta: the artifact's JSON metadata (architecture, L, provenance, metrics, UEB).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str = "softplus"
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATION_CODES:
            raise LearnedModelError(
                f"unknown activation {self.activation!r}; valid: {', '.join(ACTIVATION_CODES)}")
        Ws = tuple(np.array(W, dtype=float) for W in self.weights)
        bs = tuple(np.array(b, dtype=float) for b in self.biases)
        if len(Ws) == 0 or len(Ws) != len(bs):
            raise LearnedModelError(
                f"need one bias per weight matrix and at least one layer, got {len(Ws)} "
                f"weights and {len(bs)} biases")
        n_in = INPUT_DIM
        for k, (W, b) in enumerate(zip(Ws, bs, strict=True)):
            if W.ndim != 2 or W.shape[1] != n_in or b.shape != (W.shape[0],):
                raise LearnedModelError(
                    f"layer {k}: weight {W.shape} and bias {b.shape} do not chain from "
                    f"{n_in} inputs")
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
                raise LearnedModelError(f"layer {k} has non-finite weights")
            n_in = W.shape[0]
            W.setflags(write=False)
            b.setflags(write=False)
        if n_in != OUTPUT_DIM:
            raise LearnedModelError(f"the last layer has {n_in} outputs, expected {OUTPUT_DIM}")
        object.__setattr__(self, "weights", Ws)
        object.__setattr__(self, "biases", bs)

    # ----- construction -------------------------------------------------------------
    @classmethod
    def zero(cls) -> ExportedMLP:
        """The zero model d_hat = 0 ("none": no learning)."""
        return cls((np.zeros((OUTPUT_DIM, INPUT_DIM)),), (np.zeros(OUTPUT_DIM),),
                   meta={"name": "none", "lipschitz": 0.0})

    @classmethod
    def from_network(cls, net, meta: dict | None = None) -> ExportedMLP:
        """Export a finalized :class:`~decm_mj.learning.network.SNMLP`."""
        if not getattr(net, "finalized", False):
            raise RuntimeError("finalize() the network before exporting it")
        layers = net.affine_layers()
        return cls(tuple(W for W, _ in layers), tuple(b for _, b in layers),
                   net.config.activation, meta=dict(meta or {}))

    # ----- properties ---------------------------------------------------------------
    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (INPUT_DIM, *(W.shape[0] for W in self.weights))

    @property
    def architecture(self) -> dict:
        """What must match for two models to be interchangeable weight sets."""
        return {"layer_sizes": list(self.layer_sizes), "activation": self.activation,
                "input_indices": list(INPUT_INDICES)}

    def spectral_norms(self) -> list[float]:
        """Exact ||W_k||_2 (SVD) of every layer."""
        return [float(np.linalg.norm(W, 2)) for W in self.weights]

    def lipschitz_bound(self) -> float:
        """prod_k ||W_k||_2: a Lipschitz constant of d_hat in z (Euclidean norms)."""
        return float(np.prod(self.spectral_norms()))

    def fingerprint(self) -> str:
        """A stable identity of the function: name plus a hash of architecture and weights."""
        h = hashlib.sha256(json.dumps(self.architecture, sort_keys=True).encode())
        for W, b in zip(self.weights, self.biases, strict=True):
            h.update(np.ascontiguousarray(W).tobytes())
            h.update(np.ascontiguousarray(b).tobytes())
        return f"{self.meta.get('name', 'mlp')}-{h.hexdigest()[:16]}"

    @property
    def n_parameters(self) -> int:
        return int(sum(W.size + b.size for W, b in zip(self.weights, self.biases, strict=True)))

    # ----- numpy --------------------------------------------------------------------
    def _act(self, a: np.ndarray) -> np.ndarray:
        return _softplus_np(a) if self.activation == "softplus" else np.tanh(a)

    def from_inputs(self, z: np.ndarray) -> np.ndarray:
        """d_hat for network inputs z (..., 4) -> (..., 2), N."""
        z = np.asarray(z, dtype=float)
        if z.ndim == 0 or z.shape[-1] != INPUT_DIM:
            raise ValueError(f"model inputs must have shape (..., {INPUT_DIM}), got {z.shape}")
        h = z
        K = len(self.weights)
        for k, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ W.T + b
            if k < K - 1:
                h = self._act(h)
        return h

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """d_hat for states x (..., 6) -> (..., 2), N."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != STATE_DIM:
            raise ValueError(f"states must have shape (..., {STATE_DIM}), got {x.shape}")
        return self.from_inputs(x[..., list(INPUT_INDICES)])

    # ----- numba --------------------------------------------------------------------
    @property
    def numba_params(self) -> tuple[int, np.ndarray, np.ndarray]:
        """(activation code, layer table (K, 4) int64, flat params float64) for
        :func:`mlp_forward`; computed once per model."""
        cached = self.__dict__.get("_numba_params")
        if cached is None:
            rows, chunks, off = [], [], 0
            for W, b in zip(self.weights, self.biases, strict=True):
                rows.append((W.shape[1], W.shape[0], off, off + W.size))
                chunks += [W.ravel(), b]
                off += W.size + b.size
            table = np.array(rows, dtype=np.int64)
            params = np.ascontiguousarray(np.concatenate(chunks))
            table.setflags(write=False)
            params.setflags(write=False)
            cached = (ACTIVATION_CODES[self.activation], table, params)
            object.__setattr__(self, "_numba_params", cached)
        return cached

    def evaluate_one(self, x: np.ndarray) -> np.ndarray:
        """d_hat for one state (6,) through the numba kernel, (2,)."""
        act, table, params = self.numba_params
        out = np.empty(OUTPUT_DIM)
        mlp_forward(act, table, params, np.ascontiguousarray(x, dtype=float), out)
        return out

    # ----- casadi -------------------------------------------------------------------
    def casadi_expression(self, x_sym):
        """d_hat as a casadi (2, 1) expression of a state symbol x_sym (6 entries, SX or MX)."""
        import casadi as ca

        if x_sym.numel() != STATE_DIM:
            raise ValueError(f"x_sym must have {STATE_DIM} entries, got shape {x_sym.shape}")
        x_col = ca.reshape(x_sym, STATE_DIM, 1)
        h = ca.vertcat(*[x_col[i] for i in INPUT_INDICES])
        K = len(self.weights)
        for k, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = ca.mtimes(ca.DM(W), h) + ca.DM(b)
            if k < K - 1:
                h = (ca.fmax(h, 0) + ca.log1p(ca.exp(-ca.fabs(h)))
                     if self.activation == "softplus" else ca.tanh(h))
        return h

    def casadi_function(self, name: str = "d_hat"):
        """A casadi Function x (6,) -> d_hat (2,) built on an MX symbol."""
        import casadi as ca

        x = ca.MX.sym("x", STATE_DIM)
        return ca.Function(name, [x], [self.casadi_expression(x)], ["x"], ["d_hat"])

    # ----- file format --------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the artifact atomically (temp file renamed into place)."""
        path = Path(path)
        meta = dict(self.meta)
        meta["format"] = MODEL_FORMAT
        meta["architecture"] = self.architecture
        arrays = {f"W{k}": W for k, W in enumerate(self.weights)}
        arrays.update({f"b{k}": b for k, b in enumerate(self.biases)})
        atomic_savez(path, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, expected_architecture: dict | None = None,
             regenerate_hint: str | None = None) -> ExportedMLP:
        """Read an artifact; LearnedModelError if it is corrupt, of another format, or its
        architecture differs from its own record or from ``expected_architecture``
        (layer_sizes / activation / input_indices). A missing file raises
        ModelArtifactMissingError naming ``regenerate_hint`` (the command to run)."""
        path = Path(path)
        if not path.exists():
            hint = f"; regenerate it with `{regenerate_hint}`" if regenerate_hint else ""
            raise ModelArtifactMissingError(f"learned-model file {path} does not exist{hint}")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                files = set(z.files)
                arrays = {k: z[k] for k in files if k != "meta"}
        except Exception as exc:  # zip, key or JSON errors
            raise LearnedModelError(f"learned-model file {path} is corrupt: {exc}") from exc
        if meta.get("format") != MODEL_FORMAT:
            raise LearnedModelError(
                f"learned-model file {path} has format {meta.get('format')!r}, expected "
                f"{MODEL_FORMAT!r} (a file of another kind or version?)")
        arch = meta.get("architecture") or {}
        try:
            sizes = [int(s) for s in arch["layer_sizes"]]
            activation = arch["activation"]
            indices = [int(i) for i in arch["input_indices"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise LearnedModelError(
                f"learned-model file {path} has no valid architecture record: {exc}") from None
        if indices != list(INPUT_INDICES):
            raise LearnedModelError(
                f"learned-model file {path} takes state indices {indices}; this learner uses "
                f"{list(INPUT_INDICES)}")
        K = len(sizes) - 1
        expected_keys = {f"W{k}" for k in range(K)} | {f"b{k}" for k in range(K)}
        if set(arrays) != expected_keys:
            raise LearnedModelError(
                f"learned-model file {path}: arrays {sorted(arrays)} do not match its "
                f"architecture {sizes} (expected {sorted(expected_keys)})")
        for k in range(K):
            want = (sizes[k + 1], sizes[k])
            if arrays[f"W{k}"].shape != want or arrays[f"b{k}"].shape != (sizes[k + 1],):
                raise LearnedModelError(
                    f"learned-model file {path}: layer {k} has weight {arrays[f'W{k}'].shape}"
                    f" and bias {arrays[f'b{k}'].shape}, its architecture says {want}")
        try:
            model = cls(tuple(arrays[f"W{k}"] for k in range(K)),
                        tuple(arrays[f"b{k}"] for k in range(K)), activation, meta)
        except LearnedModelError as exc:
            raise LearnedModelError(f"learned-model file {path}: {exc}") from None
        if expected_architecture is not None:
            want = {k: expected_architecture[k] for k in expected_architecture}
            have = {k: model.architecture.get(k) for k in want}
            if {k: list(v) if isinstance(v, tuple) else v for k, v in want.items()} != have:
                raise LearnedModelError(
                    f"learned-model file {path} has architecture {have}, expected {want}")
        return model


__all__ = [
    "ACTIVATION_CODES", "MODEL_FORMAT", "ExportedMLP", "LearnedModelError",
    "ModelArtifactMissingError", "mlp_forward",
]
