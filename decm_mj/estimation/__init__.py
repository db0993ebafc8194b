"""Disturbance estimation: the piecewise-constant estimator and its filter
(:mod:`decm_mj.estimation.estimator`, numba), the paper's bounds
(:mod:`decm_mj.estimation.bounds`) and the check of Theorem 1's conditions
(:mod:`decm_mj.estimation.theorem`). Importing this package loads none of them.
"""

#: The default estimation error bound after the first sample period (N): the paper's
#: empirical value.
DEFAULT_EEB = 0.1

__all__ = ["DEFAULT_EEB"]
