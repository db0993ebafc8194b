"""Results as data, on a real campaign with recordings: the time-series table (one row per
logged sample per kept flight, joined with results.parquet), the recordings served as one
Rerun dataset and queried for the crashed flights only, the commands and the docs recipe."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from decm_mj.experiments.campaign import run_campaign
from decm_mj.recording.dataset import query_recordings, query_served, serve_recordings
from decm_mj.recording.series import (
    FolderError,
    flight_index,
    select_flights,
    series_columns,
    timeseries_table,
    write_timeseries,
)
from decm_mj.simulation.rollout import Rollout

ROOT = Path(__file__).resolve().parent.parent
# CCM without learning crashes on task 1 at about 6.8 s (into the second obstacle); the same
# controller over 1 s is fine: one crashed and one ok flight, both recorded.
SPEC = {"name": "data", "base": {"task": "task1", "controller": "ccm", "learning": "none"},
        "grid": {"duration": [7.0, 1.0]}}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("campaign")
    table = run_campaign(SPEC, out, jobs=2, progress=False, record="all", log=lambda *_: None)
    assert sorted(table["status"].to_pylist()) == ["crashed", "ok"]
    return out


def _rollouts(folder: Path, status: str | None = None) -> dict[str, Rollout]:
    results = pq.read_table(folder / "results.parquet").to_pylist()
    return {r["flight"]: Rollout.load(folder / r["directory"] / "rollout.npz")
            for r in results if status is None or r["status"] == status}


def test_timeseries_has_one_row_per_logged_sample_and_joins_results(campaign):
    rollouts = _rollouts(campaign)
    path = write_timeseries(campaign)
    table = pq.read_table(path)
    assert tuple(table.column_names) == series_columns()
    assert table.num_rows == sum(len(r) for r in rollouts.values())
    for address, ro in rollouts.items():
        rows = table.filter(table["flight"].to_numpy(zero_copy_only=False) == address)
        assert rows.num_rows == len(ro)
        np.testing.assert_array_equal(rows["t"].to_numpy(), ro.t)
        np.testing.assert_array_equal(rows["x_phidot"].to_numpy(), ro.x[:, 5])
        np.testing.assert_array_equal(rows["u_cmd_2"].to_numpy(), ro.u_cmd[:, 1])
        np.testing.assert_array_equal(rows["energy"].to_numpy(), ro.energy)
        np.testing.assert_array_equal(rows["saturated"].to_numpy(zero_copy_only=False),
                                      ro.saturated)
    results = pq.read_table(campaign / "results.parquet")
    joined = table.join(results.select(["flight", "status"]), "flight")
    assert joined.num_rows == table.num_rows  # every sample finds its flight
    crashed = timeseries_table(campaign, where="status = 'crashed'")
    assert crashed.num_rows == sum(len(r) for r in _rollouts(campaign, "crashed").values())


def test_a_run_folder_is_a_one_flight_table(campaign):
    row = pq.read_table(campaign / "results.parquet").to_pylist()[0]
    folder = campaign / row["directory"]
    index = flight_index(folder)
    assert index["flight"].to_pylist() == [row["flight"]]  # its row.json's address
    assert timeseries_table(folder).num_rows == len(Rollout.load(folder / "rollout.npz"))
    with pytest.raises(FolderError, match="neither a campaign folder"):
        flight_index(campaign / "runs")
    with pytest.raises(FolderError, match="bad flight filter"):
        select_flights(index, "no_such_column = 1")


def test_recordings_dataset_energy_of_the_crashed_flights_only(campaign):
    crashed = _rollouts(campaign, "crashed")
    assert len(crashed) == 1
    energy = query_recordings(campaign, "/energy/E", where="status = 'crashed'")
    assert set(energy["flight"].to_pylist()) == set(crashed)
    assert energy.num_rows == sum(len(r) for r in crashed.values())
    ro = next(iter(crashed.values()))
    np.testing.assert_allclose(energy["t"].to_numpy(), ro.t, rtol=0, atol=1e-9)  # ns ticks
    values = energy["/energy/E:Scalars:scalars"].combine_chunks().flatten().to_numpy()
    np.testing.assert_array_equal(values, ro.energy)


def test_one_server_several_queries_and_a_time_range(campaign):
    rollouts = _rollouts(campaign)
    with serve_recordings(campaign) as served:
        assert served.url.startswith("rerun+http://127.0.0.1:")
        assert sorted(served.segments.values()) == sorted(rollouts)
        window = query_served(served, ["/control/u/1", "/control/u/2"], time_range=(0.5, 0.6))
    expected = sum(int(np.sum((r.t >= 0.5 - 1e-9) & (r.t <= 0.6 + 1e-9)))
                   for r in rollouts.values())
    assert window.num_rows == expected
    assert {"/control/u/1:Scalars:scalars", "/control/u/2:Scalars:scalars"} <= set(
        window.column_names)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "decm_mj.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


def test_commands(campaign, tmp_path):
    done = _cli("recordings", str(campaign), "--where", "status = 'crashed'", "--out",
                str(tmp_path / "e.parquet"))
    assert done.returncode == 0, done.stderr
    n = sum(len(r) for r in _rollouts(campaign, "crashed").values())
    assert pq.read_table(tmp_path / "e.parquet").num_rows == n
    done = _cli("timeseries", str(campaign), "--out", str(tmp_path / "s.parquet"))
    assert done.returncode == 0 and "2 flight(s)" in done.stdout, done.stderr
    bad = _cli("recordings", str(campaign), "--where", "nope = 1")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    bad = _cli("recordings", str(campaign), "--time", "2:1")
    assert bad.returncode == 2 and "T0 <= T1" in bad.stderr


def test_the_docs_recipes_run(campaign, capsys):
    """Every python block of docs/results-as-data.md runs on this campaign."""
    text = (ROOT / "docs" / "results-as-data.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 4
    write_timeseries(campaign)
    for block in blocks:
        exec(compile(block, "docs/results-as-data.md", "exec"), {"DIR": str(campaign)})
    out = capsys.readouterr().out
    assert "crashed" in out
