"""Summary tables of the reliability campaign (docs/reliability.md) from the campaigns'
results tables: ``python campaigns/summarize.py [--root results/campaigns]`` prints Markdown.

Groups: the randomized DE-CCM set per task and overall; each fault campaign per value of its
fault axis, beside the nominal DE-CCM flights on the same starts (the seeds the fault
campaign flew, taken from the randomized set); the baselines per controller beside DE-CCM on
the same starts. A campaign that has not run (no results.parquet) is reported as such.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from decm_mj.experiments.campaign.readme import stats_table
from decm_mj.experiments.store.table import read_table

FAULTS = (("faults-delay", "delay_ms", "input delay (ms), no filter"),
          ("faults-delay-kf30", "delay_ms", "input delay (ms), filter k_f = 30 rad/s"),
          ("faults-noise", "measurement_noise", "measurement noise std"),
          ("faults-mismatch", None, "plant mismatch"),
          ("faults-eeb", "eeb", "EEB (N)"),
          ("faults-disturbance", "disturbance_scale", "disturbance scale"),
          ("faults-motor-lag", "motor_tau", "motor lag (s), filter k_f = 30 rad/s"),
          ("faults-gust", "disturbance_options", "gust body force (N), no paper field"),
          ("faults-push", "disturbance_options", "0.2 s push at t = 3 s, no paper field"))


def _rows(root: Path, name: str) -> list[dict] | None:
    """The campaign's rows: its results table, or (while it runs) its finished flights'
    row.json files; None when it has not started."""
    path = root / name
    if (path / "results.parquet").exists():
        return read_table(path).to_pylist()
    rows = [json.loads(p.read_text()) for p in sorted(path.glob("runs/*/row.json"))]
    return sorted(rows, key=lambda r: r["index"]) or None


def _mismatch_label(r: dict) -> str:
    parts = [f"{k} x{r.get(f'mismatch.{k}')}" for k in ("mass", "inertia", "arm")
             if r.get(f"mismatch.{k}") not in (None, 1.0)]
    return ", ".join(parts) or "none"


def _options_label(r: dict, axis: str) -> str:
    """A plugin options axis as ``key = value`` pairs (the table flattens the options table
    into ``axis.key`` columns)."""
    value = r.get(axis)
    if isinstance(value, dict):
        items = value.items()
    else:
        items = ((k.split(".", 1)[1], v) for k, v in r.items()
                 if k.startswith(axis + ".") and v is not None)
    return ", ".join(f"{k} = {v}" for k, v in sorted(items)) or "defaults"


def _nominal(deccm: list[dict] | None, rows: list[dict]) -> list[dict]:
    if not deccm:
        return []
    starts = {(r["task"], r["seed"]) for r in rows}
    return [r for r in deccm if (r["task"], r["seed"]) in starts]


def _eeb_violations(groups: dict) -> list[str]:
    lines = ["", "| group | EEB violations per flight: median / max |", "|---|---|"]
    for name, rows in groups.items():
        v = [r["eeb_violations"] for r in rows if isinstance(r.get("eeb_violations"), int)]
        if v:
            lines.append(f"| {name} | {statistics.median(v):g} / {max(v)} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="results/campaigns")
    root = Path(parser.parse_args().root)
    deccm = _rows(root, "reliability-deccm")
    print("## Randomized DE-CCM flights (reliability-deccm)\n")
    if deccm is None:
        print("not run\n")
    else:
        groups = {"all": deccm}
        for task in sorted({r["task"] for r in deccm}):
            groups[task] = [r for r in deccm if r["task"] == task]
        print("\n".join(stats_table(groups)) + "\n")
    for name, axis, title in FAULTS:
        rows = _rows(root, name)
        print(f"## {title} ({name})\n")
        if rows is None:
            print("not run\n")
            continue
        label = (_mismatch_label if axis is None
                 else (lambda r, a=axis: _options_label(r, a)) if axis.endswith("_options")
                 else (lambda r, a=axis: f"{a} = {r.get(a)}"))
        groups = {"nominal (same starts)": _nominal(deccm, rows)}
        for value in dict.fromkeys(label(r) for r in rows):
            groups[value] = [r for r in rows if label(r) == value]
        groups = {k: v for k, v in groups.items() if v}
        lines = stats_table(groups)
        if name == "faults-eeb":
            lines += _eeb_violations(groups)
        print("\n".join(lines) + "\n")
    rows = _rows(root, "reliability-baselines")
    print("## Baselines on the randomized set (reliability-baselines)\n")
    if rows is None:
        print("not run\n")
    else:
        groups = {"de-ccm (same starts)": _nominal(deccm, rows)}
        for controller in dict.fromkeys(r["controller"] for r in rows):
            groups[controller] = [r for r in rows if r["controller"] == controller]
        print("\n".join(stats_table({k: v for k, v in groups.items() if v})) + "\n")
    rows = _rows(root, "reliability-cancel")
    print("## The cancel law on the randomized set (reliability-cancel)\n")
    if rows is None:
        print("not run\n")
    else:
        groups = {"de-ccm, min-norm (same starts)": _nominal(deccm, rows), "de-ccm, cancel": rows}
        print("\n".join(stats_table({k: v for k, v in groups.items() if v})) + "\n")


if __name__ == "__main__":
    main()
