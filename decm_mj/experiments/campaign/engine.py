"""Running a campaign: validate, skip finished flights, plan once, fly, write the table.

:func:`run_campaign` is the Python face of ``decm-mj sweep``: it takes a SPEC (a TOML path
or the same dict, :mod:`~decm_mj.experiments.campaign.spec`) and returns the results table
(a ``pyarrow.Table``, :mod:`~decm_mj.experiments.campaign.table`). Steps:

1. expand and validate the SPEC (every problem before any flight: :class:`SpecError`),
   check ``out_dir`` and the campaign's estimated memory and compute against ``limits``
   (:func:`~decm_mj.experiments.budget.check_campaign`: nothing allocated, nothing planned);
2. address every flight (:func:`~decm_mj.experiments.campaign.flights.flight_hash`) and
   skip those already finished in ``DIR/runs/`` (the store's one resume rule,
   :mod:`~decm_mj.experiments.campaign.store`), unless ``record`` asks for a recording the
   finished flight does not have;
3. make the plans the remaining flights need, once, on the same executors
   (:func:`~decm_mj.experiments.campaign.plans.prepare_plans`);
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
from collections.abc import Mapping
from pathlib import Path

from decm_mj.experiments.budget import ResourceLimits, check_campaign
from decm_mj.experiments.campaign.flights import RECORD_MODES, code_version, flight_hash
from decm_mj.experiments.campaign.plans import check_jobs
from decm_mj.experiments.campaign.spec import DEFAULT_MAX_RUNS, Campaign, SpecError, expand
from decm_mj.experiments.campaign.store import finished_rows, fly_into, write_results
from decm_mj.fileio import json_default


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C during a campaign; ``table`` holds the flights that finished."""

    def __init__(self, table) -> None:
        super().__init__("campaign interrupted")
        self.table = table


def check_executor(jobs: int | None, ray: str | None, record: str) -> int:
    if record not in RECORD_MODES:
        raise SpecError(f"--record must be one of {', '.join(RECORD_MODES)}, got {record!r}")
    if ray is not None and (not isinstance(ray, str) or not ray.strip()):
        raise SpecError(f"--ray must be local, auto or HOST:PORT, got {ray!r}")
    return check_jobs(jobs)


def check_out_dir(out_dir: str | os.PathLike) -> Path:
    """The campaign directory, created if missing; SpecError (one line) for a file, or a
    directory that cannot be created or written."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SpecError(f"--out {out} is a file, not a campaign directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SpecError(f"--out {out} cannot be created: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise SpecError(f"--out {out} is not writable")
    return out


def check_distinct(campaign: Campaign, addresses: list[str]) -> None:
    """SpecError naming the first two flights with the same address (the same settings:
    one flight would be flown twice into two rows)."""
    first: dict[str, int] = {}
    for i, address in enumerate(addresses):
        j = first.setdefault(address, i)
        if j != i:
            shown = ", ".join(f"{k}={getattr(campaign.flights[i], k)!r}"
                              for k in campaign.axes) or "the same settings"
            raise SpecError(f"flights {j} and {i} are the same flight ({shown}; address "
                            f"{address[:16]}): remove the duplicate value")


def run_campaign(spec: str | os.PathLike | Mapping, out_dir: str | os.PathLike, *,
                 jobs: int | None = None, ray: str | None = None, record: str = "failed",
                 max_runs: int = DEFAULT_MAX_RUNS, progress: bool = True,
                 report: bool = True, log=print, limits: ResourceLimits | None = None):
    """Run a campaign into ``out_dir`` and return its results table (pyarrow.Table, one row
    per flight in campaign order). ``jobs``: local worker processes (default: the CPU
    count; with ``ray="local"`` the CPUs given to the local Ray instance); ``ray``: None
    (local pool), "local", "auto" or a cluster address; ``record``: which flights keep
    rollout.npz and recording.rrd (none, failed: every flight whose status is not "ok",
    all); ``limits``: the estimated memory and compute refused (default
    :class:`~decm_mj.experiments.budget.ResourceLimits`). Raises SpecError for bad input,
    ResourceLimitError for a campaign above ``limits``, RayUnavailable when Ray cannot be
    used and CampaignInterrupted on Ctrl-C (after writing the finished flights' table)."""
    workers = check_executor(jobs, ray, record)
    campaign = spec if isinstance(spec, Campaign) else expand(spec, max_runs=max_runs)
    if len(campaign) > max_runs:
        raise SpecError(f"campaign has {len(campaign)} flights, more than --max-runs {max_runs}")
    check_campaign(campaign.flights, limits or ResourceLimits(), concurrent=workers)
    tic = time.perf_counter()
    addresses = [flight_hash(s) for s in campaign.flights]
    check_distinct(campaign, addresses)
    out = check_out_dir(out_dir)
    # a finished flight whose recording this --record asks for but that has none (it ran
    # under a narrower --record) flies again, to record it
    rows = finished_rows(out, addresses, [record] * len(campaign))
    todo = [i for i in range(len(campaign)) if i not in rows]
    executor = f"Ray ({ray})" if ray else f"{workers} local worker(s)"
    log(f"campaign {campaign.name}: {len(campaign)} flights, {len(rows)} finished earlier, "
        f"{len(todo)} to fly on {executor} -> {out.resolve()}")
    _write_meta(out, campaign, ray=ray, jobs=workers, record=record)
    interrupted = False
    if todo:
        try:
            fly_into(out, campaign.flights, addresses, todo, rows,
                     records=[record] * len(campaign), workers=workers, jobs=jobs, ray=ray,
                     progress=progress, log=log)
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
                fly_into(out, campaign.flights, addresses, worst, rows,
                         records=["all"] * len(campaign), workers=min(workers, len(worst)),
                         progress=False, log=log)
            except KeyboardInterrupt:
                interrupted = True
    table = write_results(out, rows, [None] * len(campaign), log=log)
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


__all__ = ["CampaignInterrupted", "check_distinct", "check_executor", "check_out_dir",
           "run_campaign"]
