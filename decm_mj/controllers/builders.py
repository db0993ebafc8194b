"""The builders of the declared controllers (:mod:`decm_mj.controllers.registry` names them
as ``"module:function"``, the form of an entry point): each takes a
:class:`decm_mj.controllers.registry.BuildContext` and returns a controller."""

from __future__ import annotations

from decm_mj.controllers import contraction as _contraction
from decm_mj.controllers.hover import LqrController
from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.params import HOVER_ENERGY_PER_M2


def estimator_settings(settings) -> EstimatorSettings:
    """The estimator settings of a run (its period, filter and EEB)."""
    return EstimatorSettings(sample_time=settings.estimator_dt, filter_kf=settings.filter_kf,
                             eeb=settings.eeb)


def boundary_layer(rate: float, floor_m: float) -> float:
    """The robust term's boundary layer (energy / s) that half of the certificate's floor
    covers: 2 lambda E_f, E_f the energy of a ``floor_m`` offset at hover. Inside it the
    condition is weaker than the paper's by at most a quarter of it, lambda E_f / 2 (half
    of dE/dt), which levels E off at most at E_f / 2 (docs/control-laws.md, *The robust
    term*)."""
    return 2.0 * rate * HOVER_ENERGY_PER_M2 * floor_m ** 2


def contraction(context):
    """A contraction controller (``de-ccm``, ``ccm``, ``rccm``, ``ad-ccm``): the run's
    estimator settings (period, filter, EEB), adaptation gain and law, plus the context's
    extra options."""
    s = context.settings
    estimator = estimator_settings(s)
    layer = {}
    if s.robust_term == "boundary-layer":
        layer = {"robust_layer": boundary_layer(context.metric.rate, s.certificate_floor_m)}
    # looked up at each call (not bound at import), so a spy on the factory sees every build
    try:
        return _contraction.make_controller(
            s.controller, context.metric, context.reference,
            learned_model=context.learned_model, estimator=estimator,
            adaptation_gain=s.adaptation_gain, law=s.law, **layer, **context.options)
    except TypeError as exc:  # an option the controllers do not have yet: bad input
        unsupported = [name for name in context.options if repr(name) in str(exc)]
        if not unsupported:
            raise
        raise ValueError(f"{', '.join(unsupported)}: not supported by the contraction "
                         "controllers of this version") from None


def lqr(context) -> LqrController:
    """The LQR about hover, tracking the context's reference."""
    return LqrController(reference=context.reference)


__all__ = ["boundary_layer", "contraction", "estimator_settings", "lqr"]
