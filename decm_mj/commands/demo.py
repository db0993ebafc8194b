"""``decm-mj demo`` (``make demo``): tasks 1-3 with DE-CCM, a recording per task."""

from __future__ import annotations

import json
import os
from pathlib import Path

from decm_mj.commands.run import print_summary
from decm_mj.experiments.flight import RunSettings, run_and_write
from decm_mj.fileio import json_default
from decm_mj.params import NAVIGATION_TASKS


def demo_command(out: str | os.PathLike = "recordings", learning: str = "none") -> int:
    """``make demo``: tasks 1-3 with DE-CCM, recordings in ``out/<task>.rrd``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    status = 0
    for spec in NAVIGATION_TASKS:
        run_dir = out / "runs" / spec.name
        settings = RunSettings(task=spec.name, controller="de-ccm", learning=learning,
                               progress=True)
        summary = run_and_write(settings, run_dir)
        target = out / f"{spec.name}.rrd"
        os.replace(run_dir / "recording.rrd", target)
        summary["recording"] = str(target)
        (run_dir / "summary.json").write_text(
            json.dumps(summary, indent=2, default=json_default))
        print_summary(summary, run_dir)
        status = max(status, 0 if summary.get("status") == "ok" else 1)
    print(f"\nRecordings written to {out.resolve()}/task{{1,2,3}}.rrd")
    print(f"Open one with:  rerun {out}/task1.rrd   (the viewer ships with rerun-sdk; "
          f"summaries and rollouts are in {out}/runs/)")
    return status
