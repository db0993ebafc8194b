"""The paper's experiment suite: which flights ``decm-mj paper`` runs.

The suite is the registry :data:`~decm_mj.experiments.paper.studies.STUDIES`
(:class:`~decm_mj.experiments.paper.study.Study` objects, one study module each, in
presentation order): paper section V and the appendix
(``tracking``, ``disturbance``, ``energy``, ``cost``, ``delay``, ``filter``,
``filter-nodelay``, ``exploration``; tag "paper") and the studies beyond the paper
(``montecarlo``, ``ode``, ``robustness``, ``control-dt``, ``margin-paper``; tag
"beyond-paper"). A :class:`SuiteConfig` holds each study's parameters: :data:`FULL` the
studies' full parameters, :data:`QUICK` their quick ones (``decm-mj paper --quick``).

:func:`build_experiments` turns a configuration into a tuple of :class:`Experiment` (a
named :class:`~decm_mj.experiments.settings.RunSettings`, readable in the store as
``by-name/<name>``, and the studies it belongs to); runs with equal settings are merged (one
flight serves several studies, e.g. task 1 / DE-CCM / none is a tracking, disturbance,
energy and cost run). :func:`expectation_problems` compares a quick run with what the paper
predicts for it (the studies' ``quick_statuses`` and the claims' ``quick_outcome``).

Running the list is :mod:`decm_mj.experiments.paper.flights`; the records it produces are
:mod:`decm_mj.experiments.paper.records`; the ``paper`` command is :mod:`decm_mj.commands.paper`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from decm_mj.experiments.paper.records import RunRecord
from decm_mj.experiments.paper.studies import STUDIES
from decm_mj.experiments.paper.study import BASELINES, PROPOSED, ClaimResult, StudyRegistry
from decm_mj.experiments.settings import RunSettings


@dataclass(frozen=True)
class SuiteConfig:
    """Which studies a suite flies, each with its parameters (frozen; :data:`FULL` and
    :data:`QUICK`): ``studies`` is (study name, parameters) pairs; ``record_all``: every run
    writes recording.rrd (else only the first)."""

    name: str
    studies: tuple[tuple[str, Any], ...]
    record_all: bool = True

    def __post_init__(self) -> None:
        names = [n for n, _ in self.studies]
        if len(names) != len(set(names)):
            raise ValueError(f"suite {self.name!r} names a study twice: {names}")

    def params(self, study: str) -> Any | None:
        """The parameters of ``study`` (None: not in this suite)."""
        return dict(self.studies).get(study)

    def with_params(self, study: str, params: Any) -> SuiteConfig:
        """A copy with ``study``'s parameters replaced (or the study added; None drops it)."""
        pairs = [(n, p) for n, p in self.studies if n != study]
        if params is not None:
            pairs.append((study, params))
        return SuiteConfig(self.name, tuple(pairs), self.record_all)


def suite_config(name: str, studies: StudyRegistry = STUDIES, *, quick: bool = False,
                 record_all: bool = True) -> SuiteConfig:
    """The suite of every study's full (or quick) parameters; studies without quick
    parameters are left out of a quick suite."""
    pairs = tuple((s.name, s.quick if quick else s.full) for s in studies.values())
    return SuiteConfig(name, tuple((n, p) for n, p in pairs if p is not None), record_all)


#: The full suite (``decm-mj paper``): sized for < 30 minutes on 2 cores.
FULL = suite_config("full")
#: ``decm-mj paper --quick``: task 1 without learning, shorter horizons (CI, < 5 minutes).
QUICK = suite_config("quick", quick=True, record_all=False)


@dataclass(frozen=True)
class Experiment:
    """One flight of the suite: ``name`` is its output subdirectory below ``runs/``;
    ``groups`` the studies that use it; ``recording`` whether recording.rrd is written."""

    name: str
    settings: RunSettings
    groups: tuple[str, ...]
    recording: bool = True

    def __post_init__(self) -> None:
        if not self.name or self.name.startswith("/") or ".." in self.name.split("/"):
            raise ValueError(f"experiment name must be a relative path, got {self.name!r}")


def _study_entries(cfg: SuiteConfig, studies: StudyRegistry
                   ) -> list[tuple[str, str, RunSettings]]:
    """(study, name, settings) for every study of ``cfg``, in the registry's order
    (duplicates kept)."""
    unknown = [n for n, _ in cfg.studies if n not in studies]
    if unknown:
        raise ValueError(f"suite {cfg.name!r} names unknown studies {unknown}; known: "
                         f"{tuple(studies)}")
    out: list[tuple[str, str, RunSettings]] = []
    for study in studies.values():
        params = cfg.params(study.name)
        if params is not None:
            out += [(study.name, name, s) for name, s in study.flights(params, tuple(out))]
    return out


def build_experiments(config: SuiteConfig | None = None, *, quick: bool = False,
                      studies: StudyRegistry = STUDIES) -> tuple[Experiment, ...]:
    """The experiment list of ``config`` (default :data:`QUICK` if quick else :data:`FULL`).

    Entries with equal settings are merged into the first one (its name, union of groups).
    Recording: every run when ``config.record_all``, otherwise only the first.
    """
    cfg = config or (QUICK if quick else FULL)
    merged: dict[RunSettings, tuple[str, list[str]]] = {}
    names: dict[str, RunSettings] = {}
    for group, name, settings in _study_entries(cfg, studies):
        if settings in merged:
            groups = merged[settings][1]
            if group not in groups:
                groups.append(group)
            continue
        if name in names:
            raise ValueError(f"experiment name {name!r} used for two different settings")
        names[name] = settings
        merged[settings] = (name, [group])
    return tuple(Experiment(name, settings, tuple(groups), cfg.record_all or i == 0)
                 for i, (settings, (name, groups)) in enumerate(merged.items()))


def expectation_problems(records: Sequence[RunRecord], claims: Sequence[ClaimResult],
                         studies: StudyRegistry = STUDIES) -> list[str]:
    """What in a quick run differs from the paper's predictions: a flight of a study's
    ``quick_statuses`` with another status (or absent), a claim with a ``quick_outcome``
    and another outcome. Empty when the run is as expected."""
    by_name = {r.name: r for r in records}
    problems = []
    for study in studies.values():
        for flight, expected in study.quick_statuses:
            r = by_name.get(flight)
            got = None if r is None or r.summary is None else r.summary.get("status")
            if got != expected:
                problems.append(f"flight {flight}: status {got or (r and r.status)!r}, "
                                f"expected {expected!r} ({study.name} study)")
    results = {c.claim_id: c for c in claims}
    for claim in studies.claims():
        if claim.quick_outcome is None:
            continue
        got = results.get(claim.claim_id)
        if got is None or got.outcome != claim.quick_outcome:
            problems.append(f"claim {claim.claim_id} ({claim.name}): outcome "
                            f"{None if got is None else got.outcome_text!r}, expected "
                            f"{claim.quick_outcome!r}")
    return problems


__all__ = ["BASELINES", "FULL", "PROPOSED", "QUICK", "STUDIES", "Experiment", "SuiteConfig",
           "build_experiments", "expectation_problems", "suite_config"]
