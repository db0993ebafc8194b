"""Feedback laws behind the :class:`decm_mj.types.Controller` interface.

Until the CCM family exists, the only controller is ``lqr``
(:class:`decm_mj.controllers.hover.LqrController`): an LQR about hover tracking a reference.
"""

from __future__ import annotations

from .hover import LqrController, hover_lqr_gain

__all__ = ["LqrController", "hover_lqr_gain"]
