"""Shared timing helper of the benchmark scripts (imported as a sibling module)."""

from __future__ import annotations

import time

import numpy as np


def per_call_us(fn, batches: int = 4000, batch: int = 25, warmup: int = 200):
    """Median and p99 over ``batches`` of the time per call of ``fn()`` in microseconds; a
    batch is ``batch`` calls (amortizes the timer)."""
    for _ in range(warmup):
        fn()
    per = np.empty(batches)
    for i in range(batches):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        per[i] = (time.perf_counter() - t0) / batch * 1e6
    return float(np.median(per)), float(np.percentile(per, 99))
