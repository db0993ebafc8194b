"""The filter sweep without input delay (appendix, text; claim P15).
"""

from __future__ import annotations

import math
from functools import partial

from decm_mj.experiments.paper.evidence import MissingRuns, fmt, status_text, tracks
from decm_mj.experiments.paper.figures import FigureSpec
from decm_mj.experiments.paper.studies.filters import (
    FilterParams,
    fig_filters,
    filter_flights,
    filter_runs,
    filter_table,
    kf_label,
)
from decm_mj.experiments.paper.study import Claim, Evidence, Study


def _p15(records, *, spread_max):
    runs = filter_runs(records, 0.0, "filter-nodelay")
    if len(runs) < 2:
        raise MissingRuns(f"filter study without delay: {len(runs)} usable runs, need >= 2")
    costs = [r.value("cost_J") for r in runs]
    spread = (max(costs) - min(costs)) / min(costs) if all(c is not None for c in costs) \
        else math.inf
    ok = all(tracks(r) for r in runs) and spread < spread_max
    text = (f"relative spread of J {fmt(spread)}; " + "; ".join(
        f"{kf_label(r)}: J {fmt(r.value('cost_J'))}, final "
        f"{fmt(r.value('final_position_error_m'), 'mm')} ({status_text(r)})" for r in runs))
    return Evidence([ok], text, [r.name for r in runs])



def fig_filters_nodelay(out, records, store, rate):
    return fig_filters(out, records, store, rate, delay_ms=0.0, group="filter-nodelay")



STUDY = Study(
    "filter-nodelay", "Filter sweep without delay", filter_flights,
    full=FilterParams(kfs=(1.0, 30.0, 200.0, None), delay_ms=0.0), quick=None,
    tags=("paper",),
    claims=(
        Claim("P15", "filter-no-difference-without-delay",
              "Without input delay the filter bandwidth makes little difference",
              "appendix (text)",
              "all runs track and the relative spread of J is < {spread_max:g}", _p15,
              {"spread_max": 0.02}),
    ),
    figures=(FigureSpec("filters_nodelay.png", "The filter sweep without input delay",
                        "appendix (text)", fig_filters_nodelay),),
    tables=(partial(filter_table, group="filter-nodelay", title="Filter sweep without delay"),),
)
