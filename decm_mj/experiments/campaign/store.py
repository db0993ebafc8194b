"""The one store of flights: ``decm-mj sweep``, ``decm-mj paper`` and ``decm-mj demo``.

A store is a folder ``DIR`` holding

* ``runs/<address[:16]>/``: one folder per flight, named by its content address
  (:func:`~decm_mj.experiments.campaign.flights.flight_hash`), with ``summary.json``,
  ``rollout.npz`` and ``recording.rrd`` when kept, and ``row.json`` written last;
* ``results.parquet`` and ``results.csv``: one row per flight of the last invocation
  (:mod:`~decm_mj.experiments.campaign.table`);
* for named flights (the demo's tasks, the paper's experiments): ``names.json``
  ({readable name: "runs/<address[:16]>"}) and ``by-name/<name>``, a relative symbolic link
  to the flight's folder (names with ``/`` make sub-folders; where the file system has no
  links, ``names.json`` alone).

Every file is written atomically (a temporary name, then a rename). The one resume rule: a
flight is finished when its ``row.json`` exists
(:func:`~decm_mj.experiments.campaign.flights.load_finished`) and it kept the files this
invocation asks for (:func:`~decm_mj.experiments.campaign.flights.has_files_for`);
finished flights are not flown again. Because the address includes the hash of the flight
code, a code change flies every flight again (the old folders stay until deleted); plans
are cached by their own key and reused (:mod:`~decm_mj.experiments.campaign.plans`).

:func:`run_store` is the whole sequence (resume, plans, flights, table, names); the
campaign engine composes the same steps with its report.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from decm_mj.experiments.campaign.flights import (
    ROLLOUT_ONLY,
    driver_plan_files,
    flight_hash,
    fly,
    has_files_for,
    load_finished,
    store_result,
)
from decm_mj.experiments.campaign.plans import check_jobs, prepare_plans
from decm_mj.experiments.campaign.table import build_table, write_table
from decm_mj.experiments.flight import RunSettings
from decm_mj.params import DEFAULT_TIME_STEPS
from decm_mj.simulation.interrupt import interrupt_requested

#: The store's index of readable names, and the folder of links beside ``runs/``.
NAMES_FILE = "names.json"
LINKS_DIR = "by-name"

OnRow = Callable[[int, dict], None]


@dataclass
class StoreRun:
    """What one invocation of the store did. ``rows``: the finished flights' rows by their
    index in the flight list (resumed and flown); ``addresses``: every flight's address;
    ``resumed`` / ``flown``: the indices finished before / flown now (flown includes a
    flight that could not run: its row has status "error"); ``interrupted``: Ctrl-C
    stopped it; ``plans``: the plans' dicts; ``table``: the results table written."""

    rows: dict[int, dict]
    addresses: list[str]
    resumed: set[int] = field(default_factory=set)
    flown: set[int] = field(default_factory=set)
    interrupted: bool = False
    plans: list[dict] = field(default_factory=list)
    table: object = None


def check_names(names: Sequence[str | None] | None, count: int) -> list[str | None]:
    """The readable names of ``count`` flights (None: unnamed), checked: relative paths
    without empty, ``.`` or ``..`` parts (ValueError naming the bad one)."""
    if names is None:
        return [None] * count
    names = list(names)
    if len(names) != count:
        raise ValueError(f"{len(names)} names for {count} flights")
    for name in names:
        if name is None:
            continue
        if not isinstance(name, str) or "\\" in name or any(
                p in ("", ".", "..") for p in name.split("/")):
            raise ValueError(f"bad flight name {name!r}: use a relative path of plain names")
    return names


def records_of(record: str | Sequence[str], count: int) -> list[str]:
    """One record mode per flight (``record``: one mode for all, or one per flight)."""
    if isinstance(record, str):
        return [record] * count
    modes = list(record)
    if len(modes) != count:
        raise ValueError(f"{len(modes)} record modes for {count} flights")
    return modes


def finished_rows(out: Path, addresses: Sequence[str], records: Sequence[str]) -> dict[int, dict]:
    """{index: row} of the flights already finished in ``out`` with the files their record
    mode asks for (the one resume rule)."""
    rows = {}
    for i, address in enumerate(addresses):
        row = load_finished(out, address)
        if row is not None and has_files_for(out, row, records[i]):
            rows[i] = {**row, "index": i}
    return rows


def expected_cost(settings: RunSettings) -> float:
    """A scheduling key (longest first): the simulated duration (s, 12 s when the plan
    decides it) times the square root of the control rate against the default."""
    duration = settings.duration if settings.duration is not None else 12.0
    return duration * (DEFAULT_TIME_STEPS.control_dt / settings.control_dt) ** 0.5


