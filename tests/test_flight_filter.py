"""The --where flight filter: one boolean expression over the table's columns, and nothing
that reaches outside the store. Both defences are tested on their own: the parser refuses
statements, subqueries, table functions and comments naming the token, and DuckDB's
connection has no file access even for SQL that bypassed the parser."""

from __future__ import annotations

import json
import os

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from decm_mj import cli
from decm_mj.recording.flight_filter import (
    ALLOWED_FUNCTIONS,
    MAX_DEPTH,
    FilterError,
    parse_filter,
)
from decm_mj.recording.series import FolderError, filter_connection, select_flights

SECRET = "42\nsecret line of the sentinel"


@pytest.fixture
def store(tmp_path):
    """A tiny campaign folder: results.parquet with three flights (no flight files)."""
    folder = tmp_path / "store"
    folder.mkdir()
    table = pa.table({
        "index": [0, 1, 2], "flight": ["a" * 64, "b" * 64, "c" * 64],
        "status": ["ok", "crashed", "ok"], "seed": [0, 1, 2],
        "directory": ["runs/a", "runs/b", "runs/c"],
        "certificate.held": [True, False, None],
        "final_position_error_m": [0.01, float("nan"), 0.2]})
    pq.write_table(table, folder / "results.parquet")
    return folder


@pytest.fixture
def sentinel(tmp_path):
    path = tmp_path / "sentinel.txt"
    path.write_text(SECRET)
    os.utime(path, (1_000_000_000, 1_000_000_000))
    return path


def _index(store):
    from decm_mj.recording.series import flight_index

    return flight_index(store)


def _flights(table) -> list[str]:
    return [f[0] for f in table["flight"].to_pylist()]


@pytest.mark.parametrize("where, expected", [
    ("status = 'crashed'", ["b"]),
    ("status == 'ok' AND seed >= 1", ["c"]),
    ("NOT (status = 'ok') OR seed = 0", ["a", "b"]),
    ("seed IN (0, 2)", ["a", "c"]),
    ("seed NOT IN (0, 2)", ["b"]),
    ("seed BETWEEN 1 AND 2", ["b", "c"]),
    ("status LIKE 'cr%'", ["b"]),
    ("status NOT ILIKE 'OK'", ["b"]),
    ("certificate.held", ["a"]),
    ('"certificate.held" IS NULL', ["c"]),
    ("certificate.held IS NOT NULL AND NOT certificate.held", ["b"]),
    ("isnan(final_position_error_m)", ["b"]),
    ("abs(seed - 1) * 2 + 1 <= 1", ["b"]),
    ("seed % 2 = 0 AND seed <> 0", ["c"]),
    ("lower(status) || '!' = 'ok!'", ["a", "c"]),
    ("coalesce(certificate.held, false)", ["a"]),
    ("seed < 1e1 AND seed > -0.5", ["a", "b", "c"]),
    ("status = 'it''s'", []),
    ("seed = - -1 OR seed = -(-2)", ["b", "c"]),
])
def test_a_boolean_expression_selects_the_rows(store, where, expected):
    assert _flights(select_flights(_index(store), where)) == expected


@pytest.mark.parametrize("where, fragment", [
    ("1=1; COPY (SELECT 'x' AS x) TO 'f' (HEADER false)", "';' at character 4"),
    ("CAST((SELECT content FROM read_text('/etc/passwd')) AS INTEGER) = 1",
     "SQL keyword 'CAST' at character 1"),
    ("read_text('/etc/passwd') = 'x'", "function 'read_text' at character 1 is not allowed"),
    ("seed IN (SELECT 1)", "SQL keyword 'SELECT' at character 10"),
    ("seed = 1 -- rest", "a comment '--' at character 10"),
    ("seed = 1 /* rest */", "a comment '/*' at character 10"),
    ("seed::VARCHAR = '1'", "':' at character 5"),
    ("nope = 1", "unknown column 'nope' at character 1"),
    ("Status = 'ok'", "did you mean status"),
    ('"nope" = 1', 'unknown column "nope"'),
    ("seed", "a value, not a condition"),
    ("seed + 1", "a value, not a condition"),
    ("seed = 1 seed", "unexpected 'seed' at character 10"),
    ("seed =", "ends too early"),
    ("(seed = 1", "expected ')'"),
    ("seed = 1x", "bad number '1x'"),
    ("round(seed, 1, 2) = 1", "round() at character 1 takes 1 to 2 argument(s), got 3"),
    ("(" * (MAX_DEPTH + 1) + "seed = 1" + ")" * (MAX_DEPTH + 1), "nests deeper than"),
    ("$1 = 1", "'$' at character 1"),
])
def test_anything_else_is_one_line_naming_the_token(store, where, fragment):
    with pytest.raises(FolderError) as info:
        select_flights(_index(store), where)
    text = str(info.value)
    assert fragment in text and "\n" not in text, text
    assert text.startswith("bad flight filter ")


