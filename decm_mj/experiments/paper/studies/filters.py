"""The filter ablation with a 10 ms delay (appendix, fig:filters, claims P13, P14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

from decm_mj.experiments.paper.evidence import (
    MissingRuns,
    fmt,
    kf_text,
    kf_value,
    robustness_key,
    robustness_text,
    select,
    spearman,
    status_text,
)
from decm_mj.experiments.paper.figures import (
    FigureSpec,
    colors,
    elapsed,
    energy_panels,
    failed_at,
    zoom_panel,
)
from decm_mj.experiments.paper.records import FLOWN, TRANSIENT_S, RunRecord
from decm_mj.experiments.paper.study import Claim, Evidence, Study
from decm_mj.experiments.paper.tables import cell, make_table, mm, setting_of, value_of
from decm_mj.experiments.settings import RunSettings
from decm_mj.recording.figures import Panel, Series, time_series_figure


def kf_label(r: RunRecord) -> str:
    return kf_text(r.settings.get("filter_kf"))



def kf_name(kf: float | None) -> str:
    """The k_f part of a filter run's directory name ("30", "none")."""
    return "none" if kf is None else f"{kf:g}"



@dataclass(frozen=True)
class FilterParams:
    """DE-CCM, task 1, no learning, with ``delay_ms`` (ms) and each k_f of ``kfs`` (rad/s;
    None = no filter); ``duration`` in s (None: the plan's)."""

    kfs: tuple[float | None, ...] = (1.0, 5.0, 10.0, 30.0, 50.0, 100.0, 200.0, None)
    delay_ms: float = 10.0
    duration: float | None = None



def filter_flights(p: FilterParams, earlier=()):
    for kf in p.kfs:
        yield (f"filter/{p.delay_ms:g}ms-kf-{kf_name(kf)}",
               RunSettings(task="task1", delay_ms=p.delay_ms, filter_kf=kf,
                           duration=p.duration))



def filter_runs(records, delay_ms: float, group: str):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms)
            if r.status in FLOWN]
    return sorted(runs, key=kf_value)



def _p13(records, *, rho_min):
    runs = filter_runs(records, 10.0, "filter")
    if len(runs) < 3:
        raise MissingRuns(f"filter study: {len(runs)} usable runs, need >= 3")
    kfs = [min(kf_value(r), 1e9) for r in runs]
    # rank of robustness: completed runs by mean energy, then failed runs by failure time
    order = sorted(range(len(runs)), key=lambda i: robustness_key(runs[i]))
    badness = [0.0] * len(runs)
    for rank, i in enumerate(order):
        badness[i] = float(rank)
    rho = spearman(kfs, badness)
    outcome = "not checked" if math.isnan(rho) else (
        "reproduced" if rho > rho_min else
        "partly reproduced" if rho > 0 else "not reproduced")
    text = (f"Spearman rho(k_f, worse robustness) = {fmt(rho)}; " +
            "; ".join(f"{kf_label(r)}: {robustness_text(r)}" for r in runs))
    return Evidence([outcome == "reproduced"], text, [r.name for r in runs], outcome=outcome)



def _p14(records):
    runs = filter_runs(records, 10.0, "filter")
    by_kf = {kf_value(r): r for r in runs}
    targets = [by_kf.get(200.0), by_kf.get(math.inf)]
    if any(t is None for t in targets):
        raise MissingRuns("filter study: needs k_f = 200 and no filter with a 10 ms delay")
    low = [r for k, r in by_kf.items() if k <= 100.0]
    checks = [t.status == "failed" for t in targets] + [r.status == "ok" for r in low]
    text = "; ".join(f"{kf_label(r)}: {status_text(r)}" for r in runs)
    return Evidence(checks, text, [r.name for r in runs])



