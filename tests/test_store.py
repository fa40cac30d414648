"""The SQLite row store: exact round trip, one transaction per write, the key constraint,
SIGKILL in the middle of a transaction, files that are not stores."""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from study.engine.store import Store, StoreError, write_csv

from .conftest import wait_for_pause

ROOT = Path(__file__).resolve().parents[1]
KEY = ("arm", "method", "target")


def _row(i: int, method: str = "m") -> dict:
    return {"arm": "a", "method": method, "target": i, "x": 0.1 * i, "nan": float("nan"),
            "inf": float("inf"), "none": None, "ok": i % 2 == 0, "n": np.int64(i),
            "f": np.float64(1 / 3), "text": "a,b\n\"c\""}


def test_rows_read_back_exactly_in_key_order(tmp_path):
    with Store(tmp_path / "s.sqlite", KEY) as s:
        assert s.write([_row(i) for i in (3, 1, 2)]) == (3, 0)
        rows = s.rows()
    assert [r["target"] for r in rows] == [1, 2, 3]
    r = rows[0]
    assert r["x"] == 0.1 and r["f"] == 1 / 3 and r["n"] == 1 and type(r["n"]) is int
    assert math.isnan(r["nan"]) and r["inf"] == math.inf and r["none"] is None
    assert r["ok"] is False and r["text"] == "a,b\n\"c\""
    assert list(r) == list(_row(1))  # column order kept


def test_a_key_is_written_once(tmp_path):
    with Store(tmp_path / "s.sqlite", KEY) as s:
        s.write([_row(0), _row(1)])
        assert s.write([_row(1), _row(2)]) == (1, 1)
        assert len(s) == 3 and s.keys() == {("a", "m", 0), ("a", "m", 1), ("a", "m", 2)}
        # the constraint is the database's own: a raw insert of an existing key fails
        with pytest.raises(sqlite3.IntegrityError):
            s.conn.execute("INSERT INTO rows VALUES ('a', 'm', 1, '{}')")


def test_a_failing_write_leaves_nothing(tmp_path):
    with Store(tmp_path / "s.sqlite", KEY) as s:
        s.write([_row(0)])
        bad = [_row(1), {**_row(2), "x": object()}, _row(3)]
        with pytest.raises(TypeError, match="cannot be stored"):
            s.write(bad)
        assert s.keys() == {("a", "m", 0)}
    with Store(tmp_path / "s.sqlite", KEY) as s:  # reopened: the same
        assert len(s) == 1 and s.integrity() == "ok"


def test_meta_and_reopen(tmp_path):
    path = tmp_path / "s.sqlite"
    with Store(path, KEY) as s:
        s.set_meta(code_version="1+abc", config={"seed": 0, "tol": 1e-4})
    with Store(path, KEY) as s:
        assert s.meta()["config"] == {"seed": 0, "tol": 1e-4}
        assert s.meta()["key"] == list(KEY)


@pytest.mark.parametrize("content,message", [
    (b"this is not a database, just text " * 40, "not a readable store"),
    (None, "not an ikreform store"),
])
def test_a_file_that_is_not_a_store_is_named(tmp_path, content, message):
    path = tmp_path / "s.sqlite"
    if content is None:
        con = sqlite3.connect(path)
        con.execute("CREATE TABLE other (x)")
        con.commit()
        con.close()
    else:
        path.write_bytes(content)
    with pytest.raises(StoreError, match=message) as err:
        Store(path, KEY)
    assert str(path) in str(err.value)


def test_a_store_of_another_key_is_refused(tmp_path):
    Store(tmp_path / "s.sqlite", KEY).close()
    with pytest.raises(StoreError, match="keyed by"):
        Store(tmp_path / "s.sqlite", ("arm", "target"))


def test_write_csv_is_atomic_and_complete(tmp_path):
    path = tmp_path / "out.csv"
    path.write_text("old\n")
    write_csv(path, ["a", "b"], [{"a": 1, "b": None}, {"a": float("nan"), "b": True}])
    assert path.read_text().splitlines() == ["a,b", "1,", "nan,True"]
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


_WRITER = """
import os, sys, time
import study.engine.store as st
path, flag, chunk = sys.argv[1], sys.argv[2], int(sys.argv[3])
calls = [0]
encode = st._encode
def paused(row):
    calls[0] += 1
    if calls[0] == chunk + 3:     # the 3rd row of the 2nd write: 2 rows inserted, uncommitted
        open(flag, "w").close()
        time.sleep(120)
    return encode(row)
st._encode = paused
s = st.Store(path, ("arm", "method", "target"))
for k in range(3):
    s.write([{"arm": "a", "method": "m", "target": k * chunk + i} for i in range(chunk)])
"""


def test_sigkill_in_the_middle_of_a_transaction_loses_only_that_transaction(tmp_path):
    path, flag = tmp_path / "s.sqlite", tmp_path / "flag"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path), str(flag), "10"], env=env)
    try:
        wait_for_pause(proc, flag, 60, "writer")
        # mid-transaction: the rollback journal is there
        assert (tmp_path / "s.sqlite-journal").exists()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    with Store(path, ("arm", "method", "target")) as s:
        assert s.integrity() == "ok"
        assert sorted(k[2] for k in s.keys()) == list(range(10))  # the first write only
        s.write([{"arm": "a", "method": "m", "target": 10}])
        assert len(s) == 11
