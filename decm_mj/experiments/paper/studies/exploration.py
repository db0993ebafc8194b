"""The safe-exploration flights (paper sec. V-B, fig:safe_explore, claim P16).
"""

from __future__ import annotations

from dataclasses import dataclass

from decm_mj.experiments.paper.evidence import MissingRuns, fmt, has_collided, select, status_text
from decm_mj.experiments.paper.figures import FigureSpec, colors
from decm_mj.experiments.paper.records import FLOWN
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.experiments.paper.tables import RUN_COLUMNS, make_table, setting_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.params import EXPLORATION_TASKS
from decm_mj.recording.figures import PathPanel, PathSeries, paths_figure


@dataclass(frozen=True)
class ExplorationParams:
    """The exploration flights of ``tasks`` (DE-CCM, no learning, the plan's horizon)."""

    tasks: tuple[str, ...] = tuple(t.name for t in EXPLORATION_TASKS)



def exploration_flights(p: ExplorationParams, earlier=()):
    for task in p.tasks:
        yield f"exploration/{task}", RunSettings(task=task)



def _p16(records):
    runs = [r for r in select(records, "exploration") if r.status in FLOWN]
    missing = [f"{r.name} ({r.status})" for r in select(records, "exploration",
                                                         include_skipped=True)
               if r.status not in FLOWN]
    if not runs:
        raise MissingRuns("no exploration runs")
    checks = [r.status == "ok" and not has_collided(r) for r in runs]
    text = "; ".join(f"{r.settings['task']}: {status_text(r)}, min clearance "
                     f"{fmt(r.value('min_clearance_m'), 'mm')}, final "
                     f"{fmt(r.value('final_position_error_m'), 'mm')}" for r in runs)
    return Evidence(checks, text, [r.name for r in runs], missing)



def fig_safe_explore(out, records, store, rate):
    paths = []
    for i, r in enumerate(sorted(select(records, "exploration"), key=lambda r: r.name)):
        ro = store.get(r)
        if ro is None:
            continue
        c = colors(9)[i % 9]
        paths.append(PathSeries(f"{r.settings['task']} planned", ro.x_ref[:, :2], True, c))
        paths.append(PathSeries(f"{r.settings['task']}", ro.x[:, :2], False, c,
                                r.status == "failed"))
    if not paths:
        return None
    return paths_figure(out, [PathPanel("nine exploration flights, DE-CCM, no learning",
                                        tuple(paths))],
                        title="Safe exploration (fig:safe_explore)")



def exploration_table(records):
    rs = sorted(select(records, "exploration"), key=lambda r: r.name)
    return make_table("exploration", "Safe exploration flights (fig:safe_explore)", rs, [
        ("task", setting_of("task"), None), *RUN_COLUMNS])



STUDY = Study(
    "exploration", "Safe exploration flights (fig:safe_explore)", exploration_flights,
    full=ExplorationParams(), quick=None, tags=("paper",),
    claims=(
        Claim("P16", "safe-exploration",
              "DE-CCM explores safely: the nine exploration flights end without collision",
              "sec. V-B, fig:safe_explore", "each flight: status ok, no collision", _p16),
    ),
    figures=(FigureSpec("safe_explore.png", "The nine exploration flights", "fig:safe_explore",
                        fig_safe_explore),),
    tables=(exploration_table,),
)
