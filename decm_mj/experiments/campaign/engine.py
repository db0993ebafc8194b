"""Running a campaign: validate, skip finished flights, plan once, fly, write the table.

:func:`run_campaign` is the Python face of ``decm-mj sweep``: it takes a SPEC (a TOML path
or the same dict, :mod:`~decm_mj.experiments.campaign.spec`) and returns the results table
(a ``pyarrow.Table``, :mod:`~decm_mj.experiments.campaign.table`). Steps:

1. expand and validate the SPEC (every problem before any flight: :class:`SpecError`);
2. address every flight (:func:`~decm_mj.experiments.campaign.flights.flight_hash`) and
   skip those already finished in ``DIR/runs/`` (a rerun resumes an interrupted campaign),
   unless ``record`` asks for a recording the finished flight does not have;
3. make the plans the remaining flights need, once, in the driver
   (:func:`decm_mj.experiments.pool.prepare_plans`);
4. fly them on the local pool or on Ray (:mod:`~decm_mj.experiments.campaign.executors`),
   writing each flight as it finishes, with one progress bar (ETA and counts per verdict);
5. record the five worst flights when they have no recording yet (unless ``record`` is
   "none"), so the report can link them;
6. write ``results.parquet``, ``results.csv`` and the report ``README.md`` (also after
   Ctrl-C, for the flights that finished; then :class:`CampaignInterrupted` is raised).
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

from decm_mj.experiments.campaign.flights import (
    RECORD_MODES,
    code_version,
    driver_plan_files,
    flight_hash,
    load_finished,
    store_result,
    wants_recording,
)
from decm_mj.experiments.campaign.spec import DEFAULT_MAX_RUNS, Campaign, SpecError, expand
from decm_mj.experiments.campaign.table import build_table, write_table
from decm_mj.experiments.pool import check_jobs, prepare_plans
from decm_mj.fileio import json_default


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C during a campaign; ``table`` holds the flights that finished."""

    def __init__(self, table) -> None:
        super().__init__("campaign interrupted")
        self.table = table


def _counts_text(counts: Counter) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def check_executor(jobs: int | None, ray: str | None, record: str) -> int:
    if record not in RECORD_MODES:
        raise SpecError(f"--record must be one of {', '.join(RECORD_MODES)}, got {record!r}")
    if ray is not None and (not isinstance(ray, str) or not ray.strip()):
        raise SpecError(f"--ray must be local, auto or HOST:PORT, got {ray!r}")
    return check_jobs(jobs)


