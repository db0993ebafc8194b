"""The pointwise min-norm contraction law shared by CCM, RCCM, DE-CCM and Ad-CCM.

With the geodesic gamma from the desired state x* (s = 0) to the actual state x (s = 1),
its energy E and tangents gamma_s(0), gamma_s(1), the robust Riemann energy (RRE)
condition of the paper (eq:robust-reim-energy-condition-final) is

    phi0 + phi1^T k <= 0,
    phi0 = (M(x) gs1)^T (f(x) + B (u* + d_check)) + ||B^T M(x) gs1|| eeb
           - (M(x*) gs0)^T xdot* + lambda E,
    phi1 = B^T M(x) gs1,

(half of dE/dt <= -2 lambda E), where xdot* is the reference's time derivative; the paper
writes it F_l(x*, u*) = f(x*) + B (u* + d_hat(x*)), which equals it for an exactly feasible
reference (see :mod:`decm_mj.controllers.contraction` for the choice made for
collocation plans). Its min-norm solution (eq:qp-robust, with the erratum:
the objective is ||k||^2, u = u* + k) is k = 0 if phi0 <= 0, else
k = -phi0 phi1 / ||phi1||^2. The baselines are this law with other inputs:

* CCM:    d_check = d_hat(x), eeb = 0 (learned dynamics, no estimate),
* RCCM:   d_check = d_hat(x), eeb = b_d,
* DE-CCM: d_check = the filtered estimate, eeb = the EEB schedule.

U is enforced afterwards by clipping each rotor to [u_min, u_max] (saturation is counted,
and the condition is re-evaluated for the clipped input).

Two laws solve the same condition (:data:`LAWS`, derivation in docs/control-laws.md):

* ``min-norm`` (the default, the paper's eq:qp): u = u* + k* above.
* ``cancel``: the disturbance is matched, so phi0 is affine in d_check with slope phi1:
  phi0(d_check) = phi0(d_ref) + phi1^T (d_check - d_ref) for any d_ref. With
  k = -(d_check - d_ref) + k' the condition reads phi0(d_ref) + phi1^T k' <= 0, the *same*
  inequality; k' is its min-norm solution. d_ref = d_hat(x*) is the learned disturbance the
  reference already accounts for (its input u* was planned with f + B (u + d_hat); 0
  without learning): the rest of the estimate is cancelled on both rotors directly and only
  the nominal condition (with the EEB term, which stays in phi0(d_ref)) is routed along
  phi1. Both laws give the same u when d_check = d_ref (e.g. no learning and no estimate).
"""

from __future__ import annotations

import numba
import numpy as np

from decm_mj.controllers import LAWS  # the names; the kernel code is the index

LAW_MIN_NORM = 0
LAW_CANCEL = 1


def law_code(name: str) -> int:
    """The kernel code of a law name; ValueError naming an unknown one."""
    if name not in LAWS:
        raise ValueError(f"unknown control law {name!r}; valid: {', '.join(LAWS)}")
    return LAWS.index(name)


@numba.njit(cache=True)
def robust_term(norm_phi1: float, eeb: float, layer: float) -> float:
    """The robust term of phi0: the paper's rho = ||phi1|| eeb, or with a boundary layer
    (``layer`` > 0, energy / s) rho^2 / layer where rho < layer (continuous at rho = layer,
    and the correction's robust part -eeb^2 phi1 / layer is then linear in phi1, so the law
    is continuous at x = x*). Inside the layer the condition is weaker than the paper's by
    rho - rho^2 / layer <= layer / 4 (docs/control-laws.md, *The robust term*)."""
    rho = norm_phi1 * eeb
    if layer > 0.0 and rho < layer:
        return rho * rho / layer
    return rho


@numba.njit(cache=True)
def rre_scalars(Mgs1: np.ndarray, Mgs0: np.ndarray, f_x: np.ndarray, B: np.ndarray,
                u_ref: np.ndarray, d_check: np.ndarray, xdot_ref: np.ndarray,
                eeb: float, rate: float, energy: float,
                layer: float) -> tuple[float, float, float]:
    """(phi0, phi1[0], phi1[1]) of :func:`rre_terms_layered` without arrays: the products
    with B and the dot products as loops in index order (no BLAS call, no allocation: the
    control step's form)."""
    p0 = 0.0
    p1 = 0.0
    for i in range(6):
        p0 += B[i, 0] * Mgs1[i]
        p1 += B[i, 1] * Mgs1[i]
    w0 = u_ref[0] + d_check[0]
    w1 = u_ref[1] + d_check[1]
    flow = 0.0  # (M(x) gs1)^T (f(x) + B (u* + d_check))
    ref = 0.0  # (M(x*) gs0)^T xdot*
    for i in range(6):
        flow += Mgs1[i] * (f_x[i] + (B[i, 0] * w0 + B[i, 1] * w1))
        ref += Mgs0[i] * xdot_ref[i]
    norm_phi1 = np.sqrt(p0 * p0 + p1 * p1)
    return flow + robust_term(norm_phi1, eeb, layer) - ref + rate * energy, p0, p1


@numba.njit(cache=True)
def rre_terms_layered(Mgs1: np.ndarray, Mgs0: np.ndarray, f_x: np.ndarray, B: np.ndarray,
                      u_ref: np.ndarray, d_check: np.ndarray, xdot_ref: np.ndarray,
                      eeb: float, rate: float, energy: float,
                      layer: float) -> tuple[float, np.ndarray]:
    """:func:`rre_terms` with the robust term of :func:`robust_term` (``layer`` 0: the
    paper's, bitwise); computed by :func:`rre_scalars`."""
    phi0, p0, p1 = rre_scalars(Mgs1, Mgs0, f_x, B, u_ref, d_check, xdot_ref, eeb, rate,
                               energy, layer)
    phi1 = np.empty(2)
    phi1[0] = p0
    phi1[1] = p1
    return phi0, phi1


