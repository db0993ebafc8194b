"""Acceptance flights of predictor feedback (slow: six full flights, about 30 s of work each
with the recordings off).

``--law cancel --predictor model`` with a 30 ms and a 10 ms input delay on tasks 1-3 at the
defaults (body margin, no filter): status ok, no contact, the largest position error after
4 s at most 0.08 m and the final error at most 10 mm, both computed here from rollout.npz
(the position error against the present reference x*(t), which the rollout logs).
"""

import json

import numpy as np
import pytest

from decm_mj.experiments.flight_files import run_and_write
from decm_mj.experiments.settings import RunSettings

SETTLED_AFTER_S = 4.0
MAX_SETTLED_ERROR_M = 0.08
MAX_FINAL_ERROR_M = 0.010


@pytest.mark.slow
@pytest.mark.parametrize("delay_ms", [30.0, 10.0])
@pytest.mark.parametrize("task", ["task1", "task2", "task3"])
def test_cancel_with_the_predictor_flies_the_delayed_tasks(tmp_path, task, delay_ms):
    settings = RunSettings(task=task, law="cancel", predictor="model", delay_ms=delay_ms)
    run_and_write(settings, tmp_path, recording=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    with np.load(tmp_path / "rollout.npz") as z:
        t, x, x_ref = z["t"], z["x"], z["x_ref"]
    error = np.hypot(x[:, 0] - x_ref[:, 0], x[:, 1] - x_ref[:, 1])
    settled = t - t[0] >= SETTLED_AFTER_S - 1e-9
    assert summary["status"] == "ok", summary["reason"]
    assert not summary["collided"] and summary["contact_samples"] == 0
    assert settled.any()
    assert error[settled].max() <= MAX_SETTLED_ERROR_M
    assert error[-1] <= MAX_FINAL_ERROR_M
    # the summary's field is the same quantity over all control samples (>= the logged ones)
    assert summary["max_position_error_after_4s_m"] >= error[settled].max() - 1e-12
    assert summary["predictor"] == "model" and summary["assumed_delay_ms"] == delay_ms
