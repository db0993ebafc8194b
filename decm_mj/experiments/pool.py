"""Running the paper suite through the one store of flights.

:func:`run_experiments` takes experiments (objects with ``.name`` and ``.settings``, a
:class:`~decm_mj.experiments.flight.RunSettings`; optional ``.groups`` and ``.recording``)
and flies them with :func:`decm_mj.experiments.campaign.store.run_store` into the results
folder: each flight in ``runs/<address[:16]>/`` (content-addressed, written atomically,
``row.json`` last), ``results.parquet`` / ``results.csv``, and the experiment names in
``names.json`` and ``by-name/<name>`` (links to the flights' folders). It returns one
:class:`~decm_mj.experiments.records.RunRecord` per experiment, in list order, with the
derived metrics of its rollout.

Resuming is the store's one rule: a flight whose ``row.json`` exists is not flown again;
its address includes the flight code's hash, so a code change flies it again (plans stay
cached by their own key). Experiments that need a learned model that does not exist yet
are recorded as "skipped" with the command that makes it. Ctrl-C stops after the flights
in progress; the unflown experiments get status "interrupted".
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from decm_mj.experiments.campaign.flights import ROLLOUT_ONLY, flight_hash, record_status
from decm_mj.experiments.campaign.plans import (
    check_jobs,
    ensure_plan,
    missing_learning_cases,
    prepare_plans,
)
from decm_mj.experiments.campaign.store import (
    LINKS_DIR,
    finished_rows,
    run_store,
    stored_summary,
)
from decm_mj.experiments.records import RunRecord, derived_metrics
from decm_mj.simulation.rollout import Rollout


def _groups(experiment) -> tuple[str, ...]:
    return tuple(getattr(experiment, "groups", ()) or ())


def _record_mode(experiment) -> str:
    """The store's record mode of an experiment: its recording too, or the rollout only."""
    return "all" if getattr(experiment, "recording", True) else ROLLOUT_ONLY


def skipped_record(experiment, reason: str) -> RunRecord:
    """The record of an experiment that was not flown (``reason`` says why)."""
    return RunRecord(name=experiment.name, groups=_groups(experiment),
                     directory=f"{LINKS_DIR}/{experiment.name}",
                     settings=experiment.settings.to_dict(), status="skipped", reason=reason)


def _interrupted_record(experiment) -> RunRecord:
    return RunRecord(name=experiment.name, groups=_groups(experiment),
                     directory=f"{LINKS_DIR}/{experiment.name}",
                     settings=experiment.settings.to_dict(), status="interrupted",
                     reason="not flown: interrupted (Ctrl-C)")


def record_from_row(results_dir: str | os.PathLike, experiment, row: dict,
                    resumed: bool = False) -> RunRecord:
    """The record of an experiment from its stored row (and the flight's files)."""
    root = Path(results_dir)
    summary = stored_summary(root, row) if row.get("flown") else None
    status = record_status(summary)
    reason = (summary or {}).get("reason") or row.get("error")
    derived: dict = {}
    rollout_path = root / str(row["directory"]) / "rollout.npz"
    if summary is not None and rollout_path.is_file():
        derived = derived_metrics(Rollout.load(rollout_path), summary)
    wall = 0.0 if resumed else float(row.get("flight_wall_time_s") or 0.0)
    return RunRecord(name=experiment.name, groups=_groups(experiment),
                     directory=str(row["directory"]), settings=experiment.settings.to_dict(),
                     status=status, summary=summary, derived=derived, reason=reason,
                     wall_time_s=wall)


def count_finished(experiments: Sequence, results_dir: str | os.PathLike) -> int:
    """How many of the experiments are finished in ``results_dir`` (the store's resume
    rule: a run of the suite now would not fly them)."""
    experiments = list(experiments)
    missing = missing_learning_cases(e.settings.learning for e in experiments)
    runnable = [e for e in experiments if e.settings.learning not in missing]
    addresses = [flight_hash(e.settings) for e in runnable]
    return len(finished_rows(Path(results_dir), addresses,
                             [_record_mode(e) for e in runnable]))


def run_experiments(experiments: Sequence, results_dir: str | os.PathLike, *,
                    jobs: int | None = None, progress: bool = True, prepare: bool = True,
                    ray: str | None = None) -> list[RunRecord]:
    """Fly every experiment into the store ``results_dir`` (see the module docstring) and
    return the records in list order. ``jobs``: local worker processes (default: the CPU
    count; a script calling this must guard its entry point with
    ``if __name__ == "__main__":``), or Ray when ``ray`` is "local", "auto" or a cluster
    address. The missing plans are made first on the same executors (``prepare`` is kept
    for callers of the earlier interface: the store always makes them)."""
    del prepare
    check_jobs(jobs)
    experiments = list(experiments)
    missing = missing_learning_cases(e.settings.learning for e in experiments)
    runnable = [e for e in experiments if e.settings.learning not in missing]
    run = run_store([e.settings for e in runnable], results_dir,
                    names=[e.name for e in runnable], record=[_record_mode(e) for e in runnable],
                    jobs=jobs, ray=ray, progress=progress, log=print if progress else _quiet)
    by_name = {runnable[i].name: record_from_row(results_dir, runnable[i], row,
                                                 resumed=i in run.resumed)
               for i, row in run.rows.items()}
    records = []
    for e in experiments:
        if e.settings.learning in missing:
            records.append(skipped_record(e, missing[e.settings.learning]))
        else:
            records.append(by_name.get(e.name) or _interrupted_record(e))
    return records


def _quiet(*_args) -> None:
    return None


__all__ = ["check_jobs", "count_finished", "ensure_plan", "missing_learning_cases",
           "prepare_plans", "record_from_row", "run_experiments", "skipped_record"]
