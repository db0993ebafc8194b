"""``decm-mj paper --out results/ [--quick]``: the paper's experiments from one command.

:func:`paper_command` builds the experiment list (:mod:`decm_mj.experiments.paper.config`), flies
it through the one store of flights (:mod:`decm_mj.experiments.paper.flights`, on the
store's driver :mod:`decm_mj.experiments.store.driver`: ``runs/<address>/``,
``results.parquet``, ``names.json`` and ``by-name/<experiment name>``), checks the claims
(:mod:`decm_mj.experiments.paper.study`) and writes figures, tables and ``README.md``
(:mod:`decm_mj.experiments.paper.report`); :func:`rebuild_report` redoes the last three for an
existing results directory.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from decm_mj.ccm.metric import load_metric
from decm_mj.experiments.campaign.sweep import check_jobs
from decm_mj.experiments.outputs import check_output_dir
from decm_mj.experiments.paper.config import (
    FULL,
    QUICK,
    SuiteConfig,
    build_experiments,
    expectation_problems,
)
from decm_mj.experiments.paper.flights import run_experiments
from decm_mj.experiments.paper.records import STATUSES, derived_metrics, load_index, save_index
from decm_mj.experiments.paper.report import write_report
from decm_mj.experiments.paper.studies import STUDIES
from decm_mj.experiments.paper.study import StudyRegistry, check_claims
from decm_mj.experiments.store.batches import BatchOptions
from decm_mj.experiments.store.executors import executor_for
from decm_mj.simulation.interrupt import interrupt_requested
from decm_mj.simulation.rollout import Rollout


def paper_command(out_dir: str | os.PathLike = "results", quick: bool = False,
                  jobs: int | None = None, *, config: SuiteConfig | None = None,
                  progress: bool = True, ray: str | None = None,
                  studies: StudyRegistry = STUDIES,
                  flight_timeout_s: float | None = None, batch_size: int = 1,
                  batch_threads: int = 1) -> int:
    """``decm-mj paper``: run the suite, write figures, tables, claims and README.md.

    Returns 0, or 1 if a run raised without writing a summary (status "error") or a claim's
    computation failed (a claim that is "not reproduced" is a finding, not a failure), or
    130 after Ctrl-C (the finished flights are kept; a rerun resumes: a flight whose
    ``out/runs/<address>/row.json`` exists is not flown again, and the address includes the
    flight code's hash, so after a code change every flight flies again).
    The flights run through the store's driver: ``jobs`` spawned local workers (a script
    calling this must guard its entry point with ``if __name__ == "__main__":``), or Ray
    when ``ray`` is "local", "auto" or a cluster address. ``studies``: the registry of the
    suite's studies (``config`` names its studies' parameters). ``flight_timeout_s``: the
    local pool's wall-clock limit per flight (default: derived from each flight's duration).
    ``batch_size``, ``batch_threads``: the executor's batches of the flights that can share
    one (:class:`~decm_mj.experiments.store.batches.BatchOptions`; default: none).
    """
    tic = time.perf_counter()
    jobs = check_jobs(jobs)
    cfg = config or (QUICK if quick else FULL)
    out = check_output_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    experiments = build_experiments(cfg, studies=studies)
    executor = executor_for(jobs, ray, num_cpus=jobs, flight_timeout_s=flight_timeout_s,
                            batch=BatchOptions(batch_size, batch_threads))
    print(f"decm-mj paper ({cfg.name}): {len(experiments)} runs on {executor.label} -> "
          f"{out.resolve()}", flush=True)
    records, run = run_experiments(experiments, out, executor, progress=progress)
    meta = {"suite": cfg.name, "jobs": jobs, "ray": ray, "cpu_count": os.cpu_count(),
            "runs_wall_time_s": time.perf_counter() - tic,
            "plans_wall_time_s": sum(p["wall_time_s"] for p in run.plans), "plans": run.plans,
            "config": asdict(cfg)}
    if interrupt_requested():
        return _interrupted(out, records, {"suite": cfg.name, "jobs": jobs,
                                           "interrupted": True, "config": asdict(cfg)})
    claims = check_claims(records, studies.claims())
    meta["started"] = time.strftime("%Y-%m-%d %H:%M:%S",
                                    time.localtime(time.time() - meta["runs_wall_time_s"]))
    save_index(records, out / "index.json", meta)
    meta["total_wall_time_s"] = write_report(out, records, claims, meta,
                                             rate=load_metric().rate, started_at=tic,
                                             studies=studies)
    save_index(records, out / "index.json", meta)
    _print_outcomes(out, records, claims, len(run.resumed), meta["total_wall_time_s"])
    # the quick suite states the statuses and outcomes it must give: a difference fails
    unexpected = (expectation_problems(records, claims, studies) if cfg.name == QUICK.name
                  else [])
    for problem in unexpected:
        print(f"unexpected in the quick suite: {problem}", file=sys.stderr)
    failed = [c for c in claims if c.outcome == "error"] or [r for r in records
                                                            if r.status == "error"]
    return 1 if (failed or unexpected) else 0


def _interrupted(out: Path, records, meta: dict) -> int:
    save_index(records, out / "index.json", meta)
    finished = sum(r.status not in ("interrupted", "skipped") for r in records)
    print(f"decm-mj paper: interrupted; {finished} of {len(records)} flights finished "
          f"and kept in {out / 'runs'}; rerun the same command to resume", file=sys.stderr)
    return 130


def _print_outcomes(out: Path, records, claims, resumed: int, total_wall: float) -> None:
    """The console's lines: the records' statuses, each claim's outcome, the errors."""
    counts = {s: sum(r.status == s for r in records) for s in STATUSES}
    print(f"runs: {counts['ok']} ok, {counts['failed']} failed, {counts['skipped']} skipped, "
          f"{counts['error']} error; {resumed} already flown (resumed)")
    for c in claims:
        print(f"  [{c.outcome_text:>16s}] {c.claim_id}: {c.text}")
    print(f"total wall time {total_wall:.1f} s ({total_wall / 60:.1f} min); "
          f"see {out / 'README.md'}")
    for r in records:
        if r.status == "error":
            print(f"error in run {r.name}: {r.reason}")
    for c in claims:
        if c.outcome == "error":
            print(f"error computing claim {c.claim_id}: {c.numbers}")


def rebuild_report(results_dir: str | os.PathLike, studies: StudyRegistry = STUDIES) -> list:
    """Recompute derived metrics, claims, figures, tables and README.md of an existing
    results directory from its index.json and rollouts (no flight is re-run). Returns the
    claim results."""
    root = Path(results_dir)
    meta, records = load_index(root / "index.json")
    fresh = []
    for r in records:
        path = root / r.directory / "rollout.npz"
        if r.status in ("ok", "failed") and path.exists():
            r = replace(r, derived=derived_metrics(Rollout.load(path), r.summary))
        fresh.append(r)
    claims = check_claims(fresh, studies.claims())
    save_index(fresh, root / "index.json", meta)
    write_report(root, fresh, claims, meta, rate=load_metric().rate, started_at=None,
                 total_wall_s=meta.get("total_wall_time_s"), studies=studies)
    return claims


__all__ = ["paper_command", "rebuild_report"]
