"""One campaign flight: its content address, the worker's job, the driver's files.

This is the one store of flights: ``decm-mj sweep``, ``decm-mj paper`` and ``decm-mj demo``
write through it (:mod:`~decm_mj.experiments.campaign.store`). A flight's address
(:func:`flight_hash`) is the SHA-256 of the canonical JSON of its full
settings, the hashes of the artifacts it reads (the MJCF, the metric files shipped in the
package data, its learned model) and the code version (:func:`code_version`: the hash of
the package's Python sources that take part in a flight; the campaign engine, reports and
command line are not among them). Its files live in
``DIR/runs/<address[:16]>/``: ``summary.json`` always, ``rollout.npz`` and ``recording.rrd``
when recorded (``--record``), and ``row.json`` (its row of the results table) written last,
so a flight is finished exactly when ``row.json`` exists (the one resume rule,
:func:`load_finished`; a flight that Ctrl-C stopped gets no ``row.json``). A change of the
flight code changes every address, so the next run flies everything again; plans are cached
by their own key and are reused.

:func:`fly` runs in the worker (a process of the local pool or a Ray task): it flies into a
temporary directory and returns the summary and the files as bytes, so the driver alone
writes ``DIR`` (:func:`store_result`); no shared file system is needed.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import tempfile
import time
import traceback
from collections.abc import Mapping
from functools import cache
from pathlib import Path

from decm_mj.experiments.settings import RunSettings
from decm_mj.fileio import PACKAGE_DATA_DIR, PACKAGE_DIR, json_default, sha256_file
from decm_mj.learning import resolve_learning_path
from decm_mj.simulation.mjcf import MODEL_PATH, VEHICLE_PATH
from decm_mj.version import __version__

RECORD_MODES = ("none", "failed", "all")
#: The suite's mode (``decm-mj paper``): keep rollout.npz of every flight, no recording.
ROLLOUT_ONLY = "rollout"
#: Files a worker may return (the run contract's files).
FLIGHT_FILES = ("summary.json", "rollout.npz", "recording.rrd")
#: Package sources outside these layers never change a flight's numbers: the code version
#: hashes the layers a flight runs on (0-6) and the flight itself.
_CODE_EXCLUDED = ("cli.py", "commands/", "experiments/", "suite/", "recording/figures",
                  "recording/plan_figure")
_CODE_INCLUDED = ("experiments/flight.py",)


@cache
def code_version() -> str:
    """SHA-256 (hex) of the package version and every Python source a flight runs (the
    layers up to the recording, and ``experiments/flight.py``)."""
    h = hashlib.sha256(__version__.encode())
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = path.relative_to(PACKAGE_DIR).as_posix()
        if rel.startswith(_CODE_EXCLUDED) and rel not in _CODE_INCLUDED:
            continue
        h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


@cache
def _shared_artifacts() -> tuple[tuple[str, str | None], ...]:
    files = sorted(p for p in PACKAGE_DATA_DIR.iterdir()
                   if p.is_file() and p.suffix in (".xml", ".npz", ".mat", ".json"))
    return tuple((p.name, sha256_file(p)) for p in files)


def artifact_hashes(settings: RunSettings) -> dict[str, str | None]:
    """{artifact name: SHA-256} of the files the flight reads: the package data's metric
    files, the MuJoCo scene (models/scene.xml and the quad2d.xml it includes), its learned
    model, and a ``metric`` setting naming a file."""
    found = dict(_shared_artifacts())
    if settings.learning != "none":
        found[f"learned/{settings.learning}.npz"] = sha256_file(
            resolve_learning_path(settings.learning))
    found.update((f"models/{p.name}", sha256_file(p)) for p in (VEHICLE_PATH, MODEL_PATH))
    task = getattr(settings, "task", None)
    if isinstance(task, str) and os.path.isfile(task):  # a task file: its content flies
        found[f"task:{task}"] = sha256_file(task)
    metric = getattr(settings, "metric", None)
    if isinstance(metric, str) and os.path.isfile(metric):
        found[f"metric:{metric}"] = sha256_file(metric)
    return found


def flight_hash(settings: RunSettings) -> str:
    """The content address of a flight (hex SHA-256; see the module docstring)."""
    d = settings.to_dict()
    d.pop("progress", None)
    payload = {"settings": d, "artifacts": artifact_hashes(settings), "code": code_version()}
    plugins = settings.plugin_sources()
    if plugins:  # a plugin's source hash, distribution and version: an edit flies again
        payload["plugins"] = plugins
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=json_default)
    return hashlib.sha256(blob.encode()).hexdigest()


def record_status(summary: Mapping | None) -> str:
    """The one mapping of a flight's verdict to the suite's record status: "error" without a
    summary (the flight could not run), "ok" and "interrupted" as they are, every other
    verdict (crashed, flipped, diverged, controller_failed, error, ...) "failed"."""
    if summary is None:
        return "error"
    status = summary.get("status")
    return status if status in ("ok", "interrupted") else "failed"


def flight_dir(out_dir: str | os.PathLike, address: str) -> Path:
    return Path(out_dir) / "runs" / address[:16]


def wants_recording(record: str, status: str | None, error: str | None) -> bool:
    """Whether a flight with this status keeps its rollout and recording (ROLLOUT_ONLY:
    never a recording)."""
    if record == ROLLOUT_ONLY:
        return False
    if record not in RECORD_MODES:
        raise ValueError(f"record must be one of {', '.join(RECORD_MODES)}, got {record!r}")
    return record == "all" or (record == "failed" and (status != "ok" or error is not None))


def install_plans(plan_files: Mapping[str, bytes] | None) -> None:
    """Put the driver's plan files into this machine's plan cache when missing (a Ray worker
    on another machine flies the driver's plans, never replans)."""
    if not plan_files:
        return
    from decm_mj.planning.cache import default_cache

    cache_ = default_cache()
    for name, blob in plan_files.items():
        if name.endswith(".npz") and not any((Path(d) / name).is_file()
                                             for d in cache_.read_dirs):
            target = Path(cache_.write_dir) / name
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_suffix(".tmp")
            tmp.write_bytes(blob)
            os.replace(tmp, target)


def cached_plan_files(task: str, learning: str, margin, state_margin: float = 0.0) -> list:
    """The cached files of (task, learning, margins): the plan's and its consistent
    reference's, those that exist (looked up without planning or integrating anything)."""
    from decm_mj.experiments.flight import learned_models, planner_settings
    from decm_mj.planning.cache import default_cache, load_plan, plan_key
    from decm_mj.planning.consistent import find_reference, reference_key
    from decm_mj.task_files import resolve_task

    learned, model, _ = learned_models(learning)
    spec = resolve_task(task)[0]
    cache = default_cache()
    path = cache.find(plan_key(spec.planned_start, spec.target, model,
                               planner_settings(margin, state_margin, spec),
                               obstacles=spec.obstacles))
    if path is None:
        return []
    trajectory = load_plan(path)[0].trajectory
    reference = find_reference(reference_key(trajectory, learned), cache.read_dirs)
    return [path] if reference is None else [path, reference]


def driver_plan_files(flights) -> dict[str, bytes]:
    """{file name: bytes} of the cached plans the flights use and their consistent
    references (for workers elsewhere)."""
    files: dict[str, bytes] = {}
    for task, learning, margin, state_margin in sorted({(s.task, s.learning, s.margin,
                                                        s.state_margin)
                                                        for s in flights}, key=str):
        try:
            paths = cached_plan_files(task, learning, margin, state_margin)
        except Exception:  # the flights report it themselves
            continue
        for path in paths:
            files[path.name] = path.read_bytes()
    return files


def fly(settings: dict, record: str, plan_files: Mapping[str, bytes] | None = None, *,
        progress: bool = False) -> dict:
    """The worker's job: fly one flight (``record``: a RECORD_MODES value, or ROLLOUT_ONLY;
    ``progress``: the flight's progress bar, for a flight in the driver's process) and
    return {summary (dict or None), error (str or
    None), files {name: bytes}, code_version, worker, wall_time_s}. Never raises for a
    failing flight: an exception becomes ``error`` (with the summary when the run wrote
    one)."""
    from decm_mj.experiments.campaign.spec import settings_from_dict
    from decm_mj.experiments.flight import run_flight, write_outputs

    tic = time.perf_counter()
    summary, error, files = None, None, {}
    try:
        install_plans(plan_files)
        run = settings_from_dict(settings)
        if progress:
            from dataclasses import replace

            run = replace(run, progress=True)
        # a campaign's driver checked its resource limits before any flight (the paper's and
        # the demo's flights are their built-in ones)
        result = run_flight(run, limits=None)
        if result.error is not None:
            error = f"{type(result.error).__name__}: {result.error}"
        status = result.summary.get("status")
        rollout_only = record == ROLLOUT_ONLY
        keep = not rollout_only and wants_recording(record, status, error)
        with tempfile.TemporaryDirectory(prefix="decm-mj-flight-") as tmp:
            summary = write_outputs(result, tmp, recording=keep)
            summary["total_wall_time_s"] = time.perf_counter() - tic
            names = (FLIGHT_FILES if keep else ("summary.json", "rollout.npz") if rollout_only
                     else ("summary.json",))
            files = {n: (Path(tmp) / n).read_bytes() for n in names if (Path(tmp) / n).exists()}
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}"
    return {"summary": summary, "error": error, "files": files, "code_version": code_version(),
            "worker": f"{socket.gethostname()}:{os.getpid()}",
            "wall_time_s": time.perf_counter() - tic}


