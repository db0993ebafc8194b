"""The names of the contraction core that the command line shows, without loading its
numerical modules (numba, scipy, cvxpy): the shipped metric artifacts and how a ``--metric``
value resolves to a file, the feature bases, the synthesis methods.

:mod:`decm_mj.ccm.metric` and :mod:`decm_mj.ccm.build` re-export them; this module is their
one definition.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from decm_mj.fileio import PACKAGE_DATA_DIR

#: The feature bases of W(x) and their kernel codes (:mod:`decm_mj.ccm.metric`).
FEATURE_KINDS = {"trig": 0, "poly": 1}
#: How a metric is synthesized (:func:`decm_mj.ccm.build.synth_ccm`): certified
#: sum-of-squares or gridded LMIs.
METHODS = ("sos", "grid")
DATA_DIR = PACKAGE_DATA_DIR
DEFAULT_METRIC_PATH = DATA_DIR / "metric.npz"
AUTHORS_METRIC_PATH = DATA_DIR / "metric_authors.npz"
#: Named metric artifacts: ``own`` (the project's synthesized metric, the default) and
#: ``authors`` (the paper authors' published metric, see :mod:`decm_mj.ccm.authors`).
METRIC_NAMES = {"own": DEFAULT_METRIC_PATH, "authors": AUTHORS_METRIC_PATH}


@dataclass(frozen=True)
class SolverDefaults:
    """The synthesis settings the command line shows as defaults (one definition: the
    settings classes of :mod:`decm_mj.ccm.sos` and :mod:`decm_mj.ccm.synthesis` take theirs
    from here). margin, max_margin: 1/s; tolerance: Clarabel's (dimensionless);
    max_condition_number: w_upper / w_lower."""

    margin: float = 1e-6
    max_margin: float = 1e-4
    tolerance: float = 1e-9
    max_condition_number: float = 1e4


#: The sum-of-squares synthesis' defaults.
SOS_DEFAULTS = SolverDefaults()
#: The gridded synthesis' defaults (its tolerance only is shown).
GRID_DEFAULTS = SolverDefaults(tolerance=1e-8)


class MetricError(ValueError):
    """A metric file that is missing, corrupt, or not positive definite."""


def resolve_metric_path(metric: str | os.PathLike | None = None) -> Path:
    """The file of a metric name (``own``, ``authors``; None = ``own``) or a path.

    MetricError for a string that is neither a name nor an existing file.
    """
    if metric is None:
        return DEFAULT_METRIC_PATH
    if isinstance(metric, str) and metric in METRIC_NAMES:
        return METRIC_NAMES[metric]
    path = Path(metric)
    if not path.exists() and isinstance(metric, str) and path.suffix == "" \
            and len(path.parts) == 1:
        raise MetricError(f"unknown metric {metric!r}; valid: {', '.join(METRIC_NAMES)} or "
                          "the path of a metric file written by `decm-mj synth-ccm`")
    return path


__all__ = ["AUTHORS_METRIC_PATH", "DATA_DIR", "DEFAULT_METRIC_PATH", "FEATURE_KINDS",
           "GRID_DEFAULTS", "METHODS", "METRIC_NAMES", "SOS_DEFAULTS", "MetricError",
           "SolverDefaults", "resolve_metric_path"]