def fig_filters(out, records, store, rate, delay_ms: float = 10.0, group: str = "filter"):
    runs = [r for r in select(records, group, task="task1", controller="de-ccm",
                              learning="none", delay_ms=delay_ms) if r.status in FLOWN]
    runs.sort(key=lambda r: math.inf if r.settings["filter_kf"] is None
              else r.settings["filter_kf"])
    energy, u1, t_end = [], [], 0.0
    cmap = colors(len(runs))
    for r, c in zip(runs, cmap, strict=True):
        ro = store.get(r)
        if ro is None:
            continue
        t = elapsed(ro)
        t_end = max(t_end, float(t[-1]))
        label = kf_text(r.settings["filter_kf"])
        energy.append(Series(label, t, ro.energy, {"color": c}, failed_at(r)))
        u1.append(Series(label, t, ro.u_cmd[:, 0], {"color": c, "lw": 0.7}, failed_at(r)))
    if not energy:
        return None
    panels = [
        *energy_panels(f"Riemann energy, {delay_ms:g} ms delay", energy, t_end),
        Panel("commanded u_1", "u_1 [N]", tuple(u1)),
        zoom_panel("commanded u_1", "u_1 [N]", u1, t_end)]
    return time_series_figure(out, panels, ncols=2, title=f"DE-CCM with filters, "
                              f"{delay_ms:g} ms delay, no learning (fig:filters); x = failed")



def filter_table(records, group, title):
    rs = sorted(select(records, group, task="task1", controller="de-ccm", learning="none"),
                key=lambda r: (r.settings["delay_ms"], math.inf if r.settings["filter_kf"] is None
                               else r.settings["filter_kf"]))
    return make_table(group, title, rs, [
        ("delay [ms]", setting_of("delay_ms"), None),
        ("k_f [rad/s]", lambda r: r.settings["filter_kf"] or "none", None),
        ("status", status_text, None), ("energy peak", value_of("energy_peak"), None),
        ("energy mean", value_of("energy_mean"), None),
        (f"mean after {TRANSIENT_S:g} s", value_of("energy_after_transient_mean"), None),
        (f"std(u1 - u2) after {TRANSIENT_S:g} s [N]", value_of("u_diff_std_after_transient_N"),
         None),
        ("cost J", value_of("cost_J"), lambda v: cell(v, "{:.1f}")),
        ("final err [mm]", value_of("final_position_error_m"), mm),
        ("collided", value_of("collided"), None)])



STUDY = Study(
    "filter", "Filter ablation, 10 ms delay (fig:filters)", filter_flights,
    full=FilterParams(), quick=FilterParams(kfs=(30.0, 200.0, None), duration=4.0),
    tags=("paper",),
    # without a filter the 10 ms delay diverges (appendix, fig:filters)
    quick_statuses=(("filter/10ms-kf-none", "crashed"),),
    claims=(
        Claim("P13", "filter-protection-falls-with-kf",
              "The low-pass filter's protection against a 10 ms delay decreases as k_f "
              "increases", "appendix, fig:filters",
              "Spearman correlation of k_f (no filter = infinity) with the robustness rank > "
              "{rho_min:g} (> 0: partly)", _p13, {"rho_min": 0.7},
              quick_outcome="reproduced"),
        # quick: k_f = 200 flies the 4 s (docs/findings.md, "Not reproduced: input delay")
        Claim("P14", "high-kf-diverges",
              "With a 10 ms delay, k_f = 200 and no filter diverge (smaller k_f do not)",
              "appendix, fig:filters",
              "k_f = 200 and no filter end with status failed; every k_f <= 100 runs to the "
              "end", _p14, quick_outcome="partly reproduced"),
    ),
    figures=(FigureSpec("filters.png", "Energy and u_1 of DE-CCM per filter bandwidth, 10 ms "
                        "delay", "fig:filters (appendix)", fig_filters),),
    tables=(partial(filter_table, group="filter",
                    title="Filter ablation, 10 ms delay (fig:filters)"),),
)