def crashed_result(exc: BaseException) -> dict:
    """The result of a flight whose worker died or could not be reached."""
    return {"summary": None, "error": f"the worker died or failed ({type(exc).__name__}: {exc})",
            "files": {}, "code_version": None, "worker": None, "wall_time_s": None}


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def store_result(out_dir: str | os.PathLike, index: int, address: str, settings: RunSettings,
                 result: Mapping) -> dict:
    """Write a worker's result under ``DIR/runs/<address[:16]>/`` (row.json last) and return
    the flight's row (see :func:`decm_mj.experiments.campaign.table.flight_row`)."""
    from decm_mj.experiments.campaign.table import flight_row

    directory = flight_dir(out_dir, address)
    directory.mkdir(parents=True, exist_ok=True)
    summary = result.get("summary")
    error = result.get("error")
    if result.get("code_version") not in (None, code_version()):
        error = (f"the worker's code version {result['code_version'][:12]} differs from the "
                 f"driver's {code_version()[:12]}: install the same decm-mj on every node")
        summary = None
    files = dict(result.get("files") or {})
    recording = None
    for name, blob in files.items():
        if name in FLIGHT_FILES and name != "summary.json":
            _atomic_write(directory / name, blob)
            if name == "recording.rrd":
                recording = f"runs/{address[:16]}/recording.rrd"
    if summary is not None:
        summary = dict(summary)
        summary["recording"] = recording
        _atomic_write(directory / "summary.json",
                      json.dumps(summary, indent=2, default=json_default).encode())
    row = flight_row(index, address, settings, summary, error,
                     worker=result.get("worker"), flight_wall_time_s=result.get("wall_time_s"),
                     directory=f"runs/{address[:16]}")
    _atomic_write(directory / "row.json", json.dumps(row, default=json_default).encode())
    return row


