"""The planner's dynamics model x' = f(x) + B (u + d_hat(x)) in casadi, and the
``DisturbanceModel`` protocol through which a learned d_hat enters it.

Why casadi expressions (not a casadi ``Callback``): the planner hands Ipopt exact first and
second derivatives of every constraint. A model written as a casadi expression graph (built
once from the network's weights) is differentiated by casadi's algorithmic differentiation,
expands to SX (fast virtual-machine evaluation) and needs no hand-written Jacobian or
Hessian; a ``Callback`` would run Python at every evaluation and would need its own
Jacobian (and Hessian, or a quasi-Newton approximation that slows Ipopt). A spectral-
normalized MLP of a few hundred units is a handful of matrix products and smooth
activations, so its expression graph is small.

A model is any object with

* ``casadi_expression(x_sym) -> casadi SX/MX (2, K)``: d_hat for K symbolic states given as
  the columns of ``x_sym`` (6, K) (K = 1 for a single state; the planner passes all
  collocation points at once, so a network's layers become a few matrix products; a model
  that only accepts one state (6, 1) also works, mapped over the points, but a large
  network is then several times slower to plan with),
* ``__call__(x) -> ndarray (..., 2)``: the same function in numpy for states (..., 6), N,
* ``fingerprint() -> str``: a stable identity of the function (e.g. a hash of the weights),
  used to key cached plans.

``None`` stands for d_hat = 0 everywhere. Optional: ``casadi_expand`` (bool) asks the
planner to expand the problem to a scalar SX graph (fast for small analytic models; the
default for models other than the ones here is no expansion, which keeps a network's dense
layers as matrix operations).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from decm_mj.dynamics.disturbance import DEFAULT_SIGN, PaperDisturbance
from decm_mj.learning import LEARNING_CASES, load_learned_model
from decm_mj.params import INPUT_DIM, STATE_DIM, QuadrotorParams


@runtime_checkable
class DisturbanceModel(Protocol):
    """A model d_hat(x) of the matched disturbance (N per rotor), usable by the planner."""

    def casadi_expression(self, x_sym): ...

    def __call__(self, x: np.ndarray) -> np.ndarray: ...

    def fingerprint(self) -> str: ...


@dataclass(frozen=True)
class ZeroModel:
    """d_hat = 0 (the nominal model, learning case "none")."""

    def casadi_expression(self, x_sym):
        k = x_sym.shape[1]
        return ca.SX.zeros(INPUT_DIM, k) if isinstance(x_sym, ca.SX) else ca.MX.zeros(
            INPUT_DIM, k)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.zeros((*np.shape(x)[:-1], INPUT_DIM))

    def fingerprint(self) -> str:
        return "zero"


@dataclass(frozen=True)
class PaperDisturbanceModel:
    """The paper's true d(x) (docs/run-contract.md) as a planning model: "plan with the true d".

    d(x) = s rho(p_x, p_z) 0.5 (v_x^2 + v_z^2) [1, 1], rho = 1 / ((p_x-5)^2 + (p_z-5)^2 + 1).
    """

    sign: float = DEFAULT_SIGN

    def __post_init__(self) -> None:
        PaperDisturbance(sign=self.sign)  # the plant's own check of the sign (+1 or -1)

    def casadi_expression(self, x_sym):
        px, pz, vx, vz = x_sym[0, :], x_sym[1, :], x_sym[3, :], x_sym[4, :]
        rho = 1.0 / ((px - 5.0) ** 2 + (pz - 5.0) ** 2 + 1.0)
        v = self.sign * rho * 0.5 * (vx ** 2 + vz ** 2)
        return ca.vertcat(v, v)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        rho = 1.0 / ((x[..., 0] - 5.0) ** 2 + (x[..., 1] - 5.0) ** 2 + 1.0)
        v = self.sign * rho * 0.5 * (x[..., 3] ** 2 + x[..., 4] ** 2)
        return np.stack([v, v], axis=-1)

    def fingerprint(self) -> str:
        return f"paper-disturbance(sign={self.sign:+.0f})"


_ACTIVATIONS = ("softplus", "tanh", "relu")


def _softplus_np(z: np.ndarray) -> np.ndarray:
    return np.maximum(z, 0.0) + np.log1p(np.exp(-np.abs(z)))


def _softplus_ca(z):
    # overflow-free form of log(1 + exp(z))
    return ca.fmax(z, 0) + ca.log1p(ca.exp(-ca.fabs(z)))


@dataclass(frozen=True, eq=False)
class MLPDisturbanceModel:
    """A feed-forward network d_hat(x) from exported weights, in numpy and in casadi.

    The network reads the state entries ``input_indices`` (default (0, 1, 3, 4) =
    [p_x, p_z, v_x, v_z], the learner's inputs), normalizes them as
    ``(x[input_indices] - input_shift) / input_scale``, applies the affine layers
    ``z -> W z + b`` with ``activation`` between them (none after the last) and multiplies
    the output by ``output_scale``. ``weights[i]`` has shape (out_i, in_i) (torch's
    ``Linear.weight`` layout, read in eval mode so spectral normalization is applied),
    ``biases[i]`` shape (out_i,); the last layer has 2 outputs (N per rotor).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str = "softplus"
    input_indices: tuple[int, ...] = (0, 1, 3, 4)
    input_shift: tuple[float, ...] | None = None
    input_scale: tuple[float, ...] | None = None
    output_scale: float = 1.0
    name: str = "mlp"

    def __post_init__(self) -> None:
        if self.activation not in _ACTIVATIONS:
            raise ValueError(
                f"activation must be one of {_ACTIVATIONS}, got {self.activation!r}")
        if len(self.weights) != len(self.biases) or not self.weights:
            raise ValueError(
                f"need as many bias vectors as weight matrices (>= 1), got "
                f"{len(self.weights)} weights and {len(self.biases)} biases")
        if any(not 0 <= i < STATE_DIM for i in self.input_indices):
            raise ValueError(f"input_indices must lie in [0, 6), got {self.input_indices}")
        ws = tuple(np.array(w, dtype=float) for w in self.weights)
        bs = tuple(np.array(b, dtype=float).reshape(-1) for b in self.biases)
        width = len(self.input_indices)
        for k, (w, b) in enumerate(zip(ws, bs, strict=True)):
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                raise ValueError(
                    f"layer {k}: weight {w.shape} and bias {b.shape} do not fit an input of "
                    f"width {width}")
            width = w.shape[0]
            w.setflags(write=False)
            b.setflags(write=False)
        if width != INPUT_DIM:
            raise ValueError(f"the last layer must have {INPUT_DIM} outputs, got {width}")
        n_in = len(self.input_indices)
        for label, vec in (("input_shift", self.input_shift), ("input_scale", self.input_scale)):
            if vec is not None and len(vec) != n_in:
                raise ValueError(f"{label} must have {n_in} entries, got {len(vec)}")
        if self.input_scale is not None and any(s == 0 for s in self.input_scale):
            raise ValueError(f"input_scale must be nonzero, got {self.input_scale}")
        object.__setattr__(self, "weights", ws)
        object.__setattr__(self, "biases", bs)

    def _normalized_inputs(self, z):
        if self.input_shift is not None:
            z = z - np.asarray(self.input_shift, float)
        if self.input_scale is not None:
            z = z / np.asarray(self.input_scale, float)
        return z

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (STATE_DIM,):
            raise ValueError(f"states must have shape (..., 6), got {x.shape}")
        z = self._normalized_inputs(x[..., list(self.input_indices)])
        act = {"softplus": _softplus_np, "tanh": np.tanh,
               "relu": lambda a: np.maximum(a, 0.0)}[self.activation]
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            z = z @ w.T + b
            if k < last:
                z = act(z)
        return self.output_scale * z

    def casadi_expression(self, x_sym):
        k = x_sym.shape[1]
        z = ca.vertcat(*[x_sym[i, :] for i in self.input_indices])
        if self.input_shift is not None:
            z = z - ca.repmat(ca.DM(list(self.input_shift)), 1, k)
        if self.input_scale is not None:
            z = z / ca.repmat(ca.DM(list(self.input_scale)), 1, k)
        act = {"softplus": _softplus_ca, "tanh": ca.tanh,
               "relu": lambda a: ca.fmax(a, 0)}[self.activation]
        last = len(self.weights) - 1
        for j, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            z = ca.mtimes(ca.DM(w), z) + ca.repmat(ca.DM(b), 1, k)
            if j < last:
                z = act(z)
        return self.output_scale * z

    def fingerprint(self) -> str:
        h = hashlib.sha256()
        meta = {"activation": self.activation, "input_indices": list(self.input_indices),
                "input_shift": self.input_shift, "input_scale": self.input_scale,
                "output_scale": self.output_scale}
        h.update(json.dumps(meta, sort_keys=True).encode())
        for w, b in zip(self.weights, self.biases, strict=True):
            h.update(np.ascontiguousarray(w).tobytes())
            h.update(np.ascontiguousarray(b).tobytes())
        return f"{self.name}-{h.hexdigest()[:16]}"


def as_model(model: DisturbanceModel | None) -> DisturbanceModel:
    """``None`` -> :class:`ZeroModel`; otherwise check the protocol (TypeError naming it)."""
    if model is None:
        return ZeroModel()
    missing = [m for m in ("casadi_expression", "__call__", "fingerprint")
               if not callable(getattr(model, m, None))]
    if missing:
        raise TypeError(
            f"planning model {model!r} lacks {', '.join(missing)}; the planner needs "
            "casadi_expression(x_sym), __call__(x) and fingerprint() (see "
            "decm_mj.planning.model.DisturbanceModel)")
    return model


def drift_expression(x, params: QuadrotorParams):
    """f(x) (6, K) for symbolic states given as the columns of x (6, K) (docs/paper-map.md)."""
    g = params.gravity
    phi, vx, vz, w = x[2, :], x[3, :], x[4, :], x[5, :]
    c, s = ca.cos(phi), ca.sin(phi)
    return ca.vertcat(vx * c - vz * s, vx * s + vz * c, w, vz * w - g * s,
                      -vx * w - g * c, 0 * w)


def input_matrix(params: QuadrotorParams) -> ca.DM:
    """B (6, 2) (constant for this model)."""
    B = np.zeros((STATE_DIM, INPUT_DIM))
    B[4, :] = 1.0 / params.mass
    B[5, 0] = params.arm / params.inertia
    B[5, 1] = -params.arm / params.inertia
    return ca.DM(B)


def rhs_expression(model: DisturbanceModel | None, x, u, params: QuadrotorParams | None = None):
    """f(x) + B (u + d_hat(x)) (6, K) for symbolic states x (6, K) and inputs u (2, K)."""
    p = params or QuadrotorParams()
    m = as_model(model)
    k = x.shape[1]
    if x.shape[0] != STATE_DIM or u.shape != (INPUT_DIM, k):
        raise ValueError(f"need states (6, K) and inputs (2, K), got {x.shape} and {u.shape}")
    return drift_expression(x, p) + ca.mtimes(input_matrix(p), u + disturbance_expression(m, x))


def disturbance_expression(model: DisturbanceModel, x):
    """d_hat (2, K) for symbolic states x (6, K).

    Uses the model's batched expression when it accepts K columns; a model written for
    one state only (its expression raises, or returns (2, 1), for K > 1) is wrapped in a
    casadi Function of one state and mapped over the columns (correct, but slower for a
    large network than one batched expression).
    """
    k = x.shape[1]
    try:
        d = model.casadi_expression(x)
    except (ValueError, RuntimeError, TypeError, IndexError):
        d = None
    if d is not None and d.shape == (INPUT_DIM, k):
        return d
    one = (ca.MX if isinstance(x, ca.MX) else ca.SX).sym("x", STATE_DIM)
    d_one = model.casadi_expression(one)
    if d_one.shape != (INPUT_DIM, 1):
        raise ValueError(
            f"model {model!r} returned a casadi expression of shape {d_one.shape} for one "
            f"state, expected (2, 1)")
    return ca.Function("d_hat", [one], [d_one]).map(k)(x)


def planning_dynamics(model: DisturbanceModel | None, params: QuadrotorParams | None = None,
                      symbol: type = ca.SX) -> ca.Function:
    """casadi Function ``F(x (6,1), u (2,1)) -> f(x) + B (u + d_hat(x))`` (6, 1), built from
    ``symbol`` (SX: scalar graph, fast for small models; MX: matrix graph, for networks)."""
    x = symbol.sym("x", STATE_DIM)
    u = symbol.sym("u", INPUT_DIM)
    rhs = rhs_expression(model, x, u, params)
    return ca.Function("planning_dynamics", [x, u], [rhs], ["x", "u"], ["xdot"])


def model_signature(model: DisturbanceModel | None) -> str:
    """The model's fingerprint (``zero`` for None)."""
    return as_model(model).fingerprint()


def evaluate_rhs(model: DisturbanceModel | None, x: np.ndarray, u: np.ndarray,
                 params: QuadrotorParams | None = None) -> np.ndarray:
    """Numpy f(x) + B (u + d_hat(x)) for states (..., 6), inputs (..., 2) (for checks)."""
    from decm_mj.dynamics.model import PlanarQuadrotor

    m = as_model(model)
    x = np.asarray(x, dtype=float)
    return PlanarQuadrotor(params).xdot(x, u, m(x))


def stack_layers(layers: Sequence[tuple[np.ndarray, np.ndarray]], **kwargs) -> MLPDisturbanceModel:
    """Convenience: an :class:`MLPDisturbanceModel` from a list of (weight, bias) pairs."""
    return MLPDisturbanceModel(tuple(w for w, _ in layers), tuple(b for _, b in layers), **kwargs)


#: Learning cases of the paper plus "true" (plan with the true d(x), for comparisons).
PLAN_MODELS = (*LEARNING_CASES, "true")


def resolve_learning(learning: str | DisturbanceModel | None,
                     disturbance_sign: float = DEFAULT_SIGN
                     ) -> tuple[str, DisturbanceModel | None]:
    """(case name, planning model) for a learning case name or a model object.

    ``none`` -> no model (d_hat = 0); ``true`` -> the paper's d(x) with the given sign;
    ``poor``/``moderate``/``good`` -> ``decm_mj.learning.load_learned_model(name)``, which
    must satisfy :class:`DisturbanceModel` (casadi expression).
    """
    if learning is None:
        return "none", None
    if not isinstance(learning, str):
        return str(getattr(learning, "name", "custom")), as_model(learning)
    name = learning.strip().lower()
    if name == "none":
        return name, None
    if name == "true":
        return name, PaperDisturbanceModel(disturbance_sign)
    if name not in PLAN_MODELS:
        raise ValueError(
            f"unknown learning case {learning!r}; valid: {', '.join(PLAN_MODELS)}")
    return name, as_network_model(load_learned_model(name), name)


def as_network_model(model, name: str = "mlp") -> DisturbanceModel:
    """The learner's exported network (an object with ``weights``, ``biases``,
    ``activation`` and ``architecture["input_indices"]``) as an
    :class:`MLPDisturbanceModel` with the same weights, whose casadi expression takes all
    collocation points at once (a 256-256-64-8 network plans several times faster than
    mapped one state at a time). Other models are returned as they are (protocol-checked).
    """
    weights = getattr(model, "weights", None)
    arch = getattr(model, "architecture", None)
    if weights is None or not isinstance(arch, dict) or "input_indices" not in arch:
        return as_model(model)
    return MLPDisturbanceModel(tuple(weights), tuple(model.biases), activation=model.activation,
                               input_indices=tuple(arch["input_indices"]), name=name)


__all__ = [
    "PLAN_MODELS", "DisturbanceModel", "MLPDisturbanceModel", "PaperDisturbanceModel",
    "ZeroModel", "as_model", "as_network_model", "disturbance_expression", "drift_expression",
    "evaluate_rhs", "input_matrix", "model_signature", "planning_dynamics", "resolve_learning",
    "rhs_expression", "stack_layers",
]
