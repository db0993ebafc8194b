"""Feedback laws behind the :class:`decm_mj.types.Controller` interface.

The contraction-metric family (:mod:`decm_mj.controllers.contraction`): ``de-ccm`` (the
paper's DE-CCM), ``ccm``, ``rccm`` and ``ad-ccm`` (adaptive CCM); and ``lqr``
(:mod:`decm_mj.controllers.hover`), a linear-quadratic regulator about hover that tracks
the reference: a simple baseline without any guarantee under the disturbance. Each one is
declared in :mod:`decm_mj.controllers.registry` (how it is built, what applies to it).
"""

from __future__ import annotations

from decm_mj.controllers.registry import CONTROLLERS, controller_names

#: Every controller name accepted by ``decm-mj run --controller`` (the declared ones).
CONTROLLER_NAMES = controller_names()
#: The contraction-metric controllers, in the order the experiments report them.
CONTRACTION_CONTROLLERS = tuple(spec.name for spec in CONTROLLERS if spec.uses_metric)
#: Ad-CCM's default adaptation gain Gamma (times I), chosen by the gain sweep of
#: docs/findings.md (the authors' script uses 100).
DEFAULT_ADAPTATION_GAIN = 1.0
#: The control laws of the contraction controllers by name (``--law``): the paper's min-norm
#: law and the cancelling one (:mod:`decm_mj.controllers.law`, whose kernel code is the index).
LAWS = ("min-norm", "cancel")
#: The robust terms of the laws (``--robust-term``): the paper's ||phi1|| eeb, or with a
#: boundary layer (:func:`decm_mj.controllers.law.robust_term`).
ROBUST_TERMS = ("paper", "boundary-layer")
#: The values of the run setting ``supervisor`` (``--supervisor``): ``on`` flies the
#: controller inside the runtime-assurance supervisor (:mod:`decm_mj.controllers.supervisor`).
SUPERVISOR_MODES = ("off", "on")

__all__ = ["CONTRACTION_CONTROLLERS", "CONTROLLER_NAMES", "DEFAULT_ADAPTATION_GAIN", "LAWS",
           "ROBUST_TERMS", "SUPERVISOR_MODES"]
