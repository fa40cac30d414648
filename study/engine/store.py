"""Crash-safe row store: one SQLite file (Python's own ``sqlite3``) per sweep folder.

Rows are dicts; each is keyed by its key columns (a sweep's: ``arm, task, method, target``)
under a ``PRIMARY KEY`` constraint and stored whole as JSON (Python's ``json`` writes floats
with ``repr``, so every value reads back exactly, NaN and infinities included).  A batch of
rows (an engine chunk) is written in one transaction: after a crash, even a ``SIGKILL`` in the
middle of a write, SQLite's rollback journal leaves either the whole batch or none of it, so
a torn row cannot happen; the key constraint means a row cannot be written twice (a second
write of a key is ignored and counted).  A ``meta`` table holds named JSON values: the schema,
the key columns, and whatever the caller records (a sweep records its code version and
arguments).

:func:`write_csv` writes an export atomically (a temporary file renamed over the old one), so
a reader never sees half a CSV either.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sqlite3
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

SCHEMA = "ikreform-store/1"
#: seconds a writer waits for another connection's lock before giving up
BUSY_TIMEOUT_S = 30.0


class StoreError(Exception):
    """A store file that cannot be used (not SQLite, not a store, other key, bad row, a full
    disk, a read-only folder); the message names the file."""


class StoreFull(StoreError):
    """The disk (or SQLite's page limit) is full: the rows written so far are kept."""


class StoreUnwritable(StoreError):
    """The file or its folder cannot be written (read-only, missing)."""


def _explain(path: Path, exc: sqlite3.Error, doing: str) -> StoreError:
    """A :class:`StoreError` that says what SQLite's error means for ``path``."""
    text = str(exc)
    code = getattr(exc, "sqlite_errorname", "")
    if code == "SQLITE_FULL" or "full" in text:
        return StoreFull(f"{path}: the disk is full ({text}) while {doing}; every row written "
                         "before is kept: free some space and rerun the same command to resume")
    if code.startswith("SQLITE_READONLY") or "readonly" in text or "read-only" in text:
        return StoreUnwritable(f"{path}: cannot write ({text}) while {doing}: the file or its folder "
                          "is read-only; make it writable or use another --out folder")
    if code.startswith("SQLITE_CANTOPEN") or "unable to open" in text:
        return StoreUnwritable(f"{path}: cannot open ({text}): its folder is missing or not writable; "
                          "use another --out folder")
    return StoreError(f"{path} is not a readable store ({text}) while {doing}")


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"a row value of type {type(value).__name__} cannot be stored: {value!r}")


def _encode(row: dict[str, Any]) -> str:
    """One row as JSON text (exact floats; NaN and inf as JSON's NaN / Infinity tokens)."""
    return json.dumps(row, default=_jsonable, allow_nan=True)


