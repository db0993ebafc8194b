"""The groups of ``decm-mj run --help`` (each run setting declares its group in
:class:`decm_mj.experiments.settings.RunSettings`): their names, order and descriptions."""

from __future__ import annotations

#: The groups of ``decm-mj run --help``, in order: {name: what its flags set}. The
#: descriptions define the terms a newcomer meets first in the flags below them.
SCENARIO, CONTROLLER, TIMING, ROBUSTNESS, OUTPUTS = (
    "scenario", "controller and law", "timing", "robustness and faults", "outputs")
RUN_GROUPS = {
    SCENARIO: "what is flown: the task and its plan, the learned disturbance model the plan and "
              "the controllers use, the disturbance field, the physics. X is the state set the "
              "contraction metric is certified on (|phi| <= pi/3 rad, |phidot| <= pi/3 rad/s, "
              "|v_x| <= 2 m/s, |v_z| <= 1 m/s, positions in [0, 15] m); U the thrusts each "
              "rotor can give, [0, 1.5 m g] = [0, 7.1515] N.",
    CONTROLLER: "who flies it and how: the controller, its contraction metric and control law. "
                "DE-CCM estimates the disturbance once per sample period T_s (--estimator-dt) "
                "and allows for an estimation error bound (EEB, N) on that estimate; k_f is "
                "the bandwidth of the optional low-pass filter k_f/(s + k_f) on the estimate; "
                "RRE is the robust Riemann energy condition, the inequality on the decay of the "
                "Riemann energy E that the law's input must satisfy.",
    TIMING: "the clocks, s: the physics step, the control period (the command is held in "
            "between), T_s (the estimator's sample period: DE-CCM's disturbance estimate is "
            "piecewise constant over it) and the logging period; each a whole multiple of the "
            "one before.",
    ROBUSTNESS: "what the controller's model does not know: input delay, motor lag, plant "
                "mismatch, measurement noise, a perturbed start, a scaled disturbance; the "
                "random ones drawn from --seed.",
    OUTPUTS: "where and how the run is written and shown.",
}

__all__ = ["CONTROLLER", "OUTPUTS", "ROBUSTNESS", "RUN_GROUPS", "SCENARIO", "TIMING"]
