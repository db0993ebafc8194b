"""The shaped reward of the ``-v1`` Gymnasium environments, in the dm_control style.

Per action (docs/gymnasium.md)::

    r = tracking * (4 + small_input) / 5                                      in [0, 1]
    tracking    = tolerance(e_p, bounds=(0, position_bound), margin=position_margin,
                            sigmoid="long_tail", value_at_margin=0.1)
    small_input = tolerance(e_a, bounds=(0, 0), margin=1, sigmoid="quadratic",
                            value_at_margin=0)                  = max(0, 1 - e_a^2)

with ``tolerance`` dm_control's ``rewards.tolerance``; e_p = ||(p_x, p_z) - (p_x*, p_z*)|| (m),
the position error after the action, and e_a = ||a - a*|| / sqrt(2), the root mean square over
the two rotors of the normalized action a minus the reference input u*(t) at the action's
start normalized the same way (a = (u - mid U) / half-width of U: 1 is half of U's width).
The tracking term decays slowly (1/(1 + (3 d / margin)^2) at a distance d beyond the bound:
0.1 at the margin, still 0.027 at twice the margin), so an error of metres still ranks
policies; the input term weighs a fifth, as the cartpole swing-up's control cost does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dm_control.utils import rewards


@dataclass(frozen=True)
class ShapedReward:
    """The parameters of the shaped reward (see the module docstring).

    position_bound: m, the position error that earns the full tracking term;
    position_margin: m beyond the bound at which the tracking term is 0.1;
    input_weight: the share of the reward the input term can take away (0.2: (4 + c) / 5).
    """

    position_bound: float = 0.05
    position_margin: float = 2.0
    input_weight: float = 0.2

    def __post_init__(self) -> None:
        for name in ("position_bound", "position_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number of metres >= 0, got {v!r}")
        if not self.position_margin > 0:
            raise ValueError(f"position_margin must be > 0 m, got {self.position_margin!r}")
        w = self.input_weight
        if not (isinstance(w, (int, float)) and 0 <= w <= 1):
            raise ValueError(f"input_weight must be in [0, 1], got {w!r}")

    def tracking(self, position_error: float) -> float:
        """The tracking term of a position error (m), in [0, 1]."""
        return float(rewards.tolerance(position_error, bounds=(0.0, self.position_bound),
                                       margin=self.position_margin, sigmoid="long_tail",
                                       value_at_margin=0.1))

    @staticmethod
    def small_input(input_error: float) -> float:
        """The input term of the normalized input error e_a (dimensionless), in [0, 1]."""
        return float(rewards.tolerance(input_error, bounds=(0.0, 0.0), margin=1.0,
                                       sigmoid="quadratic", value_at_margin=0.0))

    def __call__(self, position_error: float, input_error: float) -> float:
        """The reward of one action: position error (m) after it, normalized input error
        (dimensionless) during it; in [0, 1]."""
        w = self.input_weight
        return self.tracking(position_error) * ((1.0 - w) + w * self.small_input(input_error))


__all__ = ["ShapedReward"]