class Store:
    """An open store; ``key`` names the key columns (in key order).

    ``Store(path, key)`` opens an existing store or creates one (a file that is missing,
    empty, or holds no table at all, as a crash during creation leaves it); a file that is
    not SQLite, or is SQLite but not a store, or a store keyed by other columns, raises
    :class:`StoreError` naming the file.
    """

    #: SQLite's page limit for every connection (None: SQLite's own); a small one makes the
    #: store "full" for tests of a full disk
    max_page_count: int | None = None

    def __init__(self, path: str | Path, key: Sequence[str]):
        self.path = Path(path)
        self.key = tuple(key)
        if not self.key or not all(k.isidentifier() for k in self.key):
            raise ValueError(f"key columns must be identifiers, got {self.key}")
        try:
            self.conn = sqlite3.connect(self.path, isolation_level=None, timeout=BUSY_TIMEOUT_S)
        except sqlite3.Error as exc:
            raise _explain(self.path, exc, "opening it") from exc
        try:
            self.conn.execute("PRAGMA synchronous = FULL")
            if self.max_page_count is not None:
                self.conn.execute(f"PRAGMA max_page_count = {int(self.max_page_count)}")
            tables = {r[0] for r in self.conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not tables:
                self._create()
            elif not {"meta", "rows"} <= tables:
                raise StoreError(f"{self.path} is an SQLite file but not an ikreform store "
                                 f"(tables {sorted(tables)})")
            meta = self.meta()
            if meta.get("schema") != SCHEMA:
                raise StoreError(f"{self.path} has store schema {meta.get('schema')!r}, "
                                 f"expected {SCHEMA!r}")
            if tuple(meta.get("key", ())) != self.key:
                raise StoreError(f"{self.path} is keyed by {meta.get('key')}, expected "
                                 f"{list(self.key)}")
        except sqlite3.Error as exc:
            self.conn.close()
            raise _explain(self.path, exc, "opening it") from exc
        except StoreError:
            self.conn.close()
            raise

    def _transaction(self, doing: str, work: Callable[[], Any]) -> Any:
        """``work()`` in one transaction: committed whole or rolled back whole (SQLite may
        have rolled back itself, e.g. on a full disk); SQLite errors as :class:`StoreError`."""
        try:
            self.conn.execute("BEGIN IMMEDIATE")
            try:
                out = work()
                self.conn.execute("COMMIT")
            except BaseException:
                if self.conn.in_transaction:
                    self.conn.execute("ROLLBACK")
                raise
        except sqlite3.Error as exc:
            raise _explain(self.path, exc, doing) from exc
        return out

    def _read(self, doing: str, sql: str) -> list[tuple]:
        try:
            return self.conn.execute(sql).fetchall()
        except sqlite3.Error as exc:
            raise _explain(self.path, exc, doing) from exc

    def _create(self) -> None:
        cols = ", ".join(f'"{k}"' for k in self.key)

        def create() -> None:
            self.conn.execute("CREATE TABLE meta (name TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self.conn.execute(f"CREATE TABLE rows ({cols}, data TEXT NOT NULL, "
                              f"PRIMARY KEY ({cols})) WITHOUT ROWID")
            self.conn.executemany("INSERT INTO meta VALUES (?, ?)",
                                  [("schema", json.dumps(SCHEMA)),
                                   ("key", json.dumps(list(self.key)))])
        self._transaction("creating it", create)

    # ------------------------------------------------------------------ meta
    def meta(self) -> dict[str, Any]:
        out = {}
        for name, value in self._read("reading its meta table", "SELECT name, value FROM meta"):
            try:
                out[name] = json.loads(value)
            except json.JSONDecodeError as exc:
                raise StoreError(f"{self.path}: meta value {name!r} is not JSON ({exc})") from exc
        return out

    def set_meta(self, **items: Any) -> None:
        """Record named JSON values (replacing earlier ones), in one transaction."""
        self._transaction("writing its meta table", lambda: self.conn.executemany(
            "INSERT OR REPLACE INTO meta VALUES (?, ?)",
            [(k, json.dumps(v)) for k, v in items.items()]))

    # ------------------------------------------------------------------ rows
    def keys(self) -> set[tuple]:
        cols = ", ".join(f'"{k}"' for k in self.key)
        return {tuple(r) for r in self._read("reading its keys", f"SELECT {cols} FROM rows")}

    def __len__(self) -> int:
        return int(self._read("counting its rows", "SELECT COUNT(*) FROM rows")[0][0])

    def write(self, rows: Iterable[dict[str, Any]]) -> tuple[int, int]:
        """Insert ``rows`` in one transaction; returns (inserted, ignored as already present).

        Each row must hold every key column; rows are inserted in key order.
        """
        rows = list(rows)
        for r in rows:
            missing = [k for k in self.key if k not in r]
            if missing:
                raise StoreError(f"{self.path}: a row lacks key column(s) {missing}: {r}")
        rows.sort(key=lambda r: tuple(r[k] for k in self.key))
        marks = ", ".join("?" * (len(self.key) + 1))
        cols = ", ".join(f'"{k}"' for k in self.key)
        params = ((*(r[k] for k in self.key), _encode(r)) for r in rows)
        inserted = self._transaction(f"writing {len(rows)} row(s)", lambda: self.conn.executemany(
            f"INSERT OR IGNORE INTO rows ({cols}, data) VALUES ({marks})", params).rowcount)
        return inserted, len(rows) - inserted

    def rows(self) -> list[dict[str, Any]]:
        """Every row, in the order of the key columns; a row whose JSON disagrees with its key
        columns (an edited file) raises :class:`StoreError` naming the key."""
        cols = ", ".join(f'"{k}"' for k in self.key)
        out = []
        for *key, data in self._read("reading its rows",
                                     f"SELECT {cols}, data FROM rows ORDER BY {cols}"):
            try:
                row = json.loads(data)
            except json.JSONDecodeError as exc:
                raise StoreError(f"{self.path}: the row keyed {tuple(key)} is not JSON "
                                 f"({exc})") from exc
            inside = tuple(row.get(k) for k in self.key) if isinstance(row, dict) else None
            if inside != tuple(key):
                raise StoreError(f"{self.path}: the row keyed {tuple(key)} holds the key "
                                 f"{inside} in its data: the file was edited or is damaged")
            out.append(row)
        return out

    def integrity(self) -> str:
        """SQLite's own check of the file: ``"ok"`` or the first problem found."""
        return str(self._read("checking it", "PRAGMA integrity_check")[0][0])

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _cell(value: Any) -> Any:
    """CSV text of a value as :class:`csv.DictWriter` writes it (``str``; None -> empty)."""
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


def write_csv(path: str | Path, columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> None:
    """Write ``rows`` (dicts; extra keys refused) as CSV with a header, atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(columns))
            writer.writeheader()
            for r in rows:
                writer.writerow({k: _cell(v) for k, v in r.items()})
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
