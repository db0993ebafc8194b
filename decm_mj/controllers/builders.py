"""The builders of the declared controllers (:mod:`decm_mj.controllers.registry` names them
as ``"module:function"``, the form of an entry point): each takes a
:class:`decm_mj.controllers.registry.BuildContext` and returns a controller."""

from __future__ import annotations

from decm_mj.controllers.contraction import make_controller
from decm_mj.controllers.hover import LqrController
from decm_mj.estimation.estimator import EstimatorSettings


def contraction(context):
    """A contraction controller (``de-ccm``, ``ccm``, ``rccm``, ``ad-ccm``): the run's
    estimator settings (period, filter, EEB), adaptation gain and law, plus the context's
    extra options."""
    s = context.settings
    estimator = EstimatorSettings(sample_time=s.estimator_dt, filter_kf=s.filter_kf, eeb=s.eeb)
    return make_controller(s.controller, context.metric, context.reference,
                           learned_model=context.learned_model, estimator=estimator,
                           adaptation_gain=s.adaptation_gain, law=s.law, **context.options)


def lqr(context) -> LqrController:
    """The LQR about hover, tracking the context's reference."""
    return LqrController(reference=context.reference)


__all__ = ["contraction", "lqr"]
