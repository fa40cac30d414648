"""A sweep's store when things go wrong: each failure a named error that names the file and
what to do, nothing computed lost, and a resume that completes once the cause is gone."""

from __future__ import annotations

import json
import os
import sqlite3

import pandas as pd
import pytest

from study.engine.store import Store
from study.sweep import KEY, STORE, TIMING_COLUMNS, SweepError, run_sweep

SMALL = dict(arm="ur5", targets=3, seed=1, restarts=1, max_iter=50, jobs=1, figures=False,
             methods=["newton-const:h=1", "lm"])


def _same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    cols = [c for c in a.columns if c not in TIMING_COLUMNS]
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return run_sweep(out=tmp_path_factory.mktemp("ref"), **SMALL)


@pytest.mark.parametrize("content", [os.urandom(4096), b"SQLite format 3\x00" + os.urandom(8192)])
def test_a_file_of_random_bytes_is_named_and_fresh_starts_over(tmp_path, content, reference):
    (tmp_path / STORE).write_bytes(content)
    with pytest.raises(SweepError, match="--fresh") as exc:
        run_sweep(out=tmp_path, **SMALL)
    assert str(tmp_path / STORE) in str(exc.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == [STORE]   # nothing else written
    _same_rows(run_sweep(out=tmp_path, fresh=True, **SMALL), reference)


def test_an_empty_file_is_a_new_store(tmp_path, reference):
    (tmp_path / STORE).write_bytes(b"")          # what a crash while creating it leaves
    _same_rows(run_sweep(out=tmp_path, **SMALL), reference)


def _edit(path, change) -> None:
    con = sqlite3.connect(path)
    target, data = con.execute("SELECT target, data FROM rows ORDER BY target").fetchall()[0]
    row = json.loads(data)
    change(row)
    con.execute("UPDATE rows SET data = ? WHERE target = ? AND method = ?",
                (json.dumps(row), target, row["method"]))
    con.commit()
    con.close()


@pytest.mark.parametrize("change", [lambda r: r.update(target="x"), lambda r: r.update(target=2)],
                         ids=["string target", "another target"])
def test_an_edited_row_is_named(tmp_path, change, reference):
    run_sweep(out=tmp_path, **SMALL)
    _edit(tmp_path / STORE, change)
    with pytest.raises(SweepError, match=r"keyed \('ur5', 'position', '[^']+', 0\).*--fresh"):
        run_sweep(out=tmp_path, **SMALL)
    _same_rows(run_sweep(out=tmp_path, fresh=True, **SMALL), reference)


def test_the_store_checks_each_key_against_its_row(tmp_path):
    with Store(tmp_path / "s.sqlite", ("k",)) as s:
        s.write([{"k": 1, "v": 2.5}, {"k": 2, "v": 3.5}])
    con = sqlite3.connect(tmp_path / "s.sqlite")
    con.execute("UPDATE rows SET data = ? WHERE k = 2", (json.dumps({"k": 1, "v": 3.5}),))
    con.commit()
    con.close()
    with Store(tmp_path / "s.sqlite", ("k",)) as s, pytest.raises(Exception, match=r"keyed \(2,\)"):
        s.rows()


def test_a_full_disk_is_reported_and_a_resume_completes(tmp_path, monkeypatch):
    """SQLite's page limit stands for a full disk: the error says so (not "cannot rollback"),
    the rows of the chunks written before are kept, and the same command resumes."""
    more = {**SMALL, "targets": 12}
    whole = run_sweep(out=tmp_path / "whole", **more)
    monkeypatch.setattr(Store, "max_page_count", 5)   # the tables, the meta and a few rows
    out = tmp_path / "full"
    with pytest.raises(SweepError, match="disk is full") as exc:
        run_sweep(out=out, chunk_size=1, **more)
    assert "rollback" not in str(exc.value) and str(out / STORE) in str(exc.value)
    monkeypatch.setattr(Store, "max_page_count", None)
    with Store(out / STORE, KEY) as s:
        kept = len(s)
    assert 0 < kept < len(whole)
    _same_rows(run_sweep(out=out, **more), whole)


def test_an_out_that_is_a_file_is_named(tmp_path):
    f = tmp_path / "file"
    f.write_text("mine")
    with pytest.raises(SweepError, match="is a file"):
        run_sweep(out=f, **SMALL)
    assert f.read_text() == "mine"


def test_an_unwritable_folder_is_named(tmp_path):
    """/proc/self exists and takes no new file, even for root (a read-only folder)."""
    with pytest.raises(SweepError, match="cannot (open|write)") as exc:
        run_sweep(out="/proc/self", **SMALL)
    assert "/proc/self" in str(exc.value) and "--out" in str(exc.value)


def test_the_cli_says_it_and_exits_2(tmp_path, capsys):
    from study.__main__ import main

    (tmp_path / STORE).write_bytes(os.urandom(4096))
    assert main(["sweep", "--arm", "ur5", "--targets", "1", "--jobs", "1", "--methods", "lm",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--fresh" in err and str(tmp_path / STORE) in err and "Traceback" not in err
