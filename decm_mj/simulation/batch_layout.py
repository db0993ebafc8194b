"""The memory layout of the batched closed loop's arrays (:mod:`decm_mj.simulation.batch_kernels`):
the per-flight scalar slots of ``fl_i`` (int64, ``I_*``) and ``fl_f`` (float64, ``F_*``),
the layout of the MuJoCo state rows (``lay``, ``L_*``), the arrays of the flat buffers
(:data:`ARRAYS`, ids ``A_*``) and the flags the kernels leave for the Python driver.
"""

from __future__ import annotations

import numba

#: Consecutive non-converged geodesics that end a flight (closed_loop.GEODESIC_FAILURE_LIMIT).
GEODESIC_FAILURE_LIMIT = 5


def _slots(names):
    return {name: i for i, name in enumerate(names)}, len(names)


_I, I_SIZE = _slots((
    "active", "K", "step", "log_next", "log_n", "consec", "ok", "py", "code", "hit",
    "pending", "contacts", "clipped", "delay", "q_head", "q_count", "ending", "stepped",
    "k_cur", "n_mon", "kind", "mode", "body", "lagged", "learned", "predicting", "estimating",
    "noise", "fail", "fail_k", "has_out", "first_step", "log_lag", "k_hold"))
I_ACTIVE, I_K, I_STEP, I_LOG_NEXT, I_LOG_N = (_I[n] for n in ("active", "K", "step",
                                                              "log_next", "log_n"))
I_CONSEC, I_OK, I_PY, I_CODE, I_HIT = (_I[n] for n in ("consec", "ok", "py", "code", "hit"))
I_PENDING, I_CONTACTS, I_CLIPPED, I_DELAY = (_I[n] for n in ("pending", "contacts", "clipped",
                                                             "delay"))
I_Q_HEAD, I_Q_COUNT, I_ENDING, I_STEPPED = (_I[n] for n in ("q_head", "q_count", "ending",
                                                            "stepped"))
I_K_CUR, I_N_MON, I_KIND, I_MODE, I_BODY = (_I[n] for n in ("k_cur", "n_mon", "kind", "mode",
                                                            "body"))
I_LAGGED, I_LEARNED, I_PREDICTING, I_ESTIMATING = (_I[n] for n in ("lagged", "learned",
                                                                   "predicting", "estimating"))
I_NOISE, I_FAIL, I_FAIL_K, I_HAS_OUT = (_I[n] for n in ("noise", "fail", "fail_k", "has_out"))
I_FIRST_STEP, I_LOG_LAG, I_K_HOLD = _I["first_step"], _I["log_lag"], _I["k_hold"]

_F, F_SIZE = _slots((
    "t0", "dt_c", "dt_s", "inv_dt", "cost", "hover1", "hover2", "lo1", "lo2", "hi1", "hi2",
    "app1", "app2", "uc1", "uc2", "hit_speed", "arm",
    "ax0", "ax1", "az0", "az1", "flip", "wmax", "v2max",
    "std0", "std1", "std2", "std3", "std4", "std5",
    "lxr0", "lxr1", "lxr2", "lxr3", "lxr4", "lxr5", "lur0", "lur1",
    "oxr0", "oxr1", "oxr2", "oxr3", "oxr4", "oxr5", "our0", "our1",
    "bapp1", "bapp2",
    "x0", "x1", "x2", "x3", "x4", "x5"))
F_T0, F_DT_C, F_DT_S, F_INV_DT, F_COST = (_F[n] for n in ("t0", "dt_c", "dt_s", "inv_dt",
                                                          "cost"))
F_HOVER, F_LO, F_HI, F_APP, F_UC = _F["hover1"], _F["lo1"], _F["hi1"], _F["app1"], _F["uc1"]
F_HIT_SPEED, F_ARM, F_LIMITS, F_STD = _F["hit_speed"], _F["arm"], _F["ax0"], _F["std0"]
F_LXR, F_LUR, F_OXR, F_OUR = _F["lxr0"], _F["lur0"], _F["oxr0"], _F["our0"]
F_BAPP, F_X = _F["bapp1"], _F["x0"]

