"""The one driver: every command that flies more than one flight (``demo``, ``paper``,
``sweep``, ``explore``) flies through :func:`fly_store`.

The steps, for a list of resolved flights (:class:`~decm_mj.experiments.resolve.Flight`):

1. address each flight (:func:`~decm_mj.experiments.store.address.flight_address`) and
   resume the finished ones (:mod:`~decm_mj.experiments.store.resume`);
2. order the rest longest first (:func:`expected_cost`), make the plans they need on the
   executor (:mod:`~decm_mj.experiments.store.plans`) and try each plugin's first sample
   once (:func:`check_plugins`);
3. hand the list to the executor (:mod:`~decm_mj.experiments.store.executors`) and write
   each flight's folder as its result arrives (:func:`~decm_mj.experiments.store.folders.
   store_result`), with one progress bar (ETA and counts per status);
4. write the results table (:mod:`~decm_mj.experiments.store.table`) and the readable
   names (:mod:`~decm_mj.experiments.store.names`).

Ctrl-C: the finished flights are written, ``interrupted`` is set; a flight that Ctrl-C
stopped gets no ``row.json`` and flies again on the next invocation.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from decm_mj.experiments.resolve import Flight
from decm_mj.experiments.store.address import flight_address
from decm_mj.experiments.store.folders import store_result
from decm_mj.experiments.store.lock import StoreLock
from decm_mj.experiments.store.names import (
    LINKS_DIR,
    check_names,
    link_name,
    names_unchanged,
    write_names,
)
from decm_mj.experiments.store.paths import no_link_outside
from decm_mj.experiments.store.plans import plans_made_text, prepare_plans
from decm_mj.experiments.store.record_modes import check_record
from decm_mj.experiments.store.resume import finished_rows
from decm_mj.experiments.store.stale import remove_stale_partials
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.simulation.interrupt import interrupt_requested

OnRow = Callable[[int, dict], None]


@dataclass
class StoreRun:
    """What one invocation of the store did. ``rows``: the finished flights' rows by their
    index in the flight list (resumed and flown); ``addresses``: every flight's address;
    ``resumed`` / ``flown``: the indices finished before / flown now (flown includes a
    flight that could not run: its row has status "error"); ``interrupted``: Ctrl-C
    stopped it; ``plans``: the plans' dicts; ``table``: the results table written (None
    when nothing flew and the table on disk already holds these flights)."""

    rows: dict[int, dict]
    addresses: list[str]
    resumed: set[int] = field(default_factory=set)
    flown: set[int] = field(default_factory=set)
    interrupted: bool = False
    plans: list[dict] = field(default_factory=list)
    table: object = None


def records_of(record: str | Sequence[str], count: int) -> list[str]:
    """One record mode per flight (``record``: one mode for all, or one per flight)."""
    modes = [record] * count if isinstance(record, str) else list(record)
    if len(modes) != count:
        raise ValueError(f"{len(modes)} record modes for {count} flights")
    return [check_record(m) for m in modes]


def expected_cost(flight: Flight) -> float:
    """A scheduling key (longest first): the simulated duration (s, 12 s when the plan
    decides it) times the square root of the control rate against the default."""
    s = flight.settings
    duration = s.duration if s.duration is not None else 12.0
    return duration * (DEFAULT_TIME_STEPS.control_dt / s.control_dt) ** 0.5


def _counts_text(counts: Counter) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def check_plugins(flights: Sequence[Flight]) -> None:
    """Build each plugin controller once per distinct option set and try the first sample
    of the flight's plugins (:func:`decm_mj.experiments.flight.check_plugins`), before any
    flight: a factory that raises, rejects an option or returns no controller, a reset or
    first command that raises or returns a non-finite input, a field that raises, a plugin
    calling ``sys.exit`` is one PluginError (exit 2), not a row of errors per flight."""
    from decm_mj.experiments.flight import check_plugins as check_flight_plugins
    from decm_mj.plugins import PluginError

    seen = set()
    for f in flights:
        s = f.settings
        key = (s.controller, s.controller_options, s.disturbance, s.disturbance_options)
        if key in seen or not ({"controller", "disturbance"} & set(f.plugins)):
            continue
        seen.add(key)
        try:
            check_flight_plugins(f)
        except PluginError:
            raise
        except SystemExit as exc:  # sys.exit in a plugin must not end the driver
            raise PluginError(f"plugin {s.controller!r} / {s.disturbance!r} called "
                              f"sys.exit({exc.code!r}) while its first sample was tried; "
                              f"nothing was flown") from None
        except Exception:  # not the plugin's (e.g. a failed plan): the flight reports it
            continue


def flight_bar(total: int, enabled: bool):
    """The store's progress over its flights: a bar on a terminal, plain lines elsewhere,
    nothing when disabled or when there is nothing to fly."""
    from decm_mj.simulation.progress import progress_or_null

    return progress_or_null(total, desc="flights", unit="flight", enabled=enabled,
                            dynamic_ncols=True)


def fly_pending(out: Path, flights: Sequence[Flight], addresses: Sequence[str],
                todo: Sequence[int], rows: dict, *, records: Sequence[str], executor,
                progress: bool = True, log=print, on_row: OnRow | None = None) -> list[dict]:
    """Plan and fly the flights ``todo`` (indices, in that order) on ``executor`` (entered
    by the caller), storing each row into ``rows`` (and calling ``on_row(index, row)``) as
    it finishes; returns the plans' dicts. Raises KeyboardInterrupt on Ctrl-C (the finished
    flights are stored; a flight that Ctrl-C stopped is not)."""
    pending = [flights[i] for i in todo]
    plans = prepare_plans(pending, executor, log=log)
    check_plugins(pending)
    for line in plans_made_text(plans):
        log(line)
    counts = Counter(r["status"] for i, r in rows.items() if i not in set(todo))
    # an executor that flies in this process shows each flight's own progress bar instead
    bar = flight_bar(len(todo), progress and not executor.flight_progress)
    try:
        bar.set_postfix_str(_counts_text(counts))

        def on_result(i: int, result: dict) -> None:
            if (result.get("summary") or {}).get("status") == "interrupted":
                raise KeyboardInterrupt  # stopped by Ctrl-C: not a finished flight
            rows[i] = store_result(out, i, addresses[i], flights[i].settings, result)
            counts[rows[i]["status"]] += 1
            bar.set_postfix_str(_counts_text(counts), refresh=False)
            bar.update(1)
            if on_row is not None:
                on_row(i, rows[i])
            if interrupt_requested():  # Ctrl-C in a command that defers it: stop here
                raise KeyboardInterrupt

        if todo and not interrupt_requested():
            executor.fly([(i, flights[i], records[i]) for i in todo], on_result)
        if interrupt_requested():
            raise KeyboardInterrupt
        return plans
    finally:
        bar.close()


def write_results(out: Path, rows: dict, names: Sequence[str | None], log=print):
    """Write ``results.parquet``, ``results.csv`` (rows in flight order, with their names)
    and the names' index; returns the table."""
    from decm_mj.experiments.store.table import build_table, write_table

    table = build_table([{**rows[i], "name": names[i]} for i in sorted(rows)])
    write_table(table, out)
    write_names(out, rows, names, log=log)
    return table