def load_finished(out_dir: str | os.PathLike, address: str) -> dict | None:
    """The stored row of a finished flight (its ``row.json``, written last; one that got a
    verdict), else None: the one resume rule of the store."""
    path = flight_dir(out_dir, address) / "row.json"
    if not path.is_file():
        return None
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return row if row.get("flown") and row.get("flight") == address else None


def has_files_for(out_dir: str | os.PathLike, row: Mapping, record: str) -> bool:
    """Whether a finished flight kept the files ``record`` asks for: its recording (a
    RECORD_MODES value; "failed" asks for it when the flight did not end ok) or its
    rollout (ROLLOUT_ONLY). A finished flight without them flies again, to keep them."""
    if record == ROLLOUT_ONLY:
        return (Path(out_dir) / str(row.get("directory")) / "rollout.npz").is_file()
    return bool(row.get("recording")) or not wants_recording(record, row.get("status"),
                                                             row.get("error"))


__all__ = [
    "FLIGHT_FILES",
    "RECORD_MODES",
    "ROLLOUT_ONLY",
    "artifact_hashes",
    "cached_plan_files",
    "code_version",
    "crashed_result",
    "driver_plan_files",
    "flight_dir",
    "flight_hash",
    "fly",
    "has_files_for",
    "install_plans",
    "load_finished",
    "record_status",
    "store_result",
    "wants_recording",
]
