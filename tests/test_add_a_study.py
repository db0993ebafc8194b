"""Adding a study is one new module and one line in the registry (docs/architecture.md, *Add
a study*): a toy study of one short flight, one claim, one figure and one table, written as
a user would write it, registered by its line and run by ``decm-mj paper``'s command."""

from __future__ import annotations

import json
import textwrap

TOY = '''
"""A toy study: LQR hovers at task 1's start for a moment; it flies as long as asked."""

from dataclasses import dataclass

from decm_mj.experiments.paper.evidence import need, select
from decm_mj.experiments.paper.figures import FigureSpec, elapsed
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.experiments.paper.tables import RUN_COLUMNS, make_table, setting_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.recording.figures import Panel, Series, time_series_figure


@dataclass(frozen=True)
class ToyParams:
    duration: float = 0.04  # s


def toy_flights(p: ToyParams, earlier=()):
    yield "toy/lqr", RunSettings(controller="lqr", duration=p.duration)


def _flies_as_long_as_asked(records, *, tolerance_s):
    r = need(records, "toy", controller="lqr")
    asked = r.settings["duration"]
    return Evidence([abs(r.value("duration_s") - asked) <= tolerance_s],
                    f"asked {asked} s, flew {r.value('duration_s')} s", [r.name])


def fig_toy(out, records, store, rate):
    ro = store.get(need(records, "toy", controller="lqr"))
    return time_series_figure(out, [Panel("height", "p_z [m]",
                                          (Series("p_z", elapsed(ro), ro.x[:, 1]),))])


def toy_table(records):
    return make_table("toy", "The toy flight", select(records, "toy"),
                      [("controller", setting_of("controller"), None), *RUN_COLUMNS])


STUDY = Study(
    "toy", "A toy study", toy_flights, full=ToyParams(), quick=ToyParams(),
    claims=(Claim("X1", "toy-flies-as-asked", "LQR flies as long as asked", "this test",
                  "|duration - asked| <= {tolerance_s:g} s", _flies_as_long_as_asked,
                  {"tolerance_s": 0.002}),),
    figures=(FigureSpec("toy.png", "The toy flight's height", "none", fig_toy),),
    tables=(toy_table,),
)
'''


def test_a_toy_study_is_one_module_and_one_registry_line(tmp_path, monkeypatch, capsys):
    from decm_mj.commands.paper import paper_command
    from decm_mj.experiments.paper.config import suite_config
    from decm_mj.experiments.paper.studies import STUDY_MODULES, registry

    package = tmp_path / "my_studies"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "toy.py").write_text(textwrap.dedent(TOY))
    monkeypatch.syspath_prepend(str(tmp_path))
    studies = registry((*STUDY_MODULES, "my_studies.toy"))  # the one registry line
    assert list(studies)[-1] == "toy" and len(studies) == len(STUDY_MODULES) + 1
    config = suite_config("toy", registry(("my_studies.toy",)), quick=True)
    out = tmp_path / "results"
    assert paper_command(out, config=config, jobs=1, progress=False, studies=studies) == 0
    claims = {c["claim_id"]: c for c in json.loads((out / "claims.json").read_text())}
    assert claims["X1"]["outcome"] == "reproduced", claims["X1"]
    assert (out / "figures" / "toy.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "tables" / "toy.csv").read_text().startswith("controller,status")
    readme = (out / "README.md").read_text()
    assert "X1" in readme and "toy.png" in readme and "The toy flight" in readme
    names = json.loads((out / "names.json").read_text())
    assert list(names) == ["toy/lqr"]
    capsys.readouterr()


def test_a_module_without_a_study_is_refused(tmp_path, monkeypatch):
    import pytest

    from decm_mj.experiments.paper.studies import registry

    package = tmp_path / "other_studies"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "empty.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"study module other_studies\.empty defines no STUDY"):
        registry(("tracking", "other_studies.empty"))
