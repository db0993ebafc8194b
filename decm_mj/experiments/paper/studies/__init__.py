"""The paper's studies, one module each, registered here in presentation order.

A study module holds everything of one study: its parameters (frozen dataclasses, the full
and the quick suite's), its flights, its claims with their checks, its figures and its
tables, and ends with ``STUDY = Study(...)`` (:class:`~decm_mj.experiments.paper.study.Study`).
:data:`STUDY_MODULES` lists the modules, as dm_control's suite lists its domains: adding a
study is one new module and one line here (docs/architecture.md, *Add a study*).
:data:`STUDIES` is their registry (:class:`~decm_mj.experiments.paper.study.StudyRegistry`):
paper section V and the appendix (tag "paper") and the studies beyond the paper (tag
"beyond-paper").
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable

from decm_mj.experiments.paper.study import Claim, StudyRegistry

#: The study modules, in presentation order (a name without a dot is a module of this
#: package; a dotted name is imported as it is, e.g. a study of the user's own).
STUDY_MODULES: tuple[str, ...] = (
    "tracking",
    "disturbance",
    "energy",
    "cost",
    "delay",
    "filters",
    "filters_nodelay",
    "exploration",
    "montecarlo",
    "ode",
    "robustness",
    "control_dt",
    "margin",
)


def registry(modules: Iterable[str] = STUDY_MODULES) -> StudyRegistry:
    """The registry of the studies of ``modules`` (each module's ``STUDY``), in order."""
    found = []
    for name in modules:
        module = importlib.import_module(name if "." in name else f"{__name__}.{name}")
        study = getattr(module, "STUDY", None)
        if study is None:
            raise ValueError(f"study module {module.__name__} defines no STUDY")
        found.append(study)
    return StudyRegistry(found)


#: Every study of the suite, in presentation order.
STUDIES: StudyRegistry = registry()
#: Every claim of the suite, P1..P16 then T1..T7.
CLAIMS: tuple[Claim, ...] = STUDIES.claims()

__all__ = ["CLAIMS", "STUDIES", "STUDY_MODULES", "registry"]
