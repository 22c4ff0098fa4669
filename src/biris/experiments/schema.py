"""The store's schema, and the checks that a file is a store of it and that a store holds
what biris writes (``invariants``, which ``Store.check`` runs after SQLite's own).

The invariants are what the runner's one transaction per finished job guarantees, so a
store that breaks one was damaged or edited outside biris: known job statuses; every
metric, curve and sweep_jobs row belongs to a job (and a sweep); values are numbers;
the JSON columns parse; each done job has the metric and curve rows its info counts.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from biris.errors import InputError


class DiskFull(InputError):
    """The disk holding a store (or an export) is full: said as such, not as SQLite's
    follow-on error ("cannot rollback - no transaction is active")."""


def is_disk_full(err: BaseException) -> bool:
    """Whether ``err`` is SQLite's "database or disk is full" (SQLITE_FULL).

    Args:
      err: an exception from a statement.

    Returns:
      True for a full disk (or a database at its ``max_page_count``).
    """
    return isinstance(err, sqlite3.OperationalError) and (
        getattr(err, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL
        or "database or disk is full" in str(err)
    )


SCHEMA_VERSION = 1
"""The store's schema version (``meta.schema_version``); another one is refused."""
STATUSES = ("pending", "running", "done", "failed")
"""The statuses a job may have."""
TABLES = ("jobs", "sweep_jobs", "sweeps", "metrics", "curves")
"""The store's tables, in export order."""
RESULT_ROWS = "result_rows"
"""The key of a done job's info that holds [its metric rows, its curve rows]."""

