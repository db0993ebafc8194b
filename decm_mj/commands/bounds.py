"""The ``decm-mj bounds`` command: every bound of the reference setup, as a table.

:func:`reference_bounds` computes Lemmas 3 and 4 (:mod:`decm_mj.estimation.bounds`),
Lemma 5 and Theorem 1 on a hover plan (:mod:`decm_mj.estimation.theorem`) for the reference
setup (no learning, delta_tilde = b_d); :func:`format_reference_bounds` renders them and
:func:`print_reference_bounds` is what the command runs.
"""

from __future__ import annotations

import io
import sys
from dataclasses import dataclass, replace

import numpy as np

from decm_mj.ccm.metric import Metric, MetricError, load_metric
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation.bounds import (
    PAPER_PHI,
    PAPER_SAMPLE_TIME_FOR_EEB,
    BoundsError,
    EstimationBoundConstants,
    alpha,
    estimation_bound_constants,
    filter_l1_norms,
    filtered_eeb,
    paper_phi_reproduction,
    raw_eeb,
    sample_time_for_eeb,
)
from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.estimation.theorem import (
    ControlEffortGain,
    Theorem1Check,
    check_theorem1,
    control_effort_bound,
    control_effort_gain,
    shrink_box,
    straight_line_length,
)
from decm_mj.params import Box, DisturbanceBounds, QuadrotorParams, get_task, input_set


@dataclass(frozen=True)
class ReferenceBounds:
    """All bounds of the reference setup (see :func:`reference_bounds`)."""

    constants: EstimationBoundConstants
    paper_constants: EstimationBoundConstants
    sample_time: float
    eeb: float
    alpha_at_sample_time: float
    raw_eeb_at_sample_time: float
    sample_time_for_eeb: float
    sample_time_for_eeb_paper_phi: float
    filter_kf: float
    filter_l1_C: float
    filter_l1_I_minus_C: float
    filtered_eeb_first_period: float
    filtered_eeb_at_sample_time: float
    filtered_eeb_at_theoretical_time: float
    model_error_bound: float
    input_tightening: Box | None
    hover_thrust: float
    gain: ControlEffortGain | None
    distance_bound: float | None
    effort_bound_first_period: float | None
    effort_bound_empirical_eeb: float | None
    effort_bound_lemma3_eeb: float | None
    theorem1_hover: Theorem1Check | None
    metric_note: str


