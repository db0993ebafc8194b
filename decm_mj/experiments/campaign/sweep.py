"""Running a campaign (``decm-mj sweep``): a SPEC flown by the one driver.

:func:`run_campaign` is the Python face of ``decm-mj sweep``: it takes a SPEC (a TOML path
or the same dict, :mod:`~decm_mj.experiments.campaign.spec`) and returns the results table
(a ``pyarrow.Table``, :mod:`~decm_mj.experiments.store.table`). Steps:

1. expand and validate the SPEC (every flight resolved; every problem before any flight:
   :class:`SpecError`), check ``out_dir`` and the campaign's estimated memory and compute
   against ``limits`` (:func:`~decm_mj.experiments.budget.check_campaign`: nothing
   allocated, nothing planned) and that no two flights are the same;
2. fly it through the store's driver (:func:`~decm_mj.experiments.store.driver.fly_store`:
   resume, plans, flights longest first on the local pool or Ray, the results table);
3. record the five worst flights when they have no recording yet (unless ``record`` is
   "none"), so the report can link them;
4. write the report ``README.md`` (:mod:`~decm_mj.experiments.campaign.readme`) and
   ``campaign.json`` (also after Ctrl-C, for the flights that finished; then
   :class:`CampaignInterrupted` is raised).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path

from decm_mj.experiments.budget import ResourceLimits, check_campaign
from decm_mj.experiments.campaign.spec import (
    DEFAULT_MAX_RUNS,
    VARIANT_AXIS,
    Campaign,
    SpecError,
    expand,
)
from decm_mj.experiments.store.address import code_version
from decm_mj.experiments.store.batches import NO_BATCHES, BatchOptions
from decm_mj.experiments.store.driver import fly_store
from decm_mj.experiments.store.executors import PoolExecutor, executor_for
from decm_mj.experiments.store.lock import StoreLock
from decm_mj.experiments.store.record_modes import RECORD_MODES
from decm_mj.fileio import atomic_write, json_default


def check_jobs(jobs: int | None) -> int:
    """The number of local workers: ``jobs``, or the CPU count when None (ValueError for
    anything but a positive integer)."""
    if jobs is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    return jobs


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
            shown = ", ".join(
                f"{k}={campaign.axis_value(j, k)!r}" + (
                    "" if campaign.axis_value(j, k) == campaign.axis_value(i, k)
                    else f" and {campaign.axis_value(i, k)!r}")  # e.g. two equal variants
                for k in campaign.axes) or "the same settings"
            raise SpecError(f"flights {j} and {i} are the same flight ({shown}; address "
                            f"{address[:16]}): remove the duplicate value")


def _spec_key(spec) -> str:
    return json.dumps(spec, sort_keys=True, default=json_default)


def stored_specs(out: Path) -> list[dict]:
    """The SPECs flown into the store ``out`` by earlier campaigns (``campaign.json``: its
    ``spec`` and the ``merged_specs`` before it); [] for a store without one."""
    path = out / "campaign.json"
    if not path.is_file():
        return []
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SpecError(f"{path} cannot be read ({exc}); move it aside to fly into this "
                        "store") from None
    return [*meta.get("merged_specs", []), *([meta["spec"]] if "spec" in meta else [])]


def check_same_spec(out: Path, campaign: Campaign, merge: bool) -> None:
    """SpecError when ``out`` holds the campaign of another SPEC and ``merge`` is False."""
    specs = stored_specs(out)
    if merge or not specs or any(_spec_key(s) == _spec_key(campaign.spec) for s in specs):
        return
    raise SpecError(f"store {out} holds the campaign of another SPEC (campaign.json); pass "
                    f"--merge to fly this one into the same store, or choose another --out")


def run_campaign(spec: str | os.PathLike | Mapping, out_dir: str | os.PathLike, *,
                 jobs: int | None = None, ray: str | None = None, record: str = "failed",
                 max_runs: int = DEFAULT_MAX_RUNS, progress: bool = True,
                 report: bool = True, log=print, limits: ResourceLimits | None = None,
                 inline: bool = False, batch_size: int = 1, batch_threads: int = 1,
                 merge: bool = False, lock_wait_s: float = 0.0,
                 flight_timeout_s: float | None = None):
    """Run a campaign into ``out_dir`` and return its results table (pyarrow.Table, one row
    per flight in campaign order). ``jobs``: local worker processes (default: the CPU
    count; with ``ray="local"`` the CPUs given to the local Ray instance); ``ray``: None
    (local pool), "local", "auto" or a cluster address; ``inline``: every flight in this
    process, one after another; ``batch_size``: at most this many flights that can share
    a batch fly together on the batched closed loop in one worker (1: none; the others fly
    alone in the same campaign), ``batch_threads``: MuJoCo batches at once in a worker
    (:mod:`~decm_mj.experiments.store.batches`; neither enters a flight's address or row);
    ``record``: which flights keep rollout.npz and
    recording.rrd (none, failed: every flight whose status is not "ok", all); ``limits``:
    the estimated memory and compute refused (default
    :class:`~decm_mj.experiments.budget.ResourceLimits`). Raises SpecError for bad input,
    ResourceLimitError for a campaign above ``limits``, RayUnavailable when Ray cannot be
    used and CampaignInterrupted on Ctrl-C (after writing the finished flights' table).

    The store is locked while the campaign writes it (:mod:`~decm_mj.experiments.store.
    lock`; ``lock_wait_s``: seconds to wait for another holder, StoreLocked after them), and
    a store that holds another SPEC's campaign is refused unless ``merge``
    (:func:`check_same_spec`). ``flight_timeout_s``: the local pool's wall-clock limit per
    flight (default :func:`~decm_mj.experiments.store.isolated.flight_time_limit`)."""
    from decm_mj.experiments.store.address import flight_address
    from decm_mj.plugins import PluginError

    workers = check_executor(jobs, ray, record)
    try:
        batch = BatchOptions(batch_size, batch_threads)
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    campaign = spec if isinstance(spec, Campaign) else expand(spec, max_runs=max_runs)
    if len(campaign) > max_runs:
        raise SpecError(f"campaign has {len(campaign)} flights, more than --max-runs {max_runs}")
    flights = campaign.resolved
    executor = executor_for(workers, ray, inline=inline, num_cpus=jobs, batch=batch,
                            flight_timeout_s=flight_timeout_s)
    concurrent = batch.flights_at_once(workers) if batch.enabled else workers
    check_campaign(flights, limits or ResourceLimits(), concurrent=concurrent)
    tic = time.perf_counter()
    addresses = [flight_address(f) for f in flights]
    check_distinct(campaign, addresses)
    out = check_out_dir(out_dir)
    with StoreLock(out, wait_s=lock_wait_s) as lock:  # one writer: flights, report, meta
        check_same_spec(out, campaign, merge)

        def started(run) -> None:
            log(f"campaign {campaign.name}: {len(campaign)} flights, {len(run.resumed)} "
                f"finished earlier, {len(campaign) - len(run.resumed)} to fly on "
                f"{executor.label} -> {out.resolve()}")
            _write_meta(out, campaign, ray=ray, jobs=workers, record=record,
                        batch_size=batch.size, batch_threads=batch.threads)

        try:
            run = fly_store(flights, out, executor, record=record, progress=progress, log=log,
                            on_start=started, lock=lock)
        except PluginError as exc:
            raise SpecError(str(exc)) from None
        if report and record != "none" and not run.interrupted:
            run = _record_worst(out, flights, run, workers, inline, log, batch)
        table = run.table
        if campaign.variants and table is not None:
            table = with_variant_column(out, table, campaign)
        if report:
            from decm_mj.experiments.campaign.readme import write_report

            write_report(out, table, campaign.axes, title=campaign.name,
                         description=campaign.description, grid_axes=campaign.grid_axes)
        wall = time.perf_counter() - tic
        invocation = {"started": time.strftime("%Y-%m-%dT%H:%M:%S",
                                               time.gmtime(time.time() - wall)),
                      "to_fly": len(campaign) - len(run.resumed), "finished": len(run.rows),
                      "wall_time_s": wall, "executor": executor.label,
                      "interrupted": run.interrupted}
        _write_meta(out, campaign, invocation, ray=ray, jobs=workers, record=record,
                    batch_size=batch.size, batch_threads=batch.threads, wall_time_s=wall,
                    finished=len(run.rows), interrupted=run.interrupted)
        if run.interrupted:
            raise CampaignInterrupted(table)
        return table


def _record_worst(out: Path, flights, run, workers: int, inline: bool, log,
                  batch: BatchOptions = NO_BATCHES):
    """Record the worst flights that have no recording yet (a few flights, on local workers,
    with the campaign's batches; deterministic, so their rows do not change): the report
    links them."""
    from decm_mj.experiments.campaign.readme import WORST_FLIGHTS, worst_flights
    from decm_mj.experiments.store.driver import fly_pending, write_results
    from decm_mj.experiments.store.executors import InlineExecutor

    worst = [r["index"] for r in worst_flights(list(run.rows.values()), WORST_FLIGHTS)
             if r.get("flown") and not r.get("recording")]
    if not worst:
        return run
    log(f"recording the {len(worst)} worst flights for the report")
    executor = (InlineExecutor(batch) if inline
                else PoolExecutor(min(workers, len(worst)), batch=batch))
    try:
        with executor:
            fly_pending(out, flights, run.addresses, worst, run.rows,
                        records=["all"] * len(flights), executor=executor, progress=False,
                        log=log)
    except KeyboardInterrupt:
        run.interrupted = True
    run.table = write_results(out, run.rows, [None] * len(flights), log=log)
    return run


def with_variant_column(out: Path, table, campaign: Campaign):
    """The results table with the column ``variant`` (each flight's variant name, after
    the lead columns), written again to ``results.parquet`` / ``results.csv``: the variant is the
    campaign's label of a flight, not one of its settings (its row.json and address do not
    hold it)."""
    from decm_mj.experiments.store.table import build_table, write_table

    rows = []
    for row in table.to_pylist():
        labelled = {}
        for key, value in row.items():
            labelled[key] = value
            if key == "name":
                labelled[VARIANT_AXIS] = campaign.variants[row["index"]]
        rows.append(labelled)
    table = build_table(rows)
    write_table(table, out)
    return table


def _write_meta(out: Path, campaign: Campaign, invocation: dict | None = None,
                **fields) -> None:
    """Write DIR/campaign.json: the campaign, this run's fields, and ``history``: one entry
    per invocation (start time UTC, flights to fly, flights finished after it, wall time,
    executor) and ``merged_specs``: the other SPECs flown into this store (``--merge``)."""
    history = []
    try:
        history = json.loads((out / "campaign.json").read_text()).get("history", [])
    except (OSError, ValueError):
        pass
    if invocation is not None:
        history = [*history, invocation]
    mine = _spec_key(campaign.spec)
    merged = {_spec_key(s): s for s in stored_specs(out) if _spec_key(s) != mine}
    meta = {"name": campaign.name, "description": campaign.description,
            "flights": len(campaign), "axes": list(campaign.axes), "spec": campaign.spec,
            **({"variants": list(campaign.variants)} if campaign.variants else {}),
            **({"merged_specs": list(merged.values())} if merged else {}),
            "code_version": code_version(), **fields, "history": history}
    atomic_write(out / "campaign.json", json.dumps(meta, indent=2, default=json_default))


__all__ = ["CampaignInterrupted", "check_distinct", "check_executor", "check_jobs",
           "check_out_dir", "check_same_spec", "run_campaign", "stored_specs",
           "with_variant_column"]