SCHEMA_SQL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
  job_id TEXT PRIMARY KEY,
  kind TEXT NOT NULL,
  label TEXT NOT NULL,
  params TEXT NOT NULL,
  seeds TEXT NOT NULL,
  version TEXT NOT NULL,
  status TEXT NOT NULL CHECK (status IN ('pending', 'running', 'done', 'failed')),
  error TEXT,
  attempts INTEGER NOT NULL DEFAULT 0,
  owner TEXT,
  started REAL,
  finished REAL,
  wall_s REAL,
  info TEXT,
  git_revision TEXT
);
CREATE TABLE IF NOT EXISTS sweeps (
  sweep TEXT PRIMARY KEY, kind TEXT NOT NULL, layout TEXT NOT NULL, spec TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS sweep_jobs (
  sweep TEXT NOT NULL, job_id TEXT NOT NULL, position INTEGER NOT NULL,
  PRIMARY KEY (sweep, job_id)
);
CREATE TABLE IF NOT EXISTS metrics (
  job_id TEXT NOT NULL, variant TEXT NOT NULL, seed INTEGER NOT NULL, name TEXT NOT NULL,
  value REAL, PRIMARY KEY (job_id, variant, seed, name)
);
CREATE TABLE IF NOT EXISTS curves (
  job_id TEXT NOT NULL, variant TEXT NOT NULL, seed INTEGER NOT NULL, name TEXT NOT NULL,
  step INTEGER NOT NULL, value REAL, PRIMARY KEY (job_id, variant, seed, name, step)
);
"""
"""The tables and indexes of a new store."""

COLUMNS = {
    "jobs": (
        "job_id",
        "kind",
        "label",
        "params",
        "seeds",
        "version",
        "status",
        "error",
        "attempts",
        "owner",
        "started",
        "finished",
        "wall_s",
        "info",
        "git_revision",
    ),
    "sweeps": ("sweep", "kind", "layout", "spec"),
    "sweep_jobs": ("sweep", "job_id", "position"),
    "metrics": ("job_id", "variant", "seed", "name", "value"),
    "curves": ("job_id", "variant", "seed", "name", "step", "value"),
}
"""Each table's columns, in the order of its rows and of its CSV file."""


def _count_first(db, what: str, query: str) -> list[str]:
    """``query`` gives (count, an example); a problem line where the count is not 0."""
    n, first = db.execute(query).fetchone()
    return [f"{what}: {n} (first: {first})"] if n else []


def invariants(db: sqlite3.Connection) -> list[str]:
    """What a store written by biris always holds, as the problems found (empty: none):
    known job statuses; every metric, curve and sweep_jobs row belongs to a job (and a
    sweep); metric and curve values are numbers and seeds and steps integers; the JSON
    columns parse to what they hold; each done job has the metric and curve rows its
    info counts (``RESULT_ROWS``; jobs recorded before that count have nothing to
    compare).

    Args:
      db: an open connection to the store.

    Returns:
      one line per kind of problem, with the count and an example.
    """
    numbers = "('real', 'integer', 'null')"
    out = _count_first(
        db,
        "jobs of an unknown status",
        "SELECT COUNT(*), MIN(job_id || ' ' || quote(status)) FROM jobs "
        f"WHERE status NOT IN {tuple(STATUSES)}",
    )
    for table, noun in (("metrics", "metric"), ("curves", "curve")):
        out += _count_first(
            db,
            f"{noun} rows of no job",
            f"SELECT COUNT(*), MIN(job_id) FROM {table} "
            "WHERE job_id NOT IN (SELECT job_id FROM jobs)",
        )
        step = " OR typeof(step) != 'integer'" if table == "curves" else ""
        out += _count_first(
            db,
            f"{noun} rows whose value is not a number (or seed{', step' if step else ''} "
            "not an integer)",
            f"SELECT COUNT(*), MIN(job_id || ' ' || name || ' = ' || quote(value)) FROM {table} "
            f"WHERE typeof(value) NOT IN {numbers} OR typeof(seed) != 'integer'{step}",
        )
    out += _count_first(
        db,
        "sweep_jobs rows of no job or no sweep",
        "SELECT COUNT(*), MIN(sweep || ' ' || job_id) FROM sweep_jobs "
        "WHERE job_id NOT IN (SELECT job_id FROM jobs) OR sweep NOT IN (SELECT sweep FROM sweeps)",
    )
    return out + _json_problems(db) + _missing_results(db)


def _json_problems(db: sqlite3.Connection) -> list[str]:
    want = {"params": dict, "seeds": list, "info": (dict, type(None))}
    rows = [
        (f"job {r[0]}", r[1:]) for r in db.execute("SELECT job_id, params, seeds, info FROM jobs")
    ]
    rows += [(f"sweep {r[0]}", r[1:]) for r in db.execute("SELECT sweep, spec FROM sweeps")]
    bad = []
    for who, values in rows:
        names = ("spec",) if who.startswith("sweep") else tuple(want)
        for column, text in zip(names, values):
            try:
                value = json.loads(text) if column != "info" or text else None
            except (TypeError, json.JSONDecodeError):
                value = ...
            if not isinstance(value, want.get(column, dict)):
                bad.append(f"{who}: {column}")
    return (
        [f"JSON cells that do not parse as they should: {len(bad)} (first: {bad[0]})"]
        if bad
        else []
    )


def _missing_results(db: sqlite3.Connection) -> list[str]:
    counts = {
        t: dict(db.execute(f"SELECT job_id, COUNT(*) FROM {t} GROUP BY job_id"))
        for t in ("metrics", "curves")
    }
    bad = []
    for job_id, info in db.execute("SELECT job_id, info FROM jobs WHERE status = 'done'"):
        try:
            want = json.loads(info).get(RESULT_ROWS)
        except (TypeError, AttributeError, json.JSONDecodeError):
            continue  # said by _json_problems
        if not isinstance(want, list) or len(want) != 2:
            continue  # recorded before the count was kept: nothing to compare
        got = [counts["metrics"].get(job_id, 0), counts["curves"].get(job_id, 0)]
        if got != want:
            bad.append(
                f"job {job_id}: {got[0]} of {want[0]} metric rows, {got[1]} of {want[1]} curve rows"
            )
    return [f"done jobs without all their results: {len(bad)} (first: {bad[0]})"] if bad else []


def check_version(path: Path, uri: str | None = None) -> None:
    """Refuse a file that is not a store of this schema, before anything writes to it (a
    plain connection that only reads, whose -wal and -shm files go when it closes).

    Args:
      path: the store file.
      uri: the SQLite URI to open it with (read-only media), or None.

    Returns:
      None.

    Raises:
      InputError: not a biris store, or one of another schema version.
    """
    try:
        db = sqlite3.connect(uri or path, uri=uri is not None)
        try:
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master")}
            row = None
            if "meta" in tables:
                row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        finally:
            db.close()
    except sqlite3.DatabaseError as err:
        with open(path, "rb") as f:
            if f.read(16) != b"SQLite format 3\x00":
                raise InputError(f"{path} is not a biris store ({err})") from None
        raise InputError(
            f"store {str(path)!r} is damaged ({err}); restore it from a copy or an export "
            "(biris import)"
        ) from None
    if row is None or row[0] != str(SCHEMA_VERSION):
        got = "none" if row is None else row[0]
        raise InputError(
            f"{path} was written by an incompatible version of biris (store schema {got}, "
            f"this version reads schema {SCHEMA_VERSION}); use a new store file"
        )
    missing = [t for t in TABLES if t not in tables]
    if missing:
        raise InputError(
            f"store {str(path)!r} is damaged (no table {', '.join(missing)}); restore it from "
            "a copy or an export (biris import)"
        )


def check_not_empty(path: Path) -> None:
    """Refuse a file of 0 bytes (e.g. made by ``touch`` or a copy cut short), unless its
    -wal file beside it holds what it has not taken in yet.

    Args:
      path: the store file.

    Returns:
      None.

    Raises:
      InputError: the file is empty.
    """
    wal = Path(f"{path}-wal")
    if path.stat().st_size == 0 and not (wal.is_file() and wal.stat().st_size > 0):
        raise InputError(
            f"store {str(path)!r} is an empty file (0 bytes), not a biris store; remove it, "
            "or give a new path (biris makes the store there)"
        )
