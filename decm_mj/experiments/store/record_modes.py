"""Which files a stored flight keeps: its record mode.

``none`` (summary.json only), ``failed`` (also rollout.npz and recording.rrd for a flight
whose status is not "ok" or that raised), ``all`` (every flight's), and
:data:`ROLLOUT_ONLY` (the paper's mode: every flight's rollout.npz, no recording).
"""

from __future__ import annotations

RECORD_MODES = ("none", "failed", "all")
#: The suite's mode (``decm-mj paper``): keep rollout.npz of every flight, no recording.
ROLLOUT_ONLY = "rollout"


def check_record(record: str) -> str:
    """``record`` if it is a RECORD_MODES value or ROLLOUT_ONLY (ValueError naming it)."""
    if record != ROLLOUT_ONLY and record not in RECORD_MODES:
        raise ValueError(f"record must be one of {', '.join(RECORD_MODES)}, got {record!r}")
    return record


def wants_recording(record: str, status: str | None, error: str | None) -> bool:
    """Whether a flight with this status keeps its rollout and recording (ROLLOUT_ONLY:
    never a recording)."""
    if check_record(record) == ROLLOUT_ONLY:
        return False
    return record == "all" or (record == "failed" and (status != "ok" or error is not None))


def kept_files(record: str, status: str | None, error: str | None) -> tuple[bool, bool]:
    """(keep rollout.npz, keep recording.rrd) of a flight under ``record``."""
    recording = wants_recording(record, status, error)
    return recording or record == ROLLOUT_ONLY, recording


__all__ = ["RECORD_MODES", "ROLLOUT_ONLY", "check_record", "kept_files", "wants_recording"]
