"""The certificate on the shipped tasks' full flights: what a researcher reads first.

The `cancel` law keeps Theorem 1's conclusion on tasks 1-3 (its decay is exact to the
sample-and-hold error); the paper's min-norm law switches at the sample rate where the
disturbance estimate is large, and its violations are explained by the RRE condition failing
at the end of the hold interval, not left unexplained. Each flight is the task's planned
duration at the default settings (about 2 s of compute each once the plan cache is warm).
"""

from __future__ import annotations

import json

import pytest

from decm_mj import cli

TASKS = ("task1", "task2", "task3")


def _certificate(tmp_path, task: str, law: str) -> dict:
    out = tmp_path / f"{task}-{law}"
    assert cli.main(["run", "--task", task, "--law", law, "--no-recording", "--quiet",
                     "--out", str(out)]) == 0
    return json.loads((out / "summary.json").read_text())["certificate"]


@pytest.mark.parametrize("task", TASKS)
def test_the_cancel_law_holds_the_certificate(tmp_path, task):
    c = _certificate(tmp_path, task, "cancel")
    assert c["held"] is True and c["reason_code"] == "held", c["reason"]
    assert "held" in c["reason"]
    assert c["conclusion"]["ratio_max"] <= 1.0
    assert c["conclusion"]["first_violation_s"] is None


@pytest.mark.parametrize("task", TASKS)
def test_the_papers_law_is_violated_and_the_violation_explained(tmp_path, task):
    c = _certificate(tmp_path, task, "min-norm")
    assert c["held"] is False and c["reason_code"] == "conclusion_violated", c["reason"]
    assert 2.0 <= c["conclusion"]["first_violation_s"] <= 5.0
    assert "end of the hold interval" in c["reason"] and "unexplained" not in c["reason"]
    k = c["conclusion"]
    assert k["violation_episodes"] and k["unexplained_episodes"] == 0
    assert all("end_of_hold" in e["explained_by"] for e in k["violation_episodes"])