@numba.njit(cache=True)
def rre_terms(Mgs1: np.ndarray, Mgs0: np.ndarray, f_x: np.ndarray, B: np.ndarray,
              u_ref: np.ndarray, d_check: np.ndarray, xdot_ref: np.ndarray,
              eeb: float, rate: float, energy: float) -> tuple[float, np.ndarray]:
    """(phi0, phi1 (2,)) of the RRE condition; all vectors in paper units (see module doc).

    Mgs1 = M(x) gamma_s(1), Mgs0 = M(x*) gamma_s(0), f_x = f(x) (6,); B (6, 2); u_ref,
    d_check (2,) N; xdot_ref (6,) the reference's derivative; eeb N; rate 1/s; energy E.
    """
    return rre_terms_layered(Mgs1, Mgs0, f_x, B, u_ref, d_check, xdot_ref, eeb, rate, energy,
                             0.0)


@numba.njit(cache=True)
def min_norm_scalars(phi0: float, p0: float, p1: float) -> tuple[float, float]:
    """k* = (k0, k1) of eq:qp-robust for phi1 = (p0, p1): 0 if phi0 <= 0 else
    -phi0 phi1 / ||phi1||^2."""
    n2 = p0 * p0 + p1 * p1
    if phi0 > 0.0 and n2 > 0.0:
        return -phi0 * p0 / n2, -phi0 * p1 / n2
    return 0.0, 0.0


@numba.njit(cache=True)
def min_norm_correction(phi0: float, phi1: np.ndarray) -> np.ndarray:
    """k* of eq:qp-robust: 0 if phi0 <= 0 else -phi0 phi1 / ||phi1||^2, (2,)."""
    k = np.empty(2)
    k[0], k[1] = min_norm_scalars(phi0, phi1[0], phi1[1])
    return k


@numba.njit(cache=True)
def correction_scalars(law: int, phi0: float, p0: float, p1: float, e0: float,
                       e1: float) -> tuple[float, float]:
    """(u - u*) of :func:`law_correction` for phi1 = (p0, p1) and the estimate's excess
    e = d_check - d_ref (N), as two floats."""
    if law == LAW_MIN_NORM:
        return min_norm_scalars(phi0, p0, p1)
    phi0_nominal = phi0 - (p0 * e0 + p1 * e1)
    k0, k1 = min_norm_scalars(phi0_nominal, p0, p1)
    return k0 - e0, k1 - e1


@numba.njit(cache=True)
def law_correction(law: int, phi0: float, phi1: np.ndarray, d_check: np.ndarray,
                   d_ref: np.ndarray) -> np.ndarray:
    """u - u* (2,) of the law with code ``law`` (:data:`LAWS`) before saturation.

    min-norm: k* of eq:qp-robust (d_ref unused). cancel: -(d_check - d_ref) + k', k' the
    min-norm solution of phi0(d_ref) + phi1^T k' <= 0 with
    phi0(d_ref) = phi0 - phi1^T (d_check - d_ref) (phi0 evaluated with d_check, as
    :func:`rre_terms` returns it). d_check, d_ref (2,) N.
    """
    k = np.empty(2)
    k[0], k[1] = correction_scalars(law, phi0, phi1[0], phi1[1], d_check[0] - d_ref[0],
                                    d_check[1] - d_ref[1])
    return k


@numba.njit(cache=True)
def clip_value(v: float, lo: float, hi: float) -> tuple[float, bool]:
    """v clipped to [lo, hi] and whether it was clipped (one rotor of :func:`clip_to_box`)."""
    if v < lo:
        return lo, True
    if v > hi:
        return hi, True
    return v, False


@numba.njit(cache=True)
def clip_to_box(u: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> tuple[np.ndarray, bool]:
    """u clipped to [u_min, u_max] per rotor and whether any component was clipped."""
    out = u.copy()
    clipped = False
    for i in range(u.shape[0]):
        out[i], hit = clip_value(out[i], u_min[i], u_max[i])
        clipped = clipped or hit
    return out, clipped


def min_norm_law(phi0: float, phi1: np.ndarray, u_ref: np.ndarray, u_min: np.ndarray,
                 u_max: np.ndarray) -> tuple[np.ndarray, bool, bool]:
    """u = clip(u* + k*), whether it saturated and whether the condition holds for it."""
    k = min_norm_correction(phi0, phi1)
    u, saturated = clip_to_box(u_ref + k, u_min, u_max)
    satisfied = phi0 + float(phi1 @ (u - u_ref)) <= 1e-9 * max(1.0, abs(phi0))
    return u, saturated, satisfied


def contraction_law(law: str, phi0: float, phi1: np.ndarray, d_check: np.ndarray,
                    u_ref: np.ndarray, u_min: np.ndarray, u_max: np.ndarray,
                    d_ref: np.ndarray | None = None) -> tuple[np.ndarray, bool, bool]:
    """u = clip(u* + law_correction), whether it saturated and whether the condition
    phi0 + phi1^T (u - u*) <= 0 holds for it (to 1e-9 relative), for a law by name
    (d_ref default 0: no learned disturbance in the reference)."""
    d_ref = np.zeros(2) if d_ref is None else np.asarray(d_ref, dtype=float)
    k = law_correction(law_code(law), phi0, phi1, np.asarray(d_check, dtype=float), d_ref)
    u, saturated = clip_to_box(u_ref + k, u_min, u_max)
    satisfied = phi0 + float(phi1 @ (u - u_ref)) <= 1e-9 * max(1.0, abs(phi0))
    return u, saturated, satisfied