def run_campaign(spec: str | os.PathLike | Mapping, out_dir: str | os.PathLike, *,
                 jobs: int | None = None, ray: str | None = None, record: str = "failed",
                 max_runs: int = DEFAULT_MAX_RUNS, progress: bool = True,
                 report: bool = True, log=print):
    """Run a campaign into ``out_dir`` and return its results table (pyarrow.Table, one row
    per flight in campaign order). ``jobs``: local worker processes (default: the CPU
    count; with ``ray="local"`` the CPUs given to the local Ray instance); ``ray``: None
    (local pool), "local", "auto" or a cluster address; ``record``: which flights keep
    rollout.npz and recording.rrd (none, failed: every flight whose status is not "ok",
    all). Raises SpecError for bad input, RayUnavailable when Ray cannot be used and
    CampaignInterrupted on Ctrl-C (after writing the finished flights' table)."""
    workers = check_executor(jobs, ray, record)
    campaign = spec if isinstance(spec, Campaign) else expand(spec, max_runs=max_runs)
    if len(campaign) > max_runs:
        raise SpecError(f"campaign has {len(campaign)} flights, more than --max-runs {max_runs}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    addresses = [flight_hash(s) for s in campaign.flights]
    rows: dict[int, dict] = {}
    for i, address in enumerate(addresses):
        row = load_finished(out, address)
        # a finished flight whose recording this --record asks for but that has none (it
        # ran under a narrower --record) flies again, to record it
        if row is not None and (row.get("recording") or not wants_recording(
                record, row.get("status"), row.get("error"))):
            rows[i] = {**row, "index": i}
    todo = [i for i in range(len(campaign)) if i not in rows]
    executor = f"Ray ({ray})" if ray else f"{workers} local worker(s)"
    log(f"campaign {campaign.name}: {len(campaign)} flights, {len(rows)} finished earlier, "
        f"{len(todo)} to fly on {executor} -> {out.resolve()}")
    _write_meta(out, campaign, ray=ray, jobs=workers, record=record)
    interrupted = False
    if todo:
        try:
            _fly(campaign, todo, addresses, rows, out, workers=workers, jobs=jobs, ray=ray,
                 record=record, progress=progress, log=log)
        except KeyboardInterrupt:
            interrupted = True
    if report and record != "none" and not interrupted:
        # the report links the worst flights' recordings: record those that have none (a
        # few flights, on local workers; deterministic, so their rows do not change)
        from decm_mj.experiments.campaign.report import WORST_FLIGHTS, worst_flights

        worst = [r["index"] for r in worst_flights(list(rows.values()), WORST_FLIGHTS)
                 if r.get("flown") and not r.get("recording")]
        if worst:
            log(f"recording the {len(worst)} worst flights for the report")
            try:
                _fly(campaign, worst, addresses, rows, out, workers=min(workers, len(worst)),
                     jobs=jobs, ray=None, record="all", progress=False, log=log)
            except KeyboardInterrupt:
                interrupted = True
    table = build_table([rows[i] for i in sorted(rows)])
    write_table(table, out)
    if report:
        from decm_mj.experiments.campaign.report import write_report

        write_report(out, table, campaign.axes, title=campaign.name,
                     description=campaign.description)
    wall = time.perf_counter() - tic
    _write_meta(out, campaign, ray=ray, jobs=workers, record=record, wall_time_s=wall,
                finished=len(rows), interrupted=interrupted,
                invocation={"started": time.strftime("%Y-%m-%dT%H:%M:%S",
                                                     time.gmtime(time.time() - wall)),
                            "to_fly": len(todo), "finished": len(rows), "wall_time_s": wall,
                            "executor": executor, "interrupted": interrupted})
    if interrupted:
        raise CampaignInterrupted(table)
    return table


def _fly(campaign: Campaign, todo: list[int], addresses: list[str], rows: dict, out: Path, *,
         workers: int, jobs: int | None, ray: str | None, record: str, progress: bool,
         log) -> None:
    """Plan and fly the flights ``todo`` (indices), storing each row into ``rows`` as it
    finishes. Ray is joined first, so an unreachable cluster fails before any planning."""
    from decm_mj.experiments.campaign import executors

    started_ray = executors.connect_ray(ray, jobs) if ray is not None else False
    bar = None
    try:
        flights = [campaign.flights[i] for i in todo]
        plans = prepare_plans(flights, jobs=workers, progress=False)  # one bar: the flights'
        made = [p for p in plans if p["status"] == "ok" and not p["hit"]]
        if made:
            log(f"planned {len(made)} trajectories in "
                f"{sum(p['wall_time_s'] for p in made):.1f} s (cached for the next campaigns)")
        for p in plans:
            if p["status"] != "ok":
                log(f"plan {p['task']}/{p['learning']}/{p['margin']} failed: {p['reason']}")
        redo = set(todo)
        counts = Counter(r["status"] for i, r in rows.items() if i not in redo)
        bar = _bar(len(todo), progress)
        bar.set_postfix_str(_counts_text(counts))

        def on_result(i: int, result: dict) -> None:
            rows[i] = store_result(out, i, addresses[i], campaign.flights[i], result)
            counts[rows[i]["status"]] += 1
            bar.set_postfix_str(_counts_text(counts), refresh=False)
            bar.update(1)

        jobs_ = [(i, (campaign.flights[i].to_dict(), record)) for i in todo]
        if ray is None:
            executors.run_local(jobs_, min(workers, len(jobs_)), on_result)
        else:
            executors.run_ray(jobs_, ray, on_result, num_cpus=jobs,
                              plan_files=driver_plan_files(flights))
    finally:
        if bar is not None:
            bar.close()
        if started_ray:
            executors.shutdown_ray()


def _bar(total: int, enabled: bool):
    from decm_mj.simulation.progress import NullProgress, progress_bar

    bar = progress_bar(total, desc="flights", unit="flight", enabled=enabled,
                       dynamic_ncols=True)
    return NullProgress() if bar is None else bar


def _write_meta(out: Path, campaign: Campaign, invocation: dict | None = None,
                **fields) -> None:
    """Write DIR/campaign.json: the campaign, this run's fields, and ``history``: one entry
    per invocation (start time UTC, flights to fly, flights finished after it, wall time,
    executor)."""
    history = []
    try:
        history = json.loads((out / "campaign.json").read_text()).get("history", [])
    except (OSError, ValueError):
        pass
    if invocation is not None:
        history = [*history, invocation]
    meta = {"name": campaign.name, "description": campaign.description,
            "flights": len(campaign), "axes": list(campaign.axes), "spec": campaign.spec,
            "code_version": code_version(), **fields, "history": history}
    tmp = out / ".campaign.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2, default=json_default))
    os.replace(tmp, out / "campaign.json")


__all__ = ["CampaignInterrupted", "check_executor", "run_campaign"]