# layout of the MuJoCo state rows and the model (lay, int64)
L_TIME, L_QPOS, L_QVEL, L_CTRL, L_XFRC, L_ACT1, L_ACT2, L_S, L_L, L_CHUNK = range(10)
L_SIZE = 10

# the arrays in the flat buffers (spec rows); group of each: F float64, I int64, U uint8,
# R read-only float64, RI read-only int64
ARRAYS = (
    ("fl_f", "F"), ("coef", "F"), ("factor", "F"), ("work", "F"), ("gout", "F"), ("est", "F"),
    ("fbuf", "F"), ("pbuf", "F"), ("tab_xdot", "F"), ("noise", "F"), ("q_u", "F"),
    ("params", "F"), ("gust", "F"), ("xm", "F"), ("u", "F"), ("dout", "F"), ("dhat", "F"),
    ("s_energy", "F"), ("s_eeb", "F"), ("s_x", "F"), ("s_d", "F"), ("s_dp", "F"),
    ("s_eoh", "F"), ("s_pred", "F"), ("s_cmd_us", "F"), ("s_geo_us", "F"),
    ("l_t", "F"), ("l_x", "F"), ("l_xr", "F"), ("l_u", "F"), ("l_uc", "F"), ("l_ur", "F"),
    ("l_e", "F"), ("l_dt", "F"), ("l_dl", "F"), ("l_de", "F"), ("l_eeb", "F"),
    ("l_coef", "F"), ("l_xs", "F"), ("l_xl", "F"),
    ("fl_i", "I"), ("istate", "I"), ("ibuf", "I"), ("q_step", "I"), ("lay", "I"),
    ("s_flags", "U"), ("l_flags", "U"),
    ("now_x", "R"), ("now_u", "R"), ("tab_x", "R"), ("tab_u", "R"), ("tab_dref", "R"),
    ("zeros2", "R"), ("mlp", "R"),
    ("mlp_table", "RI"),
)
A = {name: i for i, (name, _) in enumerate(ARRAYS)}
A_COUNT = len(ARRAYS)
(A_FL_F, A_COEF, A_FACTOR, A_WORK, A_GOUT, A_EST, A_FBUF, A_PBUF, A_TAB_XDOT, A_NOISE, A_Q_U,
 A_PARAMS, A_GUST, A_XM, A_U, A_DOUT, A_DHAT, A_S_ENERGY, A_S_EEB, A_S_X, A_S_D, A_S_DP,
 A_S_EOH, A_S_PRED, A_S_CMD_US, A_S_GEO_US, A_L_T, A_L_X, A_L_XR, A_L_U, A_L_UC, A_L_UR,
 A_L_E, A_L_DT, A_L_DL, A_L_DE, A_L_EEB, A_L_COEF, A_L_XS, A_L_XL, A_FL_I, A_ISTATE, A_IBUF,
 A_Q_STEP, A_LAY, A_S_FLAGS, A_L_FLAGS, A_NOW_X, A_NOW_U, A_TAB_X, A_TAB_U, A_TAB_DREF,
 A_ZEROS2, A_MLP, A_MLP_TABLE) = range(A_COUNT)
SPEC_WIDTH = 6  # offset, ndim, d0, d1, d2, d3
L_ACTIVATION = L_SIZE  # the learned model's activation code (lay slot after the layout)
LAY_SIZE = L_SIZE + 1

# Python flags (fl_i[:, I_PY])
PY_CONTACT, PY_VERDICT, PY_STEP_ERROR, PY_FINAL, PY_INTERRUPTED = 1, 2, 4, 8, 16
# why a flight failed (fl_i[:, I_FAIL])
FAIL_NONE, FAIL_NONFINITE, FAIL_GEODESIC = 0, 1, 2
# per-sample flag bits (s_flags) and log-row flag bits (l_flags)
SAT, RRE, GEO, GUARD = 1, 2, 4, 8
ROW_SAT, ROW_CONV, ROW_RRE, ROW_SAMPLE = 1, 2, 4, 8



