"""``decm-mj demo`` (``make demo``): tasks 1-3 with DE-CCM, a recording per task.

The demo's folder (``--out``, default ``recordings``) is a store of flights like a
campaign's (:mod:`decm_mj.experiments.store`, flown by its driver): each flight in
``runs/<address[:16]>/`` (summary.json, rollout.npz, recording.rrd, row.json written last),
``results.parquet`` / ``results.csv``, ``names.json`` ({"task1": "runs/<address[:16]>",
...}) and ``by-name/<task>`` links; ``<task>.rrd`` is a second name (hard link, or a copy
across file systems) of that flight's recording, listed in ``manifest.json``. A rerun
resumes by the store's rule: a flight whose ``row.json`` exists is not flown again; the
address includes the flight code's hash, so after a code change the demo flies again.
The flights run in this process, one after another, with their progress bars.
"""

from __future__ import annotations

import os
from pathlib import Path

from decm_mj.commands.run import EXIT_INTERRUPTED, print_summary
from decm_mj.experiments.outputs import check_output_dir, write_manifest
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store.batches import BatchOptions
from decm_mj.experiments.store.driver import fly_store
from decm_mj.experiments.store.executors import InlineExecutor
from decm_mj.experiments.store.folders import stored_summary
from decm_mj.experiments.store.names import LINKS_DIR, second_name
from decm_mj.params import NAVIGATION_TASKS


def _readable(out: Path, task: str, row: dict) -> Path:
    """The flight's folder by its readable name (``by-name/<task>``) once that link points
    at it, else its addressed folder."""
    link = out / LINKS_DIR / task
    folder = out / row["directory"]
    return link if link.is_dir() and link.resolve() == folder.resolve() else folder


def demo_command(out: str | os.PathLike = "recordings", learning: str = "none",
                 progress: bool = True, metric: str = "own", batch_size: int = 1,
                 batch_threads: int = 1) -> int:
    """``make demo``: tasks 1-3 with DE-CCM, recordings in ``out/<task>.rrd``; ``learning`` and
    ``metric`` a name or a file path as for ``decm-mj run``; ``batch_size``,
    ``batch_threads``: fly the three in batches in this process
    (:class:`~decm_mj.experiments.store.batches.BatchOptions`; default: one after another).
    Returns 0, 1 if a flight did not end ok, 130 if interrupted."""
    batches = BatchOptions(batch_size, batch_threads)
    out = check_output_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = [spec.name for spec in NAVIGATION_TASKS]
    flights = [resolve(RunSettings(task=t, controller="de-ccm", learning=learning,
                                   metric=metric, progress=progress)) for t in tasks]

    def started(run) -> None:
        for i in sorted(run.resumed):
            row = run.rows[i]
            print(f"{tasks[i]}: already flown in {_readable(out, tasks[i], row)} (status "
                  f"{row['status']}); a change of its settings or of the flight code flies "
                  "it again")

    def on_row(i: int, row: dict) -> None:
        summary = stored_summary(out, row)
        if summary is None:
            print(f"{tasks[i]}: could not be flown: {str(row.get('error')).splitlines()[0]}")
        else:
            print_summary(summary, _readable(out, tasks[i], row))

    run = fly_store(flights, out, InlineExecutor(batches), names=tasks, record="all",
                    progress=progress, on_row=on_row, on_start=started)
    status = 0
    for i, task in enumerate(tasks):
        row = run.rows.get(i)
        recording = None if row is None else out / row["directory"] / "recording.rrd"
        if recording is not None and recording.is_file():
            second_name(recording, out / f"{task}.rrd")
        summary = None if row is None else stored_summary(out, row)
        if row is not None and (summary or {}).get("status") != "ok":
            status = 1
    files = [f"{t}.rrd" for t in tasks if (out / f"{t}.rrd").is_file()]
    write_manifest(out, files, "decm-mj demo",
                   folders=sorted({str(r["directory"]) for r in run.rows.values()}))
    if run.interrupted:
        print(f"decm-mj demo: interrupted; finished flights are kept in {out}/runs, rerun "
              "the same command to resume")
        return EXIT_INTERRUPTED
    print(f"\nRecordings written to {out.resolve()}/task{{1,2,3}}.rrd "
          f"(summaries and rollouts in {out}/runs/, by task in {out}/by-name/)")
    print(f"Open one with:  .venv/bin/rerun {out}/task1.rrd")
    print("No display (a server, ssh)? See docs/viewing-recordings.md: the web viewer "
          "(rerun --web-viewer) and `rerun rrd stats` / `rerun rrd print`.")
    return status