def _counts_text(counts: Counter) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def check_plugins(flights: Sequence[RunSettings]) -> None:
    """Call each plugin controller's factory once per distinct option set, with the first
    matching flight's context, and try the first sample of the flight's plugins
    (:func:`decm_mj.experiments.flight.check_first_samples`: the controller's reset and
    first command, a plugin field's value), before any flight (the plugins were imported
    when the SPEC was expanded): a factory that raises, rejects an option or returns no
    controller, a reset or first command that raises or returns a non-finite input, a
    field that raises is one SpecError (exit 2), not a row of errors per flight."""
    from decm_mj.controllers.registry import controller_source
    from decm_mj.experiments.campaign.spec import SpecError
    from decm_mj.experiments.flight import check_controller
    from decm_mj.plugins import BUILT_IN, PluginError

    seen = set()
    for s in flights:
        key = (s.controller, s.controller_options, s.disturbance, s.disturbance_options)
        field_source = s.disturbance_field()[1]
        plugin = (controller_source(s.controller) is not None
                  or (field_source is not None and field_source.origin != BUILT_IN))
        if key in seen or not plugin:
            continue
        seen.add(key)
        try:
            check_controller(s)
        except PluginError as exc:
            raise SpecError(str(exc)) from None
        except Exception:  # not the plugin's (e.g. a failed plan): the flight reports it
            continue


def fly_into(out: Path, flights: Sequence[RunSettings], addresses: Sequence[str],
             todo: Sequence[int], rows: dict, *, records: Sequence[str], workers: int,
             jobs: int | None = None, ray: str | None = None, inline: bool = False,
             progress: bool = True, log=print, on_row: OnRow | None = None) -> list[dict]:
    """Plan and fly the flights ``todo`` (indices), storing each row into ``rows`` (and
    calling ``on_row(index, row)``) as it finishes; returns the plans' dicts. Raises
    KeyboardInterrupt on Ctrl-C (the finished flights are stored; a flight that Ctrl-C
    stopped is not). Ray is joined first, so an unreachable cluster fails before any
    planning."""
    from decm_mj.experiments.campaign import executors

    started_ray = executors.connect_ray(ray, jobs) if ray is not None else False
    bar = None
    try:
        todo_flights = [flights[i] for i in todo]
        plans = prepare_plans(todo_flights, jobs=workers, progress=False, inline=inline)
        check_plugins(todo_flights)
        made = [p for p in plans if p["status"] == "ok" and not p["hit"]]
        if made:
            log(f"planned {len(made)} trajectories in "
                f"{sum(p['wall_time_s'] for p in made):.1f} s (cached for the next runs)")
        for p in plans:
            if p["status"] != "ok":
                log(f"plan {p['task']}/{p['learning']}/{p['margin']} failed: {p['reason']}")
        redo = set(todo)
        counts = Counter(r["status"] for i, r in rows.items() if i not in redo)
        bar = flight_bar(len(todo), progress and not inline)
        bar.set_postfix_str(_counts_text(counts))

        def on_result(i: int, result: dict) -> None:
            if (result.get("summary") or {}).get("status") == "interrupted":
                raise KeyboardInterrupt  # stopped by Ctrl-C: not a finished flight
            rows[i] = store_result(out, i, addresses[i], flights[i], result)
            counts[rows[i]["status"]] += 1
            bar.set_postfix_str(_counts_text(counts), refresh=False)
            bar.update(1)
            if on_row is not None:
                on_row(i, rows[i])
            if interrupt_requested():  # Ctrl-C in a command that defers it: stop here
                raise KeyboardInterrupt

        jobs_ = [(i, (flights[i].to_dict(), records[i])) for i in todo]
        if not jobs_ or interrupt_requested():
            pass
        elif inline:
            executors.run_inline(jobs_, on_result, fn=partial(fly, progress=progress))
        elif ray is None:
            executors.run_local(jobs_, min(workers, len(jobs_)), on_result)
        else:
            executors.run_ray(jobs_, ray, on_result, num_cpus=jobs,
                              plan_files=driver_plan_files(todo_flights))
        if interrupt_requested():
            raise KeyboardInterrupt
        return plans
    finally:
        if bar is not None:
            bar.close()
        if started_ray:
            executors.shutdown_ray()


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _link(target: Path, link: Path) -> bool:
    """Point ``link`` at ``target`` (a relative symbolic link, replaced atomically); False
    where the file system has no links."""
    link.parent.mkdir(parents=True, exist_ok=True)
    tmp = link.with_name(f".{link.name}.tmp")
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(os.path.relpath(target, link.parent), tmp, target_is_directory=True)
        os.replace(tmp, link)
    except (OSError, NotImplementedError):
        return False
    return True


