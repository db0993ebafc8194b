"""``decm-mj demo`` (``make demo``): tasks 1-3 with DE-CCM, a recording per task.

The demo owns its folder (``--out``, default ``recordings``): each flight lands in
``runs/<task>/`` (summary.json, rollout.npz, recording.rrd, manifest.json) and
``<task>.rrd`` is a second name (hard link, or a copy across file systems) of that flight's
recording. A rerun resumes: a task whose flight finished is not flown again (delete its
``runs/<task>`` to fly it again); an interrupted one is flown again and replaced.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from decm_mj.commands.run import EXIT_INTERRUPTED, print_summary
from decm_mj.experiments.flight import RunSettings, run_and_write
from decm_mj.experiments.outputs import check_output_dir, finished_flight, write_manifest
from decm_mj.params import NAVIGATION_TASKS
from decm_mj.simulation.interrupt import interrupt_requested


def _link(source: Path, target: Path) -> None:
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(source, tmp)
    except OSError:
        shutil.copyfile(source, tmp)
    os.replace(tmp, target)


def demo_command(out: str | os.PathLike = "recordings", learning: str = "none",
                 progress: bool = True) -> int:
    """``make demo``: tasks 1-3 with DE-CCM, recordings in ``out/<task>.rrd``. Returns 0,
    1 if a flight did not end ok, 130 if interrupted."""
    out = check_output_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    status = 0
    for spec in NAVIGATION_TASKS:
        if interrupt_requested():
            break
        run_dir = out / "runs" / spec.name
        target = out / f"{spec.name}.rrd"
        summary = finished_flight(run_dir)
        if summary is not None and summary.get("learning") == learning:
            print(f"{spec.name}: already flown in {run_dir} (status {summary['status']}); "
                  f"delete that folder to fly it again")
        else:
            settings = RunSettings(task=spec.name, controller="de-ccm", learning=learning,
                                   progress=progress)
            summary = run_and_write(settings, run_dir, overwrite=True,
                                    written_by="decm-mj demo")
            if summary.get("status") == "interrupted":
                break
            print_summary(summary, run_dir)
        if (run_dir / "recording.rrd").is_file():
            _link(run_dir / "recording.rrd", target)
        status = max(status, 0 if summary.get("status") == "ok" else 1)
    files = [f"{s.name}.rrd" for s in NAVIGATION_TASKS if (out / f"{s.name}.rrd").is_file()]
    write_manifest(out, files, "decm-mj demo",
                   folders=[f"runs/{s.name}" for s in NAVIGATION_TASKS
                            if (out / "runs" / s.name).is_dir()])
    if interrupt_requested():
        print(f"decm-mj demo: interrupted; finished flights are kept in {out}/runs, rerun "
              "the same command to resume")
        return EXIT_INTERRUPTED
    print(f"\nRecordings written to {out.resolve()}/task{{1,2,3}}.rrd "
          f"(summaries and rollouts in {out}/runs/)")
    print(f"Open one with:  .venv/bin/rerun {out}/task1.rrd")
    print("No display (a server, ssh)? See docs/viewing-recordings.md: the web viewer "
          "(rerun --web-viewer) and `rerun rrd stats` / `rerun rrd print`.")
    return status