def reference_bounds(metric: Metric | None = None, settings: EstimatorSettings | None = None,
                     filter_kf: float = 30.0, task: str = "task1") -> ReferenceBounds:
    """Compute every bound for the reference setup (no learning, delta_tilde = b_d).

    metric: for Lemma 5 and Theorem 1 (None: those parts are skipped); task: whose planned /
    actual start define d_bar = d(x*(0), x(0)) (straight-line bound) and the hover check.
    """
    settings = settings or EstimatorSettings()
    model = PlanarQuadrotor()
    c = estimation_bound_constants(model, a=settings.a)
    cp = paper_phi_reproduction(model)
    T = settings.sample_time
    l1c, l1i = filter_l1_norms(filter_kf)
    dtil = DisturbanceBounds().bound
    T_eeb = sample_time_for_eeb(settings.eeb, c)
    gain = dist = eff_0 = eff_emp = eff_th = th = None
    note = "no metric given: Lemma 5 and Theorem 1's effort condition skipped"
    if metric is not None:
        note = f"metric: {metric.feature_kind}, lambda = {metric.rate}, " \
               f"w in [{metric.w_lower}, {metric.w_upper}]"
        gain = control_effort_gain(metric, model)
        spec = get_task(task)
        xs0, x0 = spec.state(spec.planned_start), spec.state(spec.actual_start)
        dist = straight_line_length(metric, xs0, x0)
        eff_0 = control_effort_bound(dist, gain.gain, dtil, settings.initial_eeb)
        eff_emp = control_effort_bound(dist, gain.gain, dtil, settings.eeb)
        eff_th = control_effort_bound(dist, gain.gain, dtil, raw_eeb(T, T, c))
        tt = np.linspace(0.0, 1.0, 501)
        th = check_theorem1(
            tt, np.repeat(xs0[None], tt.size, 0),
            np.repeat(model.hover_input()[None], tt.size, 0), x0, metric, settings=settings,
            gain=gain, model=model)
    return ReferenceBounds(
        constants=c, paper_constants=cp, sample_time=T, eeb=settings.eeb,
        alpha_at_sample_time=alpha(T, c), raw_eeb_at_sample_time=raw_eeb(T, T, c),
        sample_time_for_eeb=T_eeb,
        sample_time_for_eeb_paper_phi=sample_time_for_eeb(
            settings.eeb, _with_phi(c, PAPER_PHI)),
        filter_kf=filter_kf, filter_l1_C=l1c, filter_l1_I_minus_C=l1i,
        filtered_eeb_first_period=filtered_eeb(0.0, T, c, filter_kf, dtil),
        filtered_eeb_at_sample_time=filtered_eeb(T, T, c, filter_kf, dtil),
        filtered_eeb_at_theoretical_time=filtered_eeb(T_eeb, T_eeb, c, filter_kf, dtil),
        model_error_bound=dtil, input_tightening=shrink_box(input_set(), DisturbanceBounds().bound),
        hover_thrust=QuadrotorParams().hover_thrust, gain=gain, distance_bound=dist,
        effort_bound_first_period=eff_0, effort_bound_empirical_eeb=eff_emp,
        effort_bound_lemma3_eeb=eff_th, theorem1_hover=th,
        metric_note=note)


def _with_phi(c: EstimationBoundConstants, phi: float) -> EstimationBoundConstants:
    """Copy of c whose phi equals the given value (by adjusting max ||f + B u||)."""
    return replace(c, max_dynamics_norm=phi - c.bound_d * c.max_B_norm)


