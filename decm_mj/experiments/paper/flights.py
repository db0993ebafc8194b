"""The paper suite's flights through the one store of flights.

:func:`run_experiments` takes experiments (objects with ``.name`` and ``.settings``, a
:class:`~decm_mj.experiments.settings.RunSettings`; optional ``.groups`` and
``.recording``), resolves each once and flies them with the store's driver
(:func:`decm_mj.experiments.store.driver.fly_store`) into the results folder: each flight in
``runs/<address[:16]>/``, ``results.parquet`` / ``results.csv``, and the experiment names in
``names.json`` and ``by-name/<name>``. It returns one
:class:`~decm_mj.experiments.paper.records.RunRecord` per experiment, in list order, with the
derived metrics of its rollout.

Resuming is the store's one rule (:mod:`decm_mj.experiments.store.resume`). Experiments
that need a learned model that cannot be loaded are recorded as "skipped" with the command
that makes it. Ctrl-C stops after the flights in progress; the unflown experiments get
status "interrupted".
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

from decm_mj.experiments.paper.records import RunRecord, derived_metrics, record_status
from decm_mj.experiments.resolve import Flight, resolve
from decm_mj.experiments.store.driver import StoreRun, fly_store
from decm_mj.experiments.store.folders import stored_summary
from decm_mj.experiments.store.names import LINKS_DIR
from decm_mj.experiments.store.record_modes import ROLLOUT_ONLY
from decm_mj.simulation.rollout import Rollout


def _groups(experiment) -> tuple[str, ...]:
    return tuple(getattr(experiment, "groups", ()) or ())


def record_mode(experiment) -> str:
    """The store's record mode of an experiment: its recording too, or the rollout only."""
    return "all" if getattr(experiment, "recording", True) else ROLLOUT_ONLY


def _record(experiment, status: str, reason: str) -> RunRecord:
    return RunRecord(name=experiment.name, groups=_groups(experiment),
                     directory=f"{LINKS_DIR}/{experiment.name}",
                     settings=experiment.settings.to_dict(), status=status, reason=reason)


def skipped_record(experiment, reason: str) -> RunRecord:
    """The record of an experiment that was not flown (``reason`` says why)."""
    return _record(experiment, "skipped", reason)


def record_from_row(results_dir: str | os.PathLike, experiment, row: dict,
                    resumed: bool = False) -> RunRecord:
    """The record of an experiment from its stored row (and the flight's files)."""
    root = Path(results_dir)
    summary = stored_summary(root, row) if row.get("flown") else None
    derived: dict = {}
    rollout_path = root / str(row["directory"]) / "rollout.npz"
    if summary is not None and rollout_path.is_file():
        try:
            rollout = Rollout.load(rollout_path)
        except Exception as exc:  # a damaged file: named, and the record goes on without it
            print(f"flight {row['directory']} ({experiment.name}): rollout.npz cannot be read "
                  f"({type(exc).__name__}: {exc}); its derived metrics are left out",
                  file=sys.stderr)
        else:
            derived = derived_metrics(rollout, summary)
    return RunRecord(name=experiment.name, groups=_groups(experiment),
                     directory=str(row["directory"]), settings=experiment.settings.to_dict(),
                     status=record_status(summary),
                     summary=summary, derived=derived,
                     reason=(summary or {}).get("reason") or row.get("error"),
                     wall_time_s=0.0 if resumed else float(row.get("flight_wall_time_s") or 0.0))


def unavailable_model(flight: Flight) -> str | None:
    """Why the flight's learned model cannot be loaded (with the command that makes it), or
    None (no learning, or the model loads; it is then kept for the flight)."""
    from decm_mj.learning import LearnedModelError

    if flight.learned_file is None:
        return None
    try:
        flight.learned_model  # noqa: B018 (loaded once, kept by the flight)
    except LearnedModelError as exc:  # includes ModelArtifactMissingError
        case = flight.settings.learning
        return f"learned model {case!r} unavailable ({exc}); make it with " \
               f"`decm-mj train --model {case}`"
    return None


def resolve_experiments(experiments: Sequence) -> tuple[list[Flight], dict[int, str]]:
    """(each experiment's Flight, {index: why it is skipped})."""
    flights = [resolve(e.settings) for e in experiments]
    skipped = {i: reason for i, f in enumerate(flights)
               if (reason := unavailable_model(f)) is not None}
    return flights, skipped


def run_experiments(experiments: Sequence, results_dir: str | os.PathLike, executor, *,
                    progress: bool = True, on_start=None) -> tuple[list[RunRecord], StoreRun]:
    """Fly every experiment into the store ``results_dir`` on ``executor`` (see the module
    docstring) and return (the records in list order, the store's run)."""
    experiments = list(experiments)
    flights, skipped = resolve_experiments(experiments)
    runnable = [i for i in range(len(experiments)) if i not in skipped]
    run = fly_store([flights[i] for i in runnable], results_dir, executor,
                    names=[experiments[i].name for i in runnable],
                    record=[record_mode(experiments[i]) for i in runnable],
                    progress=progress, log=print if progress else _quiet, on_start=on_start)
    records = []
    by_index = dict(zip(runnable, range(len(runnable)), strict=True))
    for i, e in enumerate(experiments):
        if i in skipped:
            records.append(skipped_record(e, skipped[i]))
            continue
        row = run.rows.get(by_index[i])
        records.append(_record(e, "interrupted", "not flown: interrupted (Ctrl-C)")
                       if row is None else
                       record_from_row(results_dir, e, row, resumed=by_index[i] in run.resumed))
    return records, run


def _quiet(*_args) -> None:
    return None


__all__ = ["record_from_row", "record_mode", "resolve_experiments", "run_experiments",
           "skipped_record", "unavailable_model"]
