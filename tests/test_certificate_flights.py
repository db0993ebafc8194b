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


def test_a_flight_that_ends_early_is_not_called_held(tmp_path):
    """A 20 N push toward open space (task 1, cancel, no supervisor) drives W out of positive
    definiteness during the push: the flight ends controller_failed. Every sample before the
    push was within the certified decay, but the flight was not flown to its horizon, so the
    certificate is not ``held``: null, ``ended_early``, with what the flown samples showed."""
    out = tmp_path / "push"
    cli.main(["run", "--task", "task1", "--law", "cancel", "--duration", "14",
              "--disturbance", "push", "--disturbance-option", "time=3.0",
              "--disturbance-option", "duration=0.2", "--disturbance-option", "magnitude=20.0",
              "--disturbance-option", "angle_deg=180.0", "--no-recording", "--quiet",
              "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "controller_failed", summary["reason"]
    c = summary["certificate"]
    assert c["held"] is None and c["reason_code"] == "ended_early", c["reason"]
    assert "controller_failed" in c["reason"] and "before that, held" in c["reason"]
    assert c["conclusion"]["first_violation_s"] is None  # the flown samples were within


def test_ended_early_changes_only_a_held_block_of_a_flight_that_did_not_end_ok():
    from decm_mj.simulation.certificate import REASON_CODES, ended_early

    def block(held):
        return {"held": held, "reason_code": "x", "reason": "r"}

    assert ended_early(block(True), "ok", 10.0) == block(True)
    assert ended_early(block(False), "crashed", 3.0) == block(False)
    assert ended_early(block(None), "controller_failed", 3.0) == block(None)
    b = ended_early(block(True), "crashed", 3.25)
    assert b["held"] is None and b["reason_code"] == "ended_early" in REASON_CODES
    assert "crashed at t = 3.25 s" in b["reason"] and b["reason"].endswith("r")
