"""A flight's folder: the one contract of the files a flight leaves (docs/run-contract.md).

``summary.json`` always, ``rollout.npz`` and ``recording.rrd`` when kept
(:data:`~decm_mj.experiments.outputs.FLIGHT_FILES`). :func:`flight_files` makes them in
memory from a :class:`RunResult` (the summary as a dict, the other files as bytes), so a
worker returns them to its driver without writing a folder; the recording alone passes
through a temporary file, which is how Rerun writes one. Two writers put them into a
folder, both atomically: :func:`write_outputs` (the folder of ``decm-mj run``, with its
``manifest.json``, landing by one rename: :func:`decm_mj.experiments.outputs.land`) and
the store's (:func:`decm_mj.experiments.store.folders.store_result`, ``runs/<address>/``
with its ``row.json``).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from decm_mj.experiments.flight import DEFAULT_LIMITS, RunResult, fly
from decm_mj.experiments.flight_summary import flight_summary
from decm_mj.experiments.outputs import (
    FLIGHT_FILES,
    check_flight_dir,
    land,
    staging_dir,
    write_manifest,
)
from decm_mj.experiments.resolve import resolve
from decm_mj.fileio import json_default
from decm_mj.simulation.certificate import (
    CertificateSettings,
    certificate_events,
    certificate_trace,
    rollout_per_sample,
)

RECORDING = "recording.rrd"


def summary_bytes(summary: dict) -> bytes:
    """``summary.json`` as written (indented JSON, numpy values as Python values)."""
    return json.dumps(summary, indent=2, default=json_default).encode()


def rollout_bytes(rollout) -> bytes:
    """``rollout.npz`` in memory (the rollout's arrays, compressed)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **rollout.arrays())
    return buffer.getvalue()


def _certificate_trace(settings, rollout, summary: dict) -> dict:
    """The certificate's conclusion ratio and span hypotheses at the logged samples, for the
    recording: the flight's own trace (every control sample) at the logged times, or for a
    loaded rollout recomputed from its logged arrays."""
    trace = rollout.certificate_trace
    if trace is not None and len(trace["t"]) and len(rollout):
        t = np.asarray(trace["t"], dtype=float)
        logged = np.asarray(rollout.t, dtype=float)
        idx = np.minimum(np.searchsorted(t, logged - 1e-9), len(t) - 1)
        keep = idx[np.abs(t[idx] - logged) < 1e-9]
        return {"t": t[keep], "ratio": np.asarray(trace["ratio"])[keep],
                "applicable": np.asarray(trace["applicable"])[keep],
                "failed_spans": trace["failed_spans"]}
    rate = ((summary.get("certificate") or {}).get("conclusion") or {}).get("rate")
    return certificate_trace(rollout_per_sample(rollout), float(rollout.t[0]) if len(rollout)
                             else 0.0, float("nan") if rate is None else float(rate),
                             CertificateSettings(floor_m=settings.certificate_floor_m))


def recording_bytes(result: RunResult, summary: dict) -> bytes:
    """``recording.rrd`` of the flight (:func:`decm_mj.recording.rrd.write_recording`, through
    a temporary file: Rerun writes files)."""
    from decm_mj.recording.rrd import write_recording

    metric = result.metric
    with tempfile.TemporaryDirectory(prefix="decm-mj-recording-") as tmp:
        path = Path(tmp) / RECORDING
        write_recording(path, result.rollout, result.plan.trajectory.x,
                        obstacles=result.flight.task.obstacles,
                        rate=float("nan") if metric is None else metric.rate,
                        alpha1=None if metric is None else 1.0 / metric.w_upper,
                        events=certificate_events(summary),
                        certificate=_certificate_trace(result.settings, result.rollout, summary),
                        metadata={k: v for k, v in summary.items() if not isinstance(v, dict)})
        return path.read_bytes()


def flight_files(result: RunResult, *, recording: bool = True, rollout: bool = True
                 ) -> tuple[dict, dict[str, bytes]]:
    """(the summary, {file name: bytes}) of a flight: ``rollout.npz`` (with ``rollout``) and
    ``recording.rrd`` (with ``recording``, when the flight logged a sample). The summary's
    ``recording`` is the recording's file name or None (the writer states its final path);
    a flight that raised in user code has status "error" and the exception as its reason."""
    summary = flight_summary(result)
    if result.error is not None:
        summary["status"] = "error"
        summary["reason"] = f"{type(result.error).__name__}: {result.error}"
    files: dict[str, bytes] = {}
    if rollout:
        files["rollout.npz"] = rollout_bytes(result.rollout)
    if recording and len(result.rollout):
        files[RECORDING] = recording_bytes(result, summary)
    # nothing recorded: say so (the flight raised before a sample, or no recording asked)
    summary["recording"] = RECORDING if RECORDING in files else None
    return summary, files


def write_outputs(result: RunResult, out_dir: str | os.PathLike, *,
                  recording: bool = True, overwrite: bool = False,
                  written_by: str = "decm-mj run") -> dict:
    """Write summary.json, rollout.npz, (optionally) recording.rrd and manifest.json into
    ``out_dir``; returns the summary.

    The files are written into a temporary sibling folder and land together
    (:func:`decm_mj.experiments.outputs.land`): ``out_dir`` never mixes two flights, and a
    folder that holds another flight's results is replaced only with ``overwrite`` (only the
    files its manifest lists are removed). The summary's ``recording`` names the final path.
    """
    out = check_flight_dir(out_dir, overwrite)
    summary, files = flight_files(result, recording=recording)
    if summary["recording"] is not None:
        summary["recording"] = str(out / RECORDING)
    files["summary.json"] = summary_bytes(summary)
    staged = staging_dir(out)
    try:
        for name, blob in files.items():
            (staged / name).write_bytes(blob)
        write_manifest(staged, files, written_by, settings=json.loads(
            json.dumps(result.settings.to_dict(), default=json_default)))
        land(staged, out, overwrite)
    finally:
        if staged.exists():
            shutil.rmtree(staged, ignore_errors=True)
    return summary


def run_and_write(settings, out_dir, *, recording: bool = True, overwrite: bool = False,
                  written_by: str = "decm-mj run", limits=DEFAULT_LIMITS) -> dict:
    """Resolve and fly ``settings`` (with ``limits``) and write the flight's folder
    ``out_dir`` (:func:`write_outputs`); ``out_dir`` is checked before the flight
    (ValueError: a file, not writable, or another flight's folder without ``overwrite``).
    Re-raises a user-code exception after writing the partial results."""
    flight = resolve(settings)
    check_flight_dir(out_dir, overwrite)
    tic = time.perf_counter()
    result = fly(flight, limits)
    summary = write_outputs(result, out_dir, recording=recording, overwrite=overwrite,
                            written_by=written_by)
    summary["total_wall_time_s"] = time.perf_counter() - tic
    if result.error is not None:
        raise result.error
    return summary


__all__ = ["FLIGHT_FILES", "RECORDING", "flight_files", "recording_bytes", "rollout_bytes",
           "run_and_write", "summary_bytes", "write_outputs"]
