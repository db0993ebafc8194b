"""Studies as objects: a study owns its flights, its claims, its figures and its tables.

A :class:`Study` is one definition: the flights it needs (a function of its own parameters,
one set for the full suite and one for ``--quick``), the :class:`Claim` objects checked from
those flights, the figures and the tables drawn from them. A :class:`StudyRegistry` holds
the studies in presentation order and finds them by name or tag (like dm_control's tagged
task containers); :mod:`decm_mj.experiments.paper.studies` builds the suite's registry from
the study modules, one module per study.

Words: a flight's result is its *status* (its summary's ``status``: ok, crashed, ...); a
claim's result is its *outcome*, one of :data:`OUTCOMES`, computed by its check from the run
records:

* ``reproduced``: the criterion holds on every case the claim names, and every case flew;
* ``partly reproduced``: it holds on some cases and fails on others;
* ``not reproduced``: it fails on every case checked;
* ``undecided``: it holds on every case that flew, but some of its cases did not fly (the
  outcome's text says how many: "undecided (1 of 12 cases flew)");
* ``not checked``: none of the runs it needs flew (the reason is given);
* ``error``: computing the outcome raised (a bug; ``decm-mj paper`` exits non-zero).

Adding a claim is one more ``Claim(id, name, text, source, criterion, check, thresholds)``
in its study's ``claims``; adding a study is one module ending with ``STUDY = Study(...)``
and its line in :data:`decm_mj.experiments.paper.studies.STUDY_MODULES`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from decm_mj.controllers.contraction import CONTRACTION_CONTROLLERS
from decm_mj.experiments.paper.evidence import MissingRuns, coverage_note
from decm_mj.experiments.paper.figures import FigureSpec
from decm_mj.experiments.paper.records import RunRecord
from decm_mj.experiments.paper.tables import Table
from decm_mj.experiments.settings import RunSettings

#: The proposed controller; the other contraction controllers are its baselines.
PROPOSED = CONTRACTION_CONTROLLERS[0]
BASELINES = tuple(c for c in CONTRACTION_CONTROLLERS if c != PROPOSED)

OUTCOMES = ("reproduced", "partly reproduced", "not reproduced", "undecided", "not checked",
            "error")


@dataclass(frozen=True)
class Evidence:
    """What a claim's check found: one bool per case checked (``checks``), the numbers
    behind them, the runs used, and the cases that did not fly (``missing``, each "case
    (why)"). ``flown`` is the number of cases that flew (default: one per check);
    ``outcome`` is set only by a check with its own rule (a trend, "for some case")."""

    checks: tuple[bool, ...]
    numbers: str
    runs: tuple[str, ...] = ()
    missing: tuple[str, ...] = ()
    flown: int | None = None
    outcome: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "checks", tuple(bool(c) for c in self.checks))
        object.__setattr__(self, "runs", tuple(dict.fromkeys(self.runs)))
        object.__setattr__(self, "missing", tuple(dict.fromkeys(self.missing)))
        if self.outcome is not None and self.outcome not in OUTCOMES:
            raise ValueError(f"unknown outcome {self.outcome!r}; valid: {OUTCOMES}")

    @property
    def cases_flown(self) -> int:
        return len(self.checks) if self.flown is None else self.flown


def outcome_of(checks: Sequence[bool], missing: Sequence[str] = ()) -> str:
    """The outcome of per-case checks when ``missing`` cases did not fly (module doc)."""
    if not checks:
        return "not checked"
    if all(checks):
        return "undecided" if missing else "reproduced"
    return "partly reproduced" if any(checks) else "not reproduced"


@dataclass(frozen=True)
class ClaimResult:
    """A claim's outcome with the numbers behind it, the runs it used and how many of its
    cases flew (``cases_flown`` of ``cases_total``; None when the claim does not count
    cases)."""

    claim_id: str
    text: str
    source: str
    criterion: str
    outcome: str
    numbers: str
    runs: tuple[str, ...] = ()
    name: str = ""
    cases_flown: int | None = None
    cases_total: int | None = None

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"unknown outcome {self.outcome!r}; valid: {OUTCOMES}")

    @property
    def outcome_text(self) -> str:
        """The outcome, with the case count when some cases did not fly."""
        if self.cases_total is not None and self.cases_flown is not None and \
                self.cases_flown < self.cases_total:
            return f"{self.outcome} ({self.cases_flown} of {self.cases_total} cases flew)"
        return self.outcome

    def to_dict(self) -> dict:
        return {"claim_id": self.claim_id, "name": self.name, "text": self.text,
                "source": self.source, "criterion": self.criterion, "outcome": self.outcome,
                "outcome_text": self.outcome_text, "numbers": self.numbers, "runs": list(self.runs),
                "cases_flown": self.cases_flown, "cases_total": self.cases_total}


@dataclass(frozen=True)
class Claim:
    """A claim with its criterion and thresholds: ``check(records, **thresholds) ->
    Evidence``. ``criterion`` may name thresholds as format fields (``{drop:g}``);
    ``claim_id`` is the report's number (P* the paper's, T* the testbed's), ``name`` a
    readable key. ``quick_outcome`` is the outcome ``decm-mj paper --quick`` must produce
    (None: the quick suite does not decide this claim)."""

    claim_id: str
    name: str
    text: str
    source: str
    criterion: str
    check: Callable[..., Evidence]
    thresholds: Mapping[str, float] = field(default_factory=dict, hash=False)
    quick_outcome: str | None = None

    def __post_init__(self) -> None:
        if self.quick_outcome is not None and self.quick_outcome not in OUTCOMES:
            raise ValueError(f"claim {self.claim_id}: unknown quick_outcome "
                             f"{self.quick_outcome!r}; valid: {OUTCOMES}")
        try:
            self.criterion.format(**self.thresholds)
        except (KeyError, IndexError, ValueError) as exc:
            raise ValueError(f"claim {self.claim_id}: criterion names a threshold it does "
                             f"not define ({exc})") from None

    @property
    def criterion_text(self) -> str:
        return self.criterion.format(**self.thresholds)

    def evaluate(self, records: Sequence[RunRecord]) -> ClaimResult:
        """The outcome from ``records``: MissingRuns -> not checked, a raise -> error."""
        flown = total = None
        try:
            ev = self.check(records, **self.thresholds)
            outcome = ev.outcome or outcome_of(ev.checks, ev.missing)
            numbers, runs = ev.numbers + coverage_note(list(ev.missing)), ev.runs
            flown, total = ev.cases_flown, ev.cases_flown + len(ev.missing)
        except MissingRuns as exc:
            outcome, numbers, runs = "not checked", f"missing: {exc}", ()
        except Exception as exc:  # a bug in a check: reported, and paper exits non-zero
            outcome, numbers, runs = "error", f"{type(exc).__name__}: {exc}", ()
        return ClaimResult(self.claim_id, self.text, self.source, self.criterion_text,
                           outcome, numbers, tuple(runs), self.name, flown, total)


#: A study's flights: (its parameters, the (study, name, settings) entries of the studies
#: before it) -> (name, settings) pairs; names are run directories below ``runs/``.
FlightsFn = Callable[[Any, Sequence[tuple[str, str, RunSettings]]],
                     Iterable[tuple[str, RunSettings]]]


@dataclass(frozen=True)
class Study:
    """One study: ``name`` is the group its flights carry in the records; ``full`` and
    ``quick`` its parameters (frozen dataclasses) in the full and the quick suite (None:
    not in the quick suite); ``flights(params, earlier)`` its flights; ``claims``,
    ``figures`` (FigureSpec) and ``tables`` (records -> Table) what is drawn from them.
    ``quick_statuses`` maps quick flights to the status the paper predicts for them."""

    name: str
    title: str
    flights: FlightsFn
    full: Any
    quick: Any = None
    claims: tuple[Claim, ...] = ()
    figures: tuple[FigureSpec, ...] = ()
    tables: tuple[Callable[[Sequence[RunRecord]], Table], ...] = ()
    tags: tuple[str, ...] = ()
    quick_statuses: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"study name must be a non-empty word, got {self.name!r}")


def _claim_order(c: Claim) -> tuple[str, int, str]:
    head, digits = c.claim_id.rstrip("0123456789"), c.claim_id[len(
        c.claim_id.rstrip("0123456789")):]
    return (head, int(digits) if digits else 0, c.claim_id)


class StudyRegistry(Mapping[str, Study]):
    """The studies of a suite by name, in presentation order (immutable; :meth:`add`
    returns a new registry). Names of studies, claim ids and names, figure files and
    table functions must be unique."""

    def __init__(self, studies: Iterable[Study] = ()) -> None:
        self._studies: dict[str, Study] = {}
        for s in studies:
            if s.name in self._studies:
                raise ValueError(f"study {s.name!r} defined twice")
            self._studies[s.name] = s
        seen: dict[str, str] = {}
        for c in self.claims():
            for key in (c.claim_id, c.name):
                if key in seen:
                    raise ValueError(f"claim id or name {key!r} used twice")
                seen[key] = c.claim_id
        files = [f.file for f in self.figures()]
        if len(files) != len(set(files)):
            raise ValueError(f"a figure file is used twice: {files}")

    def __getitem__(self, name: str) -> Study:
        try:
            return self._studies[name]
        except KeyError:
            raise KeyError(f"no study {name!r}; known: {tuple(self._studies)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._studies)

    def __len__(self) -> int:
        return len(self._studies)

    def add(self, study: Study) -> StudyRegistry:
        """A new registry with ``study`` appended."""
        return StudyRegistry((*self._studies.values(), study))

    def tagged(self, *tags: str) -> tuple[Study, ...]:
        """The studies carrying every tag of ``tags``, in order."""
        return tuple(s for s in self._studies.values() if set(tags) <= set(s.tags))

    def claims(self) -> tuple[Claim, ...]:
        """Every claim, P* then T*, by number."""
        return tuple(sorted((c for s in self._studies.values() for c in s.claims),
                            key=_claim_order))

    def claim(self, key: str) -> Claim:
        """The claim with id or name ``key``."""
        for c in self.claims():
            if key in (c.claim_id, c.name):
                return c
        raise KeyError(f"no claim {key!r}")

    def figures(self) -> tuple[FigureSpec, ...]:
        return tuple(f for s in self._studies.values() for f in s.figures)

    def tables(self, records: Sequence[RunRecord]) -> list[Table]:
        return [make(records) for s in self._studies.values() for make in s.tables]


def check_claims(records: Sequence[RunRecord], claims: Sequence[Claim]) -> list[ClaimResult]:
    """Every claim's outcome computed from ``records``."""
    return [c.evaluate(records) for c in claims]


__all__ = ["BASELINES", "OUTCOMES", "PROPOSED", "Claim", "ClaimResult", "Evidence",
           "FlightsFn", "Study", "StudyRegistry", "check_claims", "outcome_of"]
