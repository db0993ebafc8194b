"""Helpers of the batched-loop tests: fly flights both ways and compare them bitwise."""

from __future__ import annotations

import hashlib
import json

import numpy as np

from decm_mj.experiments.batch_flights import TIMING_FIELDS
from decm_mj.fileio import json_default
from decm_mj.simulation.rollout import ROLLOUT_FIELDS


def _plain(summary: dict) -> dict:
    return json.loads(json.dumps(summary, default=json_default))


def differences(run, batched, ignore: tuple[str, ...] = ()) -> list[str]:
    """What differs between a run_flight result and a batched one: the rollout arrays
    (bitwise: dtype, shape and bytes, nan where nan), the geodesic samples and every summary
    field but the timing fields (and ``ignore``). Empty when they are the same flight."""
    out = []
    for name in ROLLOUT_FIELDS:
        a, b = getattr(run.rollout, name), getattr(batched.rollout, name)
        if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
            out.append(f"array {name}")
    ga, gb = run.rollout.geodesic, batched.rollout.geodesic
    if (ga is None) != (gb is None) or (ga is not None and ga.tobytes() != gb.tobytes()):
        out.append("array geodesic")
    sa, sb = _plain(run.summary), _plain(batched.summary)
    skip = set(TIMING_FIELDS) | set(ignore)
    for key in sorted(set(sa) | set(sb)):
        if key not in skip and sa.get(key) != sb.get(key):
            out.append(f"summary {key}: {str(sa.get(key))[:120]} != {str(sb.get(key))[:120]}")
    if run.error is not None or batched.error is not None:
        if repr(run.error) != repr(batched.error):
            out.append(f"error {run.error!r} != {batched.error!r}")
    return out


def rollout_hashes(rollout) -> dict[str, str]:
    """SHA-256 of each array of a rollout as rollout.npz stores it (the hashes of
    benchmarks/reference_flights.py)."""
    out = {}
    for name, a in rollout.arrays().items():
        a = np.ascontiguousarray(a)
        h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
        out[name] = h.hexdigest()
    return out
