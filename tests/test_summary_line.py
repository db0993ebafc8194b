"""The first line ``decm-mj run`` prints reads as the flight's verdict, in the documented
format (docs/run-contract.md, *What the terminal shows*)."""

from __future__ import annotations

import re

import pytest

from decm_mj.commands.summary_line import detail_lines, length, share, summary_line

#: status, task, controller[/law], final, after 4 s, J, certificate, [recovered]
LINE = re.compile(r"^(?P<status>\w+)  (?P<task>\S+)  (?P<controller>[\w.:-]+(/[\w-]+)?)  "
                  r"final (?P<final>n/a|[\d.]+ (mm|m))  "
                  r"after 4 s (?P<after>n/a|[\d.]+ (mm|m))  J (?P<J>n/a|\d+\.\d)  "
                  r"certificate (?P<cert>[a-z_/]+)(?P<rec>  recovered|  under recovery)?$")


def summary(**kw):
    base = {"status": "ok", "task": "task1", "controller": "de-ccm", "law": "cancel",
            "final_position_error_m": 0.000177, "max_position_error_after_4s_m": 0.0473,
            "cost_J": 187.394, "certificate": {"held": True, "reason_code": "held",
                                               "reason": "held: ...",
                                               "applicable_fraction": 0.9986}}
    base.update(kw)
    return base


def test_a_held_flight_reads_as_its_verdict():
    line = summary_line(summary())
    assert line == ("ok  task1  de-ccm/cancel  final 0.177 mm  after 4 s 47.3 mm  J 187.4  "
                    "certificate held")
    assert LINE.match(line)


@pytest.mark.parametrize("kw,cert", [
    ({"certificate": {"held": False, "reason_code": "conclusion_violated"}},
     "conclusion_violated"),
    ({"certificate": {"held": None, "reason_code": "unmodelled_delay"}}, "unmodelled_delay"),
    ({"controller": "lqr", "law": None, "certificate": {"held": None, "reason_code": "no_rate"},
      "status": "crashed", "final_position_error_m": 0.968,
      "max_position_error_after_4s_m": 1.87}, "no_rate"),
    ({"max_position_error_after_4s_m": None, "cost_J": None}, "held"),
])
def test_every_verdict_fits_the_format(kw, cert):
    m = LINE.match(summary_line(summary(**kw)))
    assert m is not None and m["cert"] == cert


def _block(takeovers, handbacks, recovering):
    """A ``supervisor`` block's fields the line reads (docs/run-contract.md)."""
    return {"supervisor": {"mode": "on", "takeovers": takeovers, "handbacks": handbacks,
                           "under_recovery_at_end": recovering,
                           "recovered": None if not takeovers else
                           bool(handbacks and not recovering)}}


def test_recovered_ends_the_line_when_the_supervisor_handed_back():
    line = summary_line(summary(**_block(1, 1, False)))
    assert line.endswith("certificate held  recovered") and LINE.match(line)["rec"]


def test_under_recovery_ends_the_line_when_the_recovery_flew_last():
    for kw in (_block(1, 0, True), _block(2, 1, True)):
        line = summary_line(summary(**kw))
        assert line.endswith("certificate held  under recovery") and LINE.match(line)["rec"]


@pytest.mark.parametrize("block", [_block(0, 0, False)["supervisor"], {"mode": "off"}, None])
def test_nothing_ends_the_line_without_a_takeover(block):
    line = summary_line(summary(supervisor=block))
    assert line.endswith("certificate held") and LINE.match(line)["rec"] is None


def test_units_and_precision():
    assert length(0.000177) == "0.177 mm" and length(0.0473) == "47.3 mm"
    assert length(0.5) == "500 mm" and length(1.19214) == "1.19 m" and length(12.3) == "12.3 m"
    assert length(None) == "n/a" and length(float("nan")) == "n/a"
    assert share(0.9986) == "99.9 %" and share(1.0) == "100 %"
    lines = detail_lines(summary(min_clearance_m=0.1966, status="crashed", reason="hit"))
    assert "  min clearance            197 mm" in lines
    assert any("hypotheses held on 99.9 % of the samples" in line for line in lines)
    assert lines[-1].strip() == "reason                   hit"


def test_decm_mj_run_prints_it_first(tmp_path, capsys):
    from decm_mj import cli

    code = cli.main(["run", "--duration", "0.2", "--quiet", "--no-recording", "--out",
                     str(tmp_path / "f")])
    first = capsys.readouterr().out.splitlines()[0]
    assert code == 0 and LINE.match(first), first
