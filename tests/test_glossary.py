"""The glossary of docs/run-contract.md covers every field of summary.json (nested ones as
``parent.child``), and the file states each quantity once with null where it does not
apply."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from decm_mj import cli

ROOT = Path(__file__).resolve().parent.parent
CONTRACT = ROOT / "docs" / "run-contract.md"


def glossary_names() -> set[str]:
    """Every backticked name in the first column of the summary.json tables."""
    text = CONTRACT.read_text()
    section = text[text.index("## summary.json"):text.index("## rollout.npz")]
    names: set[str] = set()
    for line in section.splitlines():
        if line.startswith("| `"):
            first_cell = line.split("|")[1]
            names.update(re.findall(r"`([^`]+)`", first_cell))
    return names


#: tables whose keys are a plugin factory's own options (one glossary row each)
OPTION_TABLES = ("controller_options", "disturbance_options")


def leaf_keys(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        if isinstance(v, dict) and v and prefix + k not in OPTION_TABLES:
            out |= leaf_keys(v, f"{prefix}{k}.")
        else:
            out.add(prefix + k)
    return out


@pytest.fixture(scope="module")
def summaries(tmp_path_factory):
    found = {}
    for controller in ("de-ccm", "ccm", "lqr"):
        out = tmp_path_factory.mktemp(controller)
        code = cli.main(["run", "--controller", controller, "--duration", "0.05", "--quiet",
                         "--out", str(out)])
        assert code in (0, 1)
        found[controller] = json.loads((out / "summary.json").read_text())
    # a predictor's flight long enough to check spans: the prediction and sampled-data
    # diagnostics are written
    out = tmp_path_factory.mktemp("predictor")
    code = cli.main(["run", "--law", "cancel", "--delay-ms", "10", "--predictor", "model",
                     "--duration", "0.6", "--quiet", "--no-recording", "--out", str(out)])
    assert code in (0, 1)
    found["predictor"] = json.loads((out / "summary.json").read_text())
    # a supervised flight that switches: a 20 N push at 0.02 s takes it to the recovery
    out = tmp_path_factory.mktemp("supervised")
    code = cli.main(["run", "--law", "cancel", "--supervisor", "on", "--disturbance", "push",
                     "--disturbance-option", "time=0.02", "--disturbance-option",
                     "magnitude=20", "--duration", "0.1", "--quiet", "--no-recording",
                     "--out", str(out)])
    assert code in (0, 1)
    found["supervised"] = json.loads((out / "summary.json").read_text())
    assert found["supervised"]["supervisor"]["switches"]
    return found


def test_every_summary_field_is_in_the_glossary(summaries):
    names = glossary_names()
    for controller, summary in summaries.items():
        missing = sorted(leaf_keys(summary) - names)
        assert not missing, f"{controller}: fields without a glossary row: {missing}"


def test_the_glossary_lists_no_field_that_is_never_written(summaries):
    written = set().union(*(leaf_keys(s) for s in summaries.values()))
    # written only by some controllers or backends (the glossary says when)
    conditional = {"adaptive_theta_final", "certificate.samples_error"}
    assert not sorted(glossary_names() - written - conditional)


def test_not_applicable_quantities_are_null(summaries):
    ccm, lqr, de = summaries["ccm"], summaries["lqr"], summaries["de-ccm"]
    assert ccm["eeb_violations"] is None and ccm["eeb"] is None
    assert ccm["estimator_dt"] is None and de["estimator_dt"] == pytest.approx(0.002)
    assert isinstance(de["eeb_violations"], int) and de["eeb"] == pytest.approx(0.1)
    assert lqr["geodesic_failures"] is None and lqr["rre_violations"] is None
    for s in summaries.values():  # 0.05 s: no sample after the first second
        assert s["max_position_error_after_1s_m"] is None
        assert s["max_position_error_after_4s_m"] is None
    assert ccm["predictor"] == "none" and ccm["assumed_delay_ms"] is None
    assert lqr["predictor"] is None


def test_each_quantity_is_stated_once(summaries):
    s = summaries["de-ccm"]
    assert s["schema_version"] == 4 and next(iter(s)) == "schema_version"
    assert "settings" not in s and "start_noise" not in s and "max_position_error_m" not in s
    assert "git_commit" not in s and "package_version" not in s  # in provenance only
    # no quantity both at the top level and inside a block (coordinate names such as
    # arena.p_x and certificate.slack.p_x name different quantities, and so does
    # certificate.reason, the certificate's sentence, beside reason, how the flight ended)
    top = {k for k in s if not isinstance(s[k], dict)}
    nested = {k.split(".")[1] for k in leaf_keys(s) if "." in k}
    assert not (top & nested) - {"reason"}, sorted(top & nested)


def test_the_changelog_records_the_renamed_fields():
    text = (ROOT / "CHANGELOG.md").read_text()
    for name in ("max_position_error_after_1s_m", "start_noise_m", "schema_version",
                 "interrupted", "--overwrite", "--to-package", "hot_path_warmup_s"):
        assert name in text, name