@numba.njit(cache=True, inline="always")
def _v1(buf, spec, a):
    o = spec[a, 0]
    return buf[o:o + spec[a, 2]]


@numba.njit(cache=True, inline="always")
def _v2(buf, spec, a):
    o = spec[a, 0]
    d0 = spec[a, 2]
    d1 = spec[a, 3]
    return buf[o:o + d0 * d1].reshape((d0, d1))


@numba.njit(cache=True, inline="always")
def _v3(buf, spec, a):
    o = spec[a, 0]
    d0 = spec[a, 2]
    d1 = spec[a, 3]
    d2 = spec[a, 4]
    return buf[o:o + d0 * d1 * d2].reshape((d0, d1, d2))


@numba.njit(cache=True, inline="always")
def _v4(buf, spec, a):
    o = spec[a, 0]
    d0 = spec[a, 2]
    d1 = spec[a, 3]
    d2 = spec[a, 4]
    d3 = spec[a, 5]
    return buf[o:o + d0 * d1 * d2 * d3].reshape((d0, d1, d2, d3))


@numba.njit(cache=True)
def _views(F, I, U, R, RI, spec):
    """The batch's arrays as views of the flat buffers (see the module docstring)."""
    ctrl_bufs = (_v3(F, spec, A_COEF), _v3(F, spec, A_FACTOR), _v2(F, spec, A_WORK),
                 _v2(F, spec, A_GOUT), _v2(I, spec, A_ISTATE), _v2(F, spec, A_EST),
                 _v2(F, spec, A_FBUF), _v2(I, spec, A_IBUF), _v2(F, spec, A_PBUF))
    tables = (_v3(R, spec, A_NOW_X), _v3(R, spec, A_NOW_U), _v3(R, spec, A_TAB_X),
              _v3(R, spec, A_TAB_U), _v3(F, spec, A_TAB_XDOT),
              _v3(R, spec, A_TAB_DREF))
    lay = _v1(I, spec, A_LAY)
    learned = (lay[L_ACTIVATION], _v2(RI, spec, A_MLP_TABLE), _v1(R, spec, A_MLP))
    samples = (_v2(F, spec, A_S_ENERGY), _v2(F, spec, A_S_EEB), _v3(F, spec, A_S_X),
               _v3(F, spec, A_S_D), _v2(U, spec, A_S_FLAGS), _v3(F, spec, A_S_DP),
               _v2(F, spec, A_S_EOH), _v3(F, spec, A_S_PRED),
               _v2(F, spec, A_S_CMD_US), _v2(F, spec, A_S_GEO_US))
    logs = (_v2(F, spec, A_L_T), _v3(F, spec, A_L_X), _v3(F, spec, A_L_XR),
            _v3(F, spec, A_L_U), _v3(F, spec, A_L_UC), _v3(F, spec, A_L_UR),
            _v2(F, spec, A_L_E), _v3(F, spec, A_L_DT), _v3(F, spec, A_L_DL),
            _v3(F, spec, A_L_DE), _v2(F, spec, A_L_EEB), _v2(U, spec, A_L_FLAGS),
            _v4(F, spec, A_L_COEF), _v3(F, spec, A_L_XS), _v3(F, spec, A_L_XL))
    scratch = (_v2(F, spec, A_XM), _v2(F, spec, A_U), _v2(F, spec, A_DOUT),
               _v2(F, spec, A_DHAT), _v1(R, spec, A_ZEROS2))
    return (_v2(I, spec, A_FL_I), _v2(F, spec, A_FL_F), lay, ctrl_bufs, tables,
            _v3(F, spec, A_NOISE), learned, _v2(I, spec, A_Q_STEP),
            _v3(F, spec, A_Q_U), _v2(F, spec, A_PARAMS), _v3(F, spec, A_GUST),
            samples, logs, scratch)


__all__ = ["ARRAYS", "A_COUNT", "F_SIZE", "GEODESIC_FAILURE_LIMIT", "I_SIZE", "LAY_SIZE",
           "SPEC_WIDTH"]
