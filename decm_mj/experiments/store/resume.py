"""The store's one resume rule: a flight is finished when its ``row.json`` exists (it got a
verdict; a flight that Ctrl-C stopped gets none) and it kept the files this invocation asks
for; finished flights are not flown again."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from decm_mj.experiments.store.folders import ROW_FILE, flight_dir
from decm_mj.experiments.store.record_modes import ROLLOUT_ONLY, wants_recording


def load_finished(out_dir: str | os.PathLike, address: str) -> dict | None:
    """The stored row of a finished flight (its ``row.json``, written last; one that got a
    verdict), else None."""
    path = flight_dir(out_dir, address) / ROW_FILE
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


def finished_rows(out: str | os.PathLike, addresses: Sequence[str],
                  records: Sequence[str]) -> dict[int, dict]:
    """{index: row} of the flights already finished in ``out`` with the files their record
    mode asks for."""
    rows = {}
    for i, address in enumerate(addresses):
        row = load_finished(out, address)
        if row is not None and has_files_for(out, row, records[i]):
            rows[i] = {**row, "index": i}
    return rows


__all__ = ["finished_rows", "has_files_for", "load_finished"]
