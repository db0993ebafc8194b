"""The push campaign's tables and figure (docs/reliability.md, *Pushes and runtime
assurance*) from its results (``campaigns/push-recovery.toml``, ``push-baseline.toml``):

    python campaigns/push_report.py --root results/push-recovery --root results/push-baseline \
        [--figure docs/push_recovery.png]
    python campaigns/push_report.py --acceptance-figure docs/runtime_assurance.png

prints Markdown, one column per setting flown (the second flies the acceptance push with
and without the supervisor and draws it). Each push is split by the point-mass braking bound
(:mod:`decm_mj.dynamics.braking`): the state at the push's end is the task's reference at
that time plus the push's impulse acting unopposed (the same for every setting), and the
push is *recoverable* when the straight-line stopping distance at the tilt limit is at most
the distance along the velocity to the nearest obstacle (grown by the vehicle's reach) or
the arena's edge. While the campaign runs, the finished flights' row.json files are read.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter, defaultdict
from functools import cache
from pathlib import Path

import numpy as np

from decm_mj.dynamics.braking import push_end_state, recoverable
from decm_mj.experiments.store.table import read_table
from decm_mj.recording.styles import color_of

SETTINGS = (("cancel", "off"), ("cancel", "on"), ("min-norm", "off"), ("min-norm", "on"))
LABELS = {("cancel", "off"): "cancel", ("cancel", "on"): "cancel + supervisor",
          ("min-norm", "off"): "min-norm", ("min-norm", "on"): "min-norm + supervisor"}
VERDICTS = ("ok", "crashed", "controller_failed")


def rows_of(root: Path) -> list[dict]:
    """The campaign's rows; the supervisor's columns as ``supervisor.*`` (a table flown
    before the block was named ``supervisor`` has them as ``runtime_assurance.*``)."""
    if (root / "results.parquet").exists():
        rows = read_table(root).to_pylist()
    else:
        rows = [json.loads(p.read_text()) for p in sorted(root.glob("runs/*/row.json"))]
    old = "runtime_assurance."
    return [{("supervisor." + k[len(old):] if k.startswith(old) else k): v
             for k, v in r.items()} for r in rows]


@cache
def _task(task: str):
    """(reference, obstacles, arena) of a task's flight (the cached plan)."""
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings

    flight = resolve(RunSettings(task=task))
    reference = flight.plan_request.make().reference
    return reference, tuple(flight.task.obstacles), tuple(flight.task.arena)


def bound(task: str, time: float, duration: float, magnitude: float, angle_deg: float
          ) -> tuple[bool, float, float]:
    """(recoverable, stopping distance m, free distance m) of one push."""
    reference, obstacles, arena = _task(task)
    x = np.asarray(reference.sample(np.array([time + duration]))[0][0], dtype=float)
    c, s = math.cos(x[2]), math.sin(x[2])
    velocity = np.array([x[3] * c - x[4] * s, x[3] * s + x[4] * c])  # world frame
    a = math.radians(angle_deg)
    force = magnitude * np.array([math.cos(a), math.sin(a)])
    p, v = push_end_state(x[:2], velocity, force, duration)
    return recoverable(p, v, obstacles, arena)


def _push(r: dict) -> tuple:
    return (r["task"], r["disturbance_options.time"], r["disturbance_options.duration"],
            r["disturbance_options.magnitude"], r["disturbance_options.angle_deg"])


def _cell(counts: Counter) -> str:
    n = sum(counts.values())
    if not n:
        return "-"
    parts = [f"{counts[v]}" for v in VERDICTS]
    other = n - sum(counts[v] for v in VERDICTS)
    return " / ".join(parts) + (f" (+{other})" if other else "")


def flown_settings(rows: list[dict]) -> list[tuple[str, str]]:
    """The (law, supervisor) settings of SETTINGS that the rows fly, in its order."""
    found = {(r["law"], r["supervisor"]) for r in rows}
    return [s for s in SETTINGS if s in found]


def table(rows: list[dict], key: str, values, split: bool | None) -> list[str]:
    """Markdown: one row per value of ``key`` (magnitude or angle), one column per setting
    flown, cells ok / crashed / controller_failed; ``split`` keeps the recoverable (True) or
    the unrecoverable (False) pushes, None all."""
    settings = flown_settings(rows)
    head = [f"| {key} | pushes | " + " | ".join(LABELS[s] for s in settings) + " |",
            "|---" * (2 + len(settings)) + "|"]
    out = []
    for value in values:
        cells, pushes = [], set()
        for setting in settings:
            counts = Counter()
            for r in rows:
                if (r["law"], r["supervisor"]) != setting or r[key] != value:
                    continue
                if split is not None and r["recoverable"] != split:
                    continue
                counts[r["status"]] += 1
                pushes.add(_push(r))
            cells.append(_cell(counts))
        out.append(f"| {value:g} | {len(pushes)} | " + " | ".join(cells) + " |")
    return head + out


