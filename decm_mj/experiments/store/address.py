"""A flight's content address: where the store keeps it, and how a change is noticed.

:func:`flight_address` is the SHA-256 of the canonical JSON of the flight's full settings,
the hashes of the artifacts it reads (the MJCF, the metric files shipped in the package data,
its learned model, a task or metric file it names), its plugins' provenance and the code
version (:func:`code_version`: the hash of the package's Python sources that take part in a
flight; the store, the campaigns, the paper's studies, reports and the command line are not
among them). A change of the flight code changes every address, so the next run flies
everything again; plans are cached by their own key and are reused.
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import cache

from decm_mj.experiments.resolve import Flight
from decm_mj.fileio import PACKAGE_DATA_DIR, PACKAGE_DIR, json_default, sha256_file
from decm_mj.simulation.mjcf import MODEL_PATH, VEHICLE_PATH
from decm_mj.version import __version__, source_digest

#: Package sources outside these layers never change a flight's numbers: the code version
#: hashes the layers a flight runs on (0-6) and the flight's own modules of layer 7.
_CODE_EXCLUDED = ("cli.py", "commands/", "experiments/", "suite/", "recording/figures",
                  "recording/plan_figure", "recording/styles")
_CODE_INCLUDED = tuple(f"experiments/{name}.py" for name in (
    "settings", "setting_kinds", "resolve", "flight", "flight_summary", "flight_files",
    "plan_conditions", "error_series"))


@cache
def code_version() -> str:
    """SHA-256 (hex) of the package version and every Python source a flight runs (the
    layers up to the recording, and the flight's modules of ``experiments/``)."""
    return source_digest(PACKAGE_DIR, prefix=__version__.encode(),
                         include=lambda rel: (not rel.startswith(_CODE_EXCLUDED)
                                              or rel in _CODE_INCLUDED))


@cache
def _shared_artifacts() -> tuple[tuple[str, str | None], ...]:
    files = sorted(p for p in PACKAGE_DATA_DIR.iterdir()
                   if p.is_file() and p.suffix in (".xml", ".npz", ".mat", ".json"))
    return tuple((p.name, sha256_file(p)) for p in files)


def artifact_hashes(flight: Flight) -> dict[str, str | None]:
    """{artifact name: SHA-256} of the files the flight reads: the package data's metric
    files, the MuJoCo scene (models/scene.xml and the quad2d.xml it includes), its learned
    model, and a ``task`` or ``metric`` setting naming a file."""
    settings = flight.settings
    found = dict(_shared_artifacts())
    if flight.learned_file is not None:
        found[f"learned/{settings.learning}.npz"] = flight.learned_file.sha256
    found.update((f"models/{p.name}", sha256_file(p)) for p in (VEHICLE_PATH, MODEL_PATH))
    if os.path.isfile(settings.task):  # a task file: its content flies
        found[f"task:{settings.task}"] = sha256_file(settings.task)
    if os.path.isfile(settings.metric):
        found[f"metric:{settings.metric}"] = sha256_file(settings.metric)
    return found


def flight_address(flight: Flight) -> str:
    """The content address of a flight (hex SHA-256; see the module docstring)."""
    d = flight.settings.to_dict()
    d.pop("progress", None)
    payload = {"settings": d, "artifacts": artifact_hashes(flight), "code": code_version()}
    if flight.plugins:  # a plugin's source hash, distribution and version: an edit flies again
        payload["plugins"] = dict(flight.plugins)
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=json_default)
    return hashlib.sha256(blob.encode()).hexdigest()


__all__ = ["artifact_hashes", "code_version", "flight_address"]