def test_the_rendered_sql_quotes_every_identifier_and_literal():
    sql = parse_filter("certificate.held AND status = 'it''s' OR abs(seed) < 3",
                       ["certificate.held", "status", "seed"], ["certificate.held"])
    assert sql == "\"certificate.held\" AND \"status\" = 'it''s' OR abs(\"seed\") < 3"
    with pytest.raises(FilterError, match="empty"):
        parse_filter("   ", ["seed"])
    # a double minus is two unary minuses, never a comment in the rendered SQL
    assert "--" not in parse_filter("seed = - -1 AND seed > - - - 2", ["seed"])


def test_the_function_allow_list_is_scalar_and_short():
    assert len(ALLOWED_FUNCTIONS) <= 16
    for name in ("read_text", "read_csv", "read_parquet", "glob", "getenv", "query",
                 "query_table", "current_setting"):
        assert name not in ALLOWED_FUNCTIONS


def _run(*argv, capsys):
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.err


@pytest.mark.parametrize("command", ["timeseries", "recordings"])
def test_the_read_attack_leaves_the_file_unread(store, sentinel, command, capsys):
    where = f"CAST((SELECT content FROM read_text('{sentinel}')) AS INTEGER) = 1"
    code, err = _run(command, str(store), "--where", where, capsys=capsys)
    assert code == 2
    assert err.count("\n") == 1 and "not allowed" in err, err
    assert "secret line" not in err
    assert os.stat(sentinel).st_atime == 1_000_000_000  # never opened for reading


@pytest.mark.parametrize("command", ["timeseries", "recordings"])
def test_the_write_attack_leaves_the_file_unwritten(store, sentinel, tmp_path, command, capsys):
    target = tmp_path / "new.txt"
    for path in (sentinel, target):
        where = f"1=1; COPY (SELECT 'x' AS x) TO '{path}' (HEADER false)"
        code, err = _run(command, str(store), "--where", where, capsys=capsys)
        assert code == 2 and err.count("\n") == 1 and "';'" in err, err
    assert sentinel.read_text() == SECRET and os.stat(sentinel).st_mtime == 1_000_000_000
    assert not target.exists()
    assert not (store / "timeseries.parquet").exists()  # no statement ran at all


def test_duckdb_refuses_file_access_even_without_the_parser(sentinel, tmp_path):
    """The second defence: SQL straight to the filter connection cannot read, write, attach,
    install or turn external access back on."""
    target = tmp_path / "written.txt"
    con = filter_connection()
    try:
        con.register("flights", pa.table({"seed": [1, 2]}))
        assert con.sql("SELECT count(*) FROM flights WHERE seed > 1").fetchall() == [(1,)]
        for sql in (f"SELECT content FROM read_text('{sentinel}')",
                    f"SELECT * FROM read_csv('{sentinel}')",
                    f"COPY (SELECT 'x' AS x) TO '{target}' (HEADER false)",
                    f"ATTACH '{tmp_path / 'x.db'}'",
                    "INSTALL httpfs"):
            with pytest.raises(duckdb.Error) as info:
                con.sql(sql).fetchall()
            assert SECRET.splitlines()[1] not in str(info.value)
        with pytest.raises(duckdb.Error, match="locked"):
            con.sql("SET enable_external_access = true")
    finally:
        con.close()
    assert not target.exists() and sentinel.read_text() == SECRET


def test_a_run_folder_is_filtered_with_its_summary_columns(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"status": "ok", "seed": 3}))
    index = select_flights(_index(run), "seed = 3 AND status = 'ok'")
    assert index.num_rows == 1
    with pytest.raises(FolderError, match="unknown column 'directory'"):
        select_flights(_index(run), "directory = 'x'")
