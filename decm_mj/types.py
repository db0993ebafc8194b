"""Shared interfaces: references, controllers, and what a controller reports per sample.

A *reference* is anything with the :class:`Reference` protocol (the planner's
``Trajectory`` and :class:`decm_mj.planning.reference.SampledReference` are two). A *controller*
implements :class:`Controller`; the simulation loop calls ``reset`` once and then
``command`` at every control sample, and holds the returned input until the next one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Reference(Protocol):
    """A desired trajectory (x*(t), u*(t)) on [t0, t_final] (s).

    ``sample(t)`` takes times (N,) and returns states (N, 6) and inputs (N, 2); beyond the
    final time it holds the final state and input.
    """

    t0: float
    t_final: float

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class ControllerFailure(FloatingPointError):
    """Raised by a controller's ``command`` when it cannot compute a command at this state
    (e.g. the metric is not positive definite there). The simulation loop ends the flight
    with status ``controller_failed`` (docs/run-contract.md) instead of propagating it."""


@dataclass(slots=True)
class ControlOutput:
    """What a controller returns at one control sample (a plain record: not frozen, since
    a frozen dataclass's __init__ costs about 1.5 us more, and this is created 5,000 times
    per simulated second).

    u: commanded input (2,), N (already within U if the controller enforces U);
    energy: Riemann energy E(x*, x) (nan for controllers without one);
    d_est: disturbance estimate used by the law (2,), N (zeros if none);
    d_learned: learned model value d_hat(x) (2,), N (zeros if none);
    eeb: estimation error bound used (N; nan if none);
    u_ref: the reference input u*(t) (2,), N;
    x_ref: the reference state x*(t) (6,);
    geodesic_converged: whether the geodesic solve converged (True if no geodesic);
    rre_satisfied: whether the (robust) energy condition holds for the returned u;
    saturated: whether u had to be clipped to U.
    """

    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    energy: float = float("nan")
    d_est: np.ndarray | None = None
    d_learned: np.ndarray | None = None
    eeb: float = float("nan")
    geodesic_converged: bool = True
    rre_satisfied: bool = True
    saturated: bool = False


class Controller(Protocol):
    """A feedback law sampled every ``control_dt``.

    ``reset(t0, x0, control_dt)`` is called once before a run; ``command(t, x)`` returns a
    :class:`ControlOutput` for time t (s) and the measured state x (6,).
    ``last_geodesic`` (optional) holds the current geodesic samples (S, 6) for the
    recorder.
    """

    name: str
    rate: float  # contraction rate lambda used for the energy bound, 1/s (nan if none)

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None: ...

    def command(self, t: float, x: np.ndarray) -> ControlOutput: ...