def write_names(out: Path, rows: Mapping[int, Mapping], names: Sequence[str | None],
                log=print) -> dict[str, str]:
    """Write ``names.json`` ({name: "runs/<address[:16]>"}, the named flights that flew) and
    the links ``by-name/<name>``; returns the mapping."""
    index = {names[i]: str(row["directory"]) for i, row in sorted(rows.items())
             if names[i] is not None and row.get("flown")}
    if not index:
        return index
    _atomic_text(out / NAMES_FILE, json.dumps(index, indent=1) + "\n")
    for name, directory in index.items():
        if not _link(out / directory, out / LINKS_DIR / name):
            log(f"this file system has no symbolic links: the readable names are in "
                f"{out / NAMES_FILE} only")
            break
    return index


def write_results(out: Path, rows: Mapping[int, Mapping], names: Sequence[str | None],
                  log=print):
    """Write ``results.parquet``, ``results.csv`` (rows in flight order, with their names)
    and the names' index; returns the table."""
    ordered = [{**rows[i], "name": names[i]} for i in sorted(rows)]
    table = build_table(ordered)
    write_table(table, out)
    write_names(out, rows, names, log=log)
    return table


def run_store(flights: Sequence[RunSettings], out_dir: str | os.PathLike, *,
              names: Sequence[str | None] | None = None,
              record: str | Sequence[str] = "failed", jobs: int | None = None,
              ray: str | None = None, inline: bool = False, progress: bool = True,
              log=print, on_row: OnRow | None = None) -> StoreRun:
    """Fly the flights into the store ``out_dir`` (see the module docstring): resume the
    finished ones, plan and fly the rest (``inline``: in this process, one after another;
    else ``jobs`` local workers, or Ray at ``ray``), then write the results table and the
    names' index. ``record``: a RECORD_MODES value or ROLLOUT_ONLY, for all flights or one
    per flight. Ctrl-C: the finished flights are written and ``interrupted`` is set.
    ``table`` is None when nothing flew and the table on disk already holds these flights."""
    workers = check_jobs(jobs)
    names = check_names(names, len(flights))
    records = records_of(record, len(flights))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    addresses = [flight_hash(s) for s in flights]
    rows = finished_rows(out, addresses, records)
    run = StoreRun(rows=rows, addresses=addresses, resumed=set(rows))
    todo = sorted((i for i in range(len(flights)) if i not in rows),
                  key=lambda i: -expected_cost(flights[i]))

    def linked(i: int, row: dict) -> None:  # the readable name as soon as it is flown
        if names[i] is not None and row.get("flown"):
            _link(out / str(row["directory"]), out / LINKS_DIR / names[i])
        if on_row is not None:
            on_row(i, row)

    if todo:
        try:
            run.plans = fly_into(out, flights, addresses, todo, rows, records=records,
                                 workers=workers, jobs=jobs, ray=ray, inline=inline,
                                 progress=progress, log=log, on_row=linked)
        except KeyboardInterrupt:
            run.interrupted = True
    run.flown = set(rows) - run.resumed
    if not run.flown and _unchanged(out, rows, names):
        return run  # a rerun that flew nothing: the table and names on disk are current
    run.table = write_results(out, rows, names, log=log)
    return run


def _unchanged(out: Path, rows: Mapping[int, Mapping], names: Sequence[str | None]) -> bool:
    """Whether the store's table and names already describe exactly these rows: every
    flight named and finished, ``names.json`` equal to theirs, the table present (then
    pyarrow need not even be imported)."""
    if len(rows) != len(names) or None in names or not (out / "results.parquet").is_file():
        return False
    try:
        on_disk = json.loads((out / NAMES_FILE).read_text())
    except (OSError, ValueError):
        return False
    return on_disk == {names[i]: str(row["directory"]) for i, row in sorted(rows.items())
                       if row.get("flown")}


def stored_summary(out_dir: str | os.PathLike, row: Mapping) -> dict | None:
    """The ``summary.json`` of a stored flight (its row from :func:`run_store`), or None."""
    path = Path(out_dir) / str(row.get("directory")) / "summary.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None



def flight_bar(total: int, enabled: bool):
    """The store's progress over its flights: a bar on a terminal, plain lines elsewhere,
    nothing when disabled or when there is nothing to fly."""
    from decm_mj.simulation.progress import progress_or_null

    return progress_or_null(total, desc="flights", unit="flight", enabled=enabled,
                            dynamic_ncols=True)

__all__ = ["LINKS_DIR", "NAMES_FILE", "ROLLOUT_ONLY", "StoreRun", "check_names", "expected_cost",
           "finished_rows", "fly_into", "records_of", "run_store",
           "stored_summary", "write_names", "write_results"]