def fly_store(flights: Sequence[Flight], out_dir: str | os.PathLike, executor, *,
              names: Sequence[str | None] | None = None,
              record: str | Sequence[str] = "failed", progress: bool = True, log=print,
              on_row: OnRow | None = None,
              on_start: Callable[[StoreRun], None] | None = None,
              lock: StoreLock | None = None) -> StoreRun:
    """Fly the resolved flights into the store ``out_dir`` on ``executor`` (module
    docstring); ``names``: their readable names (None: unnamed); ``record``: a
    RECORD_MODES value or ROLLOUT_ONLY, for all flights or one per flight; ``on_start``:
    called once the finished flights are known (``run.resumed``), before any flight;
    ``on_row``: called with each flown flight's row as it is written; ``lock``: the store's
    lock held by the caller (default: the driver takes it for the call; StoreLocked when
    another process holds it)."""
    names = check_names(names, len(flights))
    records = records_of(record, len(flights))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with lock if lock is not None else StoreLock(out):
        return _fly_locked(flights, out, executor, names=names, records=records,
                           progress=progress, log=log, on_row=on_row, on_start=on_start)


def _fly_locked(flights, out: Path, executor, *, names, records, progress, log, on_row,
                on_start) -> StoreRun:
    remove_stale_partials(out, log)
    for name in dict.fromkeys(n for n in names if n is not None):  # before any flight
        no_link_outside(out, f"{LINKS_DIR}/{name}", f"the readable name {name!r}")
    addresses = [flight_address(f) for f in flights]
    rows = finished_rows(out, addresses, records, log=log)
    run = StoreRun(rows=rows, addresses=addresses, resumed=set(rows))
    todo = sorted((i for i in range(len(flights)) if i not in rows),
                  key=lambda i: -expected_cost(flights[i]))
    if on_start is not None:
        on_start(run)

    def linked(i: int, row: dict) -> None:  # the readable name as soon as it is flown
        if names[i] is not None and row.get("flown"):
            link_name(out, str(row["directory"]), names[i])
        if on_row is not None:
            on_row(i, row)

    if todo:
        try:
            with executor:
                run.plans = fly_pending(out, flights, addresses, todo, rows, records=records,
                                        executor=executor, progress=progress, log=log,
                                        on_row=linked)
        except KeyboardInterrupt:
            run.interrupted = True
    run.flown = set(rows) - run.resumed
    if not run.flown and names_unchanged(out, rows, names):
        return run  # a rerun that flew nothing: the table and names on disk are current
    run.table = write_results(out, rows, names, log=log)
    return run


__all__ = ["OnRow", "StoreRun", "check_plugins", "expected_cost", "fly_pending", "fly_store",
           "records_of", "write_results"]