def format_reference_bounds(r: ReferenceBounds) -> str:
    """A human-readable table of :class:`ReferenceBounds`."""
    c, cp = r.constants, r.paper_constants
    out = io.StringIO()
    p = out.write
    p(f"Lemma 3 (estimation error bound), n = {c.n}, a = {c.a:g}, L_d = {c.lipschitz_d:g}, "
      f"L_B = {c.lipschitz_B:g}, b_d = {c.bound_d:.4f} N\n")
    p(f"  grid: {c.grid}\n")
    p(f"  max ||f + B u|| over X x U   {c.max_dynamics_norm:10.3f}   at x = "
      f"{np.round(c.argmax_state, 4).tolist()}, u = {np.round(c.argmax_input, 4).tolist()}\n")
    p(f"  max ||B||                    {c.max_B_norm:10.4f}   (sqrt(2) l / J)\n")
    p(f"  max ||B^+||                  {c.max_B_pinv_norm:10.5f}   (m / sqrt(2))\n")
    p(f"  phi                          {c.phi:10.3f}   (paper {PAPER_PHI}: "
      f"{100 * (c.phi / PAPER_PHI - 1):+.2f} %)\n")
    p(f"  phi, paper's grid            {cp.phi:10.3f}   (u step 0.5 N stops at 7.0 N, "
      f"b_d = 3.54)\n")
    p(f"  alpha(T_s = {r.sample_time:g} s)       {r.alpha_at_sample_time:10.4g}\n")
    p(f"  delta0 for t >= T_s          {r.raw_eeb_at_sample_time:10.4g} N   "
      f"(b_d = {c.bound_d:.4f} N on [0, T_s))\n")
    p(f"  T_s for EEB {r.eeb:g} N          {r.sample_time_for_eeb:10.4g} s "
      f"(paper {PAPER_SAMPLE_TIME_FOR_EEB:g}: "
      f"{100 * (r.sample_time_for_eeb / PAPER_SAMPLE_TIME_FOR_EEB - 1):+.2f} %; "
      f"with phi = {PAPER_PHI}: {r.sample_time_for_eeb_paper_phi:.4g} s)\n")
    p(f"Lemma 4 (filtered, C = {r.filter_kf:g}/(s + {r.filter_kf:g}), delta_tilde = "
      f"{r.model_error_bound:.4f} N, no learning)\n")
    p(f"  ||C||_L1 = {r.filter_l1_C:.6f}, ||I - C||_L1 = {r.filter_l1_I_minus_C:.6f} "
      "(impulse response; the paper's proof uses 1)\n")
    p(f"  delta_de on [0, T_s)         {r.filtered_eeb_first_period:10.4g} N\n")
    p(f"  delta_de, T_s = {r.sample_time:g} s      {r.filtered_eeb_at_sample_time:10.4g} N\n")
    p(f"  delta_de, T_s = {r.sample_time_for_eeb:.3g} s  "
      f"{r.filtered_eeb_at_theoretical_time:10.4g} N   (dominated by 2 sqrt(2) delta_tilde)\n")
    p("Input tightening (eq:u-traj-condition-for-feasibility)\n")
    if r.input_tightening is None:
        p("  U minus D is empty\n")
    else:
        p(f"  U minus D = [{r.input_tightening.lo[0]:.3f}, {r.input_tightening.hi[0]:.3f}] N "
          f"per rotor; hover {r.hover_thrust:.3f} N is "
          f"{'inside' if r.input_tightening.contains(np.full(2, r.hover_thrust)) else 'OUTSIDE'}"
          " -> fails for every plan that starts or ends at rest without learning\n")
    p("Lemma 5 (control effort)\n")
    p(f"  {r.metric_note}\n")
    if r.gain is not None:
        g = r.gain
        p(f"  sup lambda_max(L^T G L) / sigma_min(B^T L^-T) = {g.gain:.4g} "
          f"(grid {g.n_points} points, max numerator {g.max_numerator:.4g}, min denominator "
          f"{g.min_denominator:.4g}, at x = {np.round(g.argmax_state, 3).tolist()})\n")
        p(f"  d(x*(0), x(0)) <= {r.distance_bound:.4g} (straight line, task start offset)\n")
        p("  delta_u^L (d_bar at t = 0, delta_tilde = b_d; it must stay below U/2 = "
          f"{input_set().hi[0] / 2:.3f} N)\n")
        p(f"    on [0, T_s), delta_de = b_d           {r.effort_bound_first_period:10.4g} N\n")
        p(f"    t >= T_s, empirical EEB {r.eeb:g} N      {r.effort_bound_empirical_eeb:10.4g} N\n")
        p(f"    t >= T_s, Lemma 3 EEB at T_s          {r.effort_bound_lemma3_eeb:10.4g} N\n")
    if r.theorem1_hover is not None:
        p("Theorem 1 on a hover plan at the task's planned start (actual start offset):\n")
        p(r.theorem1_hover.format() + "\n")
    return out.getvalue()


def print_reference_bounds(metric: Metric | str | None = "default", file=None) -> ReferenceBounds:
    """Compute and print the reference bounds. metric: a Metric, None, or "default" to try
    :func:`decm_mj.ccm.metric.load_metric` (skipped with a note if the artifact is missing)."""
    note = None
    if isinstance(metric, str):
        if metric != "default":
            raise BoundsError(f"metric must be a Metric, None or 'default', got {metric!r}")
        try:
            metric = load_metric()
        except MetricError as exc:
            metric, note = None, str(exc)
    r = reference_bounds(metric)
    text = format_reference_bounds(r)
    if note:
        text += f"  (default metric unavailable: {note})\n"
    print(text, end="", file=file or sys.stdout)
    return r


__all__ = [
    "ReferenceBounds", "format_reference_bounds", "print_reference_bounds", "reference_bounds",
]
