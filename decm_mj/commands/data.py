"""``decm-mj timeseries`` and ``decm-mj recordings``: a results folder's data as tables.

``timeseries DIR``: the logged series of every flight that kept its rollout, as one Parquet
table (:mod:`decm_mj.recording.series`), by default ``DIR/timeseries.parquet``.
``recordings DIR``: the flights' recordings as one Rerun dataset on a loopback catalog
server (:mod:`decm_mj.recording.dataset`), one query written to Parquet or CSV (or a
per-flight row count printed); ``--serve`` keeps the server running for the viewer.
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path


def timeseries_command(folder: str, out: str | None, where: str | None) -> int:
    import pyarrow.parquet as pq

    from decm_mj.recording.series import FLIGHT_COLUMN, write_timeseries

    path = write_timeseries(folder, out, where)
    flights = pq.read_table(path, columns=[FLIGHT_COLUMN]).column(FLIGHT_COLUMN)
    print(f"{len(flights)} samples of {len(set(flights.to_pylist()))} flight(s) -> {path}")
    return 0


def parse_time_range(text: str | None) -> tuple[float, float] | None:
    """"T0:T1" (s; either end may be empty: 0 / infinity) -> (t0, t1); ValueError else."""
    if text is None:
        return None
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        t0 = float(lo) if lo.strip() else 0.0
        t1 = float(hi) if hi.strip() else float("inf")
    except ValueError:
        raise ValueError(f"--time takes T0:T1 in seconds (e.g. 0:2.5), got {text!r}") from None
    if not t0 <= t1:
        raise ValueError(f"--time needs T0 <= T1, got {text!r}")
    return t0, t1


def _write(table, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".csv":
        import pyarrow as pa
        import pyarrow.csv as pcsv

        flat = table.drop_columns(["sim_time"])
        for i, name in enumerate(flat.column_names):  # lists of one scalar -> the scalar
            if pa.types.is_list(flat.schema.field(name).type):
                first = flat[name].combine_chunks().flatten()
                if len(first) == flat.num_rows:
                    flat = flat.set_column(i, name, first)
        pcsv.write_csv(flat, out)
    elif out.suffix == ".parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, out)
    else:
        raise ValueError(f"--out must end in .parquet or .csv, got {str(out)!r}")


def recordings_command(folder: str, entity: list[str], component: str | None,
                       time_text: str | None, where: str | None, out: str | None,
                       serve: bool) -> int:
    from decm_mj.recording.dataset import query_served, serve_recordings

    time_range = parse_time_range(time_text)
    with serve_recordings(folder, where) as served:
        print(f"dataset 'flights': {len(served.segments)} recording(s) at {served.url}")
        table = query_served(served, entity, component, time_range)
        if out is not None:
            _write(table, Path(out))
            print(f"{table.num_rows} rows, {table.num_columns} columns -> {out}")
        else:
            counts = Counter(table.column("flight").to_pylist())
            for address, n in sorted(counts.items()):
                print(f"  {address[:16]}  {n} rows")
            print(f"{table.num_rows} rows of {', '.join(table.column_names[3:])}")
        if serve:
            print("serving on the loopback interface; open the URL in the Rerun viewer "
                  "(rerun URL); Ctrl-C stops", flush=True)
            try:
                while True:
                    time.sleep(3600)
            except KeyboardInterrupt:
                pass
    return 0


__all__ = ["parse_time_range", "recordings_command", "timeseries_command"]
