"""``decm-mj sweep SPEC.toml --out DIR``: a campaign of flights from one SPEC.

The engine is :func:`decm_mj.experiments.campaign.run_campaign` (the SPEC format and the
files it writes: docs/campaigns.md). Exit status: 0 when every flight got a verdict (failed
flights included), 1 when some flight could not be run (no summary: an exception before
the flight, a worker that died), 130 when interrupted (the finished flights, their table
and the report are kept; the same command resumes), 2 for bad input (one line, before any
flight) and for a Ray cluster that cannot be reached.
"""

from __future__ import annotations

from decm_mj.experiments.campaign import CampaignInterrupted, run_campaign


def sweep_command(spec, out, *, jobs=None, ray=None, record="failed", max_runs=10_000,
                  progress=True, limits=None, batch_size=1, batch_threads=1, merge=False,
                  lock_wait_s=0.0, flight_timeout_s=None) -> int:
    try:
        table = run_campaign(spec, out, jobs=jobs, ray=ray, record=record, max_runs=max_runs,
                             progress=progress, limits=limits, batch_size=batch_size,
                             batch_threads=batch_threads, merge=merge,
                             lock_wait_s=lock_wait_s, flight_timeout_s=flight_timeout_s)
    except CampaignInterrupted as exc:
        print(f"interrupted: {exc.table.num_rows} flights finished and kept in {out}; "
              f"run the same command to resume")
        return 130
    except KeyboardInterrupt:  # before any flight finished (e.g. while planning)
        print("interrupted before any flight finished")
        return 130
    rows = table.to_pylist()
    counts: dict[str, int] = {}
    for r in rows:
        counts[str(r["status"])] = counts.get(str(r["status"]), 0) + 1
    not_run = [r for r in rows if not r["flown"]]
    print(f"{len(rows)} flights: " + ", ".join(f"{k} {v}" for k, v in
                                              sorted(counts.items(), key=lambda kv: -kv[1]))
          + f" -> {out}/results.parquet, results.csv, README.md")
    for r in not_run[:5]:
        print(f"  flight {r['index']} could not be run: {str(r['error']).splitlines()[0]}")
    return 1 if not_run else 0


__all__ = ["sweep_command"]
