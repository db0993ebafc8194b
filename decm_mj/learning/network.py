"""Spectral-normalized MLP d_hat(z), z = [p_x, p_z, v_x, v_z], with a Lipschitz bound L.

Construction (Miyato et al. 2018, with the bound carried exactly to physical units):

    h_0 = z - c                                   (c: input centre, m and m/s)
    h_k = act(W_k h_{k-1} + b_k),  k = 1..K-1     (act = softplus or tanh, 1-Lipschitz)
    d_hat = W_K h_{K-1} + b_K                     (N per rotor)

with each W_k = l_k A_k / sigma_k(A_k), sigma_k the largest singular value of A_k (exact, by
SVD, or Miyato's power-iteration estimate: ``NetworkConfig.sigma``), and l_k = L^(1/K).
The *first* layer's operator acts on physical coordinates: A_1 = V_1 diag(1/s) with V_1 the
trained parameter and s the input scale (half-widths of the learning domain), so V_1 sees
normalized inputs (good conditioning) while the normalization constrains the map in
physical units: the input scaling is part of the bounded operator and does not change L.
With 1-Lipschitz activations,
``||d_hat(z) - d_hat(z')|| <= prod_k ||W_k||_2 ||z - z'|| <= L ||z - z'||``.

Power iteration underestimates sigma (u^T A v <= sigma_max for unit u, v), and float32
rounds, so the bound holds only approximately during training; :meth:`SNMLP.finalize`
converts the network to float64 and multiplies each layer by an exact correction from the
SVD, after which the product of the exact spectral norms is <= L (checked by
:func:`exact_lipschitz_bound` and ``ExportedMLP.lipschitz_bound``).

Only this package imports torch; the exported weights (:mod:`.export`) are plain numpy.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from decm_mj.learning.domain import INPUT_DIM, LEARNING_DOMAIN, OUTPUT_DIM

ACTIVATIONS = ("softplus", "tanh")
SIGMA_METHODS = ("exact", "power")
#: Relative safety factor of the exact rescaling (keeps the product strictly below L).
_EXACT_MARGIN = 1.0 - 1e-12


class LipschitzBoundError(ValueError):
    """A requested Lipschitz bound that is not a positive finite number."""


class ArchitectureError(ValueError):
    """A network configuration, weight set or model file with an unexpected architecture."""


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture and Lipschitz budget of the learner.

    hidden: widths of the hidden layers (four in the paper's setup);
    activation: ``"softplus"`` or ``"tanh"`` (both 1-Lipschitz and smooth, which the
    planner's NLP needs);
    lipschitz: L, the bound on the Lipschitz constant of d_hat in the input coordinates
    (N per m or per m/s, Euclidean norms on both sides);
    input_center, input_scale: z is fed as (z - c) / s to the first layer's parameter
    (defaults: the centre and half-widths of the learning domain);
    power_iterations: power-iteration steps per training step for the sigma estimates.
    """

    hidden: tuple[int, ...] = (128, 128, 64, 16)
    activation: str = "softplus"
    lipschitz: float = 6.0
    input_center: tuple[float, ...] = tuple(0.5 * (LEARNING_DOMAIN.lo + LEARNING_DOMAIN.hi))
    input_scale: tuple[float, ...] = tuple(0.5 * (LEARNING_DOMAIN.hi - LEARNING_DOMAIN.lo))
    power_iterations: int = 1
    sigma: str = "exact"

    def __post_init__(self) -> None:
        lip = self.lipschitz
        if isinstance(lip, bool) or not isinstance(lip, (int, float)) or not (
                math.isfinite(lip) and lip > 0):
            raise LipschitzBoundError(
                f"the Lipschitz bound L must be a positive finite number, got {lip!r}")
        hidden = tuple(self.hidden)
        if len(hidden) == 0 or any(
                isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1
                for h in hidden):
            raise ArchitectureError(
                f"hidden widths must be one or more positive integers, got {self.hidden!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        if self.activation not in ACTIVATIONS:
            raise ArchitectureError(
                f"unknown activation {self.activation!r}; valid: {', '.join(ACTIVATIONS)}")
        c = tuple(float(v) for v in self.input_center)
        s = tuple(float(v) for v in self.input_scale)
        if len(c) != INPUT_DIM or len(s) != INPUT_DIM:
            raise ArchitectureError(
                f"input_center and input_scale need {INPUT_DIM} entries, got {c} and {s}")
        if not all(math.isfinite(v) for v in c) or not all(
                math.isfinite(v) and v > 0 for v in s):
            raise ArchitectureError(
                f"input_center must be finite and input_scale positive, got {c} and {s}")
        object.__setattr__(self, "input_center", c)
        object.__setattr__(self, "input_scale", s)
        if self.sigma not in SIGMA_METHODS:
            raise ArchitectureError(
                f"unknown sigma method {self.sigma!r}; valid: {', '.join(SIGMA_METHODS)}")
        if not (isinstance(self.power_iterations, int) and self.power_iterations >= 1):
            raise ValueError(
                f"power_iterations must be a positive integer, got {self.power_iterations!r}")

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """(4, *hidden, 2)."""
        return (INPUT_DIM, *self.hidden, OUTPUT_DIM)

    @property
    def n_linear(self) -> int:
        """Number of linear layers K (= hidden layers + 1)."""
        return len(self.hidden) + 1

    @property
    def layer_bound(self) -> float:
        """Per-layer spectral-norm budget l_k = L^(1/K)."""
        return self.lipschitz ** (1.0 / self.n_linear)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["input_center"] = list(self.input_center)
        d["input_scale"] = list(self.input_scale)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> NetworkConfig:
        try:
            return cls(hidden=tuple(d["hidden"]), activation=d["activation"],
                       lipschitz=float(d["lipschitz"]),
                       input_center=tuple(d["input_center"]),
                       input_scale=tuple(d["input_scale"]),
                       power_iterations=int(d.get("power_iterations", 1)),
                       sigma=d.get("sigma", "exact"))
        except KeyError as exc:
            raise ArchitectureError(f"network configuration lacks the key {exc}") from None


def softplus(x: torch.Tensor) -> torch.Tensor:
    """log(1 + e^x) in the overflow-free form max(x, 0) + log1p(e^-|x|).

    Written out (not torch's softplus, which switches to the identity above x = 20 and so
    differs by up to 2e-9) so that torch, numpy and casadi evaluate the same formula.
    """
    return torch.relu(x) + torch.log1p(torch.exp(-torch.abs(x)))


def _activation(name: str):
    return softplus if name == "softplus" else torch.tanh


class SpectralLinear(nn.Module):
    """y = l A / sigma(A) (x - c) + b with A = V diag(1/s) (s = 1, c = 0 except the first layer).

    V (out, in) is the trained parameter; sigma is ||A||_2 by SVD (``exact_sigma``) or the
    power-iteration estimate u^T A v with persistent u (out,), v (in,) updated in training
    mode only; ``correction`` is the exact factor set by :meth:`SNMLP.finalize` (1 during
    training).
    """

    def __init__(self, n_in: int, n_out: int, bound: float, generator: torch.Generator,
                 input_scale: torch.Tensor | None = None,
                 input_center: torch.Tensor | None = None, power_iterations: int = 1,
                 exact_sigma: bool = True):
        super().__init__()
        self.bound = float(bound)
        self.power_iterations = int(power_iterations)
        self.exact_sigma = bool(exact_sigma)
        limit = 1.0 / math.sqrt(n_in)
        self.raw_weight = nn.Parameter(
            (torch.rand(n_out, n_in, generator=generator) * 2 - 1) * limit)
        self.bias = nn.Parameter((torch.rand(n_out, generator=generator) * 2 - 1) * limit)
        scale = torch.ones(n_in) if input_scale is None else input_scale.clone().float()
        center = torch.zeros(n_in) if input_center is None else input_center.clone().float()
        self.register_buffer("input_scale", scale)
        self.register_buffer("input_center", center)
        u = torch.randn(n_out, generator=generator)
        v = torch.randn(n_in, generator=generator)
        self.register_buffer("u", u / u.norm())
        self.register_buffer("v", v / v.norm())
        self.register_buffer("correction", torch.ones(()))

    def operator(self) -> torch.Tensor:
        """A = V diag(1/s), the unnormalized map in the layer's physical input units."""
        return self.raw_weight / self.input_scale

    def _update_vectors(self, A: torch.Tensor) -> None:
        with torch.no_grad():
            u, v = self.u, self.v
            for _ in range(self.power_iterations):
                v = A.t() @ u
                v = v / v.norm().clamp_min(1e-30)
                u = A @ v
                u = u / u.norm().clamp_min(1e-30)
            self.u.copy_(u)
            self.v.copy_(v)

    def sigma_estimate(self, A: torch.Tensor | None = None) -> torch.Tensor:
        """u^T A v (differentiable in A), a lower estimate of ||A||_2."""
        A = self.operator() if A is None else A
        return torch.dot(self.u, A @ self.v)

    def weight(self) -> torch.Tensor:
        """The effective weight l A / sigma(A) * correction, (out, in)."""
        A = self.operator()
        if self.exact_sigma:
            sigma = torch.linalg.matrix_norm(A, ord=2)
        else:
            if self.training:
                self._update_vectors(A)
            sigma = self.sigma_estimate(A)
        return A * (self.bound / sigma) * self.correction

    def effective_bias(self) -> torch.Tensor:
        """b - W c: the bias of the same affine map written on uncentred inputs."""
        return self.bias - self.weight() @ self.input_center

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.linear(x - self.input_center, self.weight(), self.bias)


class SNMLP(nn.Module):
    """The spectral-normalized MLP of :class:`NetworkConfig`: z (..., 4) -> d_hat (..., 2)."""

    def __init__(self, config: NetworkConfig, seed: int = 0, warm_up_steps: int = 30):
        super().__init__()
        self.config = config
        gen = torch.Generator().manual_seed(int(seed))
        sizes = config.layer_sizes
        scale = torch.tensor(config.input_scale)
        center = torch.tensor(config.input_center)
        layers = []
        for k in range(config.n_linear):
            first = k == 0
            layers.append(SpectralLinear(
                sizes[k], sizes[k + 1], config.layer_bound, gen,
                input_scale=scale if first else None, input_center=center if first else None,
                power_iterations=config.power_iterations,
                exact_sigma=config.sigma == "exact"))
        self.layers = nn.ModuleList(layers)
        self._act = _activation(config.activation)
        self.finalized = False
        self.warm_up_power_iteration(warm_up_steps)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        if z.shape[-1] != INPUT_DIM:
            raise ValueError(f"network inputs must have shape (..., {INPUT_DIM}), got "
                             f"{tuple(z.shape)}")
        h = z
        for k, layer in enumerate(self.layers):
            h = layer(h)
            if k < len(self.layers) - 1:
                h = self._act(h)
        return h

    def warm_up_power_iteration(self, steps: int = 30) -> None:
        """Run power iteration on every layer without a gradient step (the constructor does
        this, so that u^T A v > 0 is a meaningful estimate from the first call on)."""
        for layer in self.layers:
            A = layer.operator().detach()
            for _ in range(steps):
                layer._update_vectors(A)

    @torch.no_grad()
    def finalize(self) -> list[float]:
        """Convert to float64 eval mode and make every ||W_k||_2 <= l_k exactly (by SVD).

        Returns the exact spectral norms of the effective weights after the correction.
        Idempotent; after it, training this module again is an error.
        """
        self.double()
        self.eval()
        norms = []
        for k, layer in enumerate(self.layers):
            layer.correction.fill_(1.0)
            if not layer.exact_sigma and not float(layer.sigma_estimate()) > 0:
                raise RuntimeError(f"layer {k}: the power-iteration estimate is not positive; "
                                   "run warm_up_power_iteration() first")
            sigma = float(torch.linalg.matrix_norm(layer.weight(), ord=2))
            if sigma > layer.bound * _EXACT_MARGIN:
                layer.correction.fill_(layer.bound * _EXACT_MARGIN / sigma)
            norms.append(float(torch.linalg.matrix_norm(layer.weight(), ord=2)))
        self.finalized = True
        return norms

    def train(self, mode: bool = True) -> SNMLP:
        if mode and getattr(self, "finalized", False):
            raise RuntimeError("this network was finalized for export; build a new one to train")
        return super().train(mode)

    @torch.no_grad()
    def affine_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The effective layers (W_k (out, in), b_k (out,)) as float64 numpy arrays, on
        uncentred physical inputs z (the first layer's centring folded into its bias)."""
        out = []
        for layer in self.layers:
            W = layer.weight().double().cpu().numpy().copy()
            b = layer.effective_bias().double().cpu().numpy().copy()
            out.append((W, b))
        return out


def exact_lipschitz_bound(weights) -> float:
    """prod_k ||W_k||_2 by SVD for weight matrices (out, in): a Lipschitz bound of the MLP
    with 1-Lipschitz activations (0 for a network whose weights are all zero)."""
    bound = 1.0
    for W in weights:
        bound *= float(np.linalg.norm(np.asarray(W, dtype=float), 2))
    return bound


__all__ = [
    "ACTIVATIONS",
    "SIGMA_METHODS",
    "SNMLP",
    "ArchitectureError",
    "LipschitzBoundError",
    "NetworkConfig",
    "SpectralLinear",
    "exact_lipschitz_bound",
    "softplus",
]