def _label(rows: list[dict], setting: tuple[str, str]) -> str:
    """The setting's label and, when the settings fly different tasks, its tasks."""
    tasks = {s: sorted({r["task"] for r in rows if (r["law"], r["supervisor"]) == s})
             for s in flown_settings(rows)}
    if len({tuple(t) for t in tasks.values()}) <= 1:
        return LABELS[setting]
    return f"{LABELS[setting]} ({', '.join(tasks[setting])})"


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mags = sorted({r["disturbance_options.magnitude"] for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    for ax, split, title in ((axes[0], True, "recoverable pushes (braking bound)"),
                             (axes[1], None, "all pushes")):
        for setting in flown_settings(rows):
            xs, ys = [], []
            for m in mags:
                sel = [r for r in rows if (r["law"], r["supervisor"]) == setting
                       and r["disturbance_options.magnitude"] == m
                       and (split is None or r["recoverable"] == split)]
                if sel:
                    xs.append(m)
                    ys.append(100.0 * sum(r["status"] == "ok" for r in sel) / len(sel))
            k = SETTINGS.index(setting)  # equal curves stay visible: marker and width differ
            ax.plot(xs, ys, "-" if setting[1] == "on" else "--", color=color_of(setting[0]),
                    marker="osD^"[k], ms=9 - 2 * k, lw=3.0 - 0.6 * k,
                    label=_label(rows, setting))
        ax.set_title(title)
        ax.set_xlabel("push magnitude (N), 0.2 s")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("flights ok (%)")
    axes[0].set_ylim(-3, 103)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


ACCEPTANCE = dict(task="task1", law="cancel", duration=14.0, disturbance="push",
                  disturbance_options={"time": 3.0, "duration": 0.2, "magnitude": 20.0,
                                       "angle_deg": 180.0})


def acceptance_figure(path: Path) -> None:
    """Fly the acceptance push (task 1, cancel, 20 N for 0.2 s at 3 s toward 180 deg) with
    and without the supervisor; draw the paths, the energies and W's margins."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from decm_mj.ccm.metric import load_metric
    from decm_mj.controllers.metric_margin import margins
    from decm_mj.experiments.flight import run_flight
    from decm_mj.experiments.settings import RunSettings

    metric = load_metric()
    runs = {sup: run_flight(RunSettings(supervisor=sup, **ACCEPTANCE)) for sup in ("off", "on")}
    on = runs["on"].rollout
    ra = on.summary["supervisor"]
    spans, start = [], None
    for w in ra["switches"]:
        if w["to"] == "recovery":
            start = w["time_s"]
        else:
            spans.append((start, w["time_s"]))
            start = None
    if start is not None:
        spans.append((start, float(on.t[-1])))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    for ob in _task("task1")[1]:
        ax.add_patch(plt.Circle((ob.center_x, ob.center_z), ob.radius, color="0.6"))
    plan = runs["on"].plan.trajectory.x
    ax.plot(plan[:, 0], plan[:, 1], color="0.7", lw=1, label="plan")
    flown = np.zeros(len(on.t), bool)
    for a, b in spans:
        flown |= (on.t >= a) & (on.t < b)
    ax.plot(on.x[:, 0], on.x[:, 1], color="C0", lw=1.2, label="supervisor on")
    ax.plot(np.where(flown, on.x[:, 0], np.nan), np.where(flown, on.x[:, 1], np.nan),
            color="C1", lw=2, label="flown by the recovery")
    off = runs["off"].rollout
    ax.plot(off.x[:, 0], off.x[:, 1], color="C3", lw=1.2, label="supervisor off")
    ax.plot(off.x[-1, 0], off.x[-1, 1], "x", color="C3", ms=9)
    ax.set_aspect("equal")
    ax.set_xlim(-2.5, 11)
    ax.set_ylim(-1, 11)
    ax.set_xlabel("p_x (m)")
    ax.set_ylabel("p_z (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("path (push at 3 s toward -x)")
    level = ra["thresholds"]["energy_level"]
    for ax, series, ylabel, lines in (
            (axes[1], lambda r: r.energy, "Riemann energy E",
             ((level, "E_0"), (ra["thresholds"]["handback_energy"], "E_0 / 4"))),
            (axes[2], lambda r: margins(metric, r.x), "margin lambda_min(W) / w_lower",
             ((ra["thresholds"]["switch_margin"], "switch"),
              (ra["thresholds"]["handback_margin"], "hand back")))):
        ax.plot(on.t, series(on), color="C0", lw=1, label="supervisor on")
        ax.plot(off.t, series(off), color="C3", lw=1, label="supervisor off")
        for a, b in spans:
            ax.axvspan(a, b, color="C1", alpha=0.2)
        for value, label in lines:
            ax.axhline(value, color="k", ls=":", lw=0.8)
            ax.text(13.9, value, label, ha="right", va="bottom", fontsize=8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[1].set_yscale("log")
    axes[2].set_ylim(-1.5, 1.5)
    axes[1].legend(fontsize=8)
    axes[1].set_title("energy (recovery shaded)")
    axes[2].set_title("W's margin at the state")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"acceptance: on {on.summary['status']}, off {off.summary['status']} at "
          f"{off.summary['end_time_s']:.4f} s; switches "
          + "; ".join(f"{w['time_s']:.4f} s to {w['to']} ({w['signal']})"
                      for w in ra["switches"]) + f"; figure: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", action="append", default=None,
                        help="a campaign's directory (repeatable; default: "
                             "results/push-recovery and results/push-baseline)")
    parser.add_argument("--task", action="append", default=None,
                        help="only this task's flights (repeatable; default: all)")
    parser.add_argument("--figure", default=None, help="write the figure (PNG) here")
    parser.add_argument("--acceptance-figure", default=None,
                        help="fly the acceptance push and draw it here (PNG), nothing else")
    args = parser.parse_args()
    if args.acceptance_figure:
        acceptance_figure(Path(args.acceptance_figure))
        return
    roots = args.root or ["results/push-recovery", "results/push-baseline"]
    rows = [r for root in roots for r in rows_of(Path(root))
            if r.get("status") not in (None, "error")
            and (not args.task or r["task"] in args.task)]
    for r in rows:
        ok, stop, free = bound(*_push(r))
        r.update(recoverable=ok, stop_m=stop, free_m=free)
    times = sorted({r["disturbance_options.time"] for r in rows})
    pushes = {_push(r): r["recoverable"] for r in rows}
    per_setting = Counter((r["law"], r["supervisor"]) for r in rows)
    print(f"{len(rows)} flights; push times {', '.join(f'{t:g}' for t in times)} s; "
          f"{sum(pushes.values())} of {len(pushes)} pushes recoverable by the bound; per "
          "setting: " + ", ".join(f"{LABELS[s]} {per_setting[s]}"
                                  for s in flown_settings(rows)))
    mags = sorted({r["disturbance_options.magnitude"] for r in rows})
    angles = sorted({r["disturbance_options.angle_deg"] for r in rows})
    for split, words in ((True, "recoverable"), (False, "not recoverable")):
        print(f"\n#### {words} pushes, by magnitude (ok / crashed / controller_failed)\n")
        print("\n".join(table(rows, "disturbance_options.magnitude", mags, split)))
        print(f"\n#### {words} pushes, by direction (deg)\n")
        print("\n".join(table(rows, "disturbance_options.angle_deg", angles, split)))
    # the goal: no recoverable push ends crashed or controller_failed with the supervisor
    bad = [r for r in rows if r["recoverable"] and r["supervisor"] == "on"
           and r["status"] != "ok"]
    print(f"\n#### recoverable pushes that fail with the supervisor: {len(bad)}\n")
    for r in sorted(bad, key=_push):
        print(f"- {r['task']} {r['law']} t = {r['disturbance_options.time']:g} s, "
              f"{r['disturbance_options.magnitude']:g} N at "
              f"{r['disturbance_options.angle_deg']:g} deg: {r['status']} at "
              f"{r['end_time_s']:.3f} s (stop {r['stop_m']:.2f} m, room {r['free_m']:.2f} m; "
              f"first switch {r.get('supervisor.first_takeover_s')} s on "
              f"{r.get('supervisor.first_takeover_signal')})")
    sup = [r for r in rows if r["supervisor"] == "on"]
    print("\n#### the supervisor's flights\n")
    print("| setting | flights | took over | handed back by the end (recovered) | "
          "time under recovery median / max (s) | first signal |")
    print("|---|---|---|---|---|---|")
    for setting in flown_settings(rows):
        if setting[1] != "on":
            continue
        sel = [r for r in sup if (r["law"], r["supervisor"]) == setting]
        took = [r for r in sel if r.get("supervisor.takeovers")]
        rec = [r for r in took if r.get("supervisor.recovered")]
        t = [r["supervisor.time_under_recovery_s"] for r in took]
        sig = Counter(r["supervisor.first_takeover_signal"] for r in took)
        print(f"| {LABELS[setting]} | {len(sel)} | {len(took)} | {len(rec)} | "
              f"{np.median(t) if t else float('nan'):.2f} / {max(t) if t else float('nan'):.2f}"
              f" | {', '.join(f'{k} {v}' for k, v in sig.most_common())} |")
    by_status = defaultdict(Counter)
    for r in rows:
        by_status[LABELS[(r["law"], r["supervisor"])]][r["status"]] += 1
    print("\nverdicts per setting: " + "; ".join(
        f"{k}: {dict(v)}" for k, v in by_status.items()))
    if args.figure:
        figure(rows, Path(args.figure))
        print(f"\nfigure: {args.figure}")


if __name__ == "__main__":
    main()
