"""The results store: one SQLite file (WAL journal), one row per job.

Tables
- ``meta``: the schema version (a store of another version is refused, untouched).
- ``jobs``: keyed by the job id (a hash of kind, full parameters, seeds and the kind's
  code version); status pending / running / done / failed, the error text of a failure,
  timings, the git revision and the host that ran it.
- ``sweep_jobs``: which sweeps hold which jobs; ``sweeps``: each sweep's expanded spec.
- ``metrics`` (job, variant, seed, name, value) and ``curves`` (... step, value).

Only the runner's process writes, and a finished job's metrics, curves and status go in
one transaction: a run killed at any moment leaves either nothing of a job or all of it.
Jobs left ``running`` by a dead process count as pending on the next run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import sqlite3
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

from biris._checks import check_output_file
from biris.errors import InputError
from biris.experiments.kinds import JobResult
from biris.experiments.sweep import Job, Sweep, canonical_json, check_sweep_name, did_you_mean

SCHEMA_VERSION = 1
"""The store's schema version, kept in its ``meta`` table: a store of another is refused."""
STATUSES = ("pending", "running", "done", "failed")
"""The states of a job: pending, running, done, failed."""
TABLES = ("jobs", "sweep_jobs", "sweeps", "metrics", "curves")
"""The tables of a store, as ``export`` writes them."""

_SCHEMA = """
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
"""The columns of each table, in the order ``rows`` and ``export`` give them."""


def _real(v: float):
    """SQLite stores NaN as NULL; keep NaN and the infinities apart as text-free REALs."""
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _owner_alive(owner: str | None) -> bool:
    if not owner:
        return False
    host, _, pid = owner.rpartition(":")
    if host != socket.gethostname():
        return True  # another machine's worker: assume alive, never steal its job
    try:
        os.kill(int(pid), 0)
    except (ProcessLookupError, ValueError):
        return False
    except PermissionError:
        pass
    return True


class Store:
    """A results store at ``path`` (created if missing; ``":memory:"`` for a scratch one).

    ``readonly``: for a command that only reads (status, export, report): a store this
    process may not write (read-only media, a file of another user) is then read as it is,
    rather than refused. Without it, such a store is refused with an ``InputError``.
    """

    def __init__(self, path: str | os.PathLike, *, create: bool = True, readonly: bool = False):
        self.path = str(path)
        self.readonly = False  # True: opened read-only, as the file cannot be written
        target = self.path
        if self.path != ":memory:":
            p = Path(self.path)
            if not p.exists() and not create:
                raise InputError(f"store {self.path!r} does not exist")
            if p.exists():
                if not p.is_file():
                    raise InputError(f"store {self.path!r} is a folder, not a store file")
                writable = _writable(p)
                if not writable and not readonly:
                    raise InputError(
                        f"store {self.path!r} is read-only (read-only media or no write "
                        "permission); status, export and report read it, to run a sweep "
                        "into it copy it somewhere writable"
                    )
                self.readonly = not writable
                if self.readonly:  # no -shm/-wal files can be made beside it: read as is
                    target = p.resolve().as_uri() + "?mode=ro&immutable=1"
                _check_version(p, target if self.readonly else None)
            else:
                check_output_file("store", p)
                p.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(target, timeout=60, isolation_level=None, uri=self.readonly)
        self.db.row_factory = sqlite3.Row
        try:
            if self.readonly:
                return
            if self.path != ":memory:":
                self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.execute("PRAGMA foreign_keys=ON")
            with self.transaction():
                for stmt in _SCHEMA.strip().split(";\n"):
                    if stmt.strip():
                        self.db.execute(stmt)
                self.db.execute(
                    "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                    (str(SCHEMA_VERSION),),
                )
        except sqlite3.DatabaseError as err:
            self.db.close()
            raise self.damaged(err) from None

    def damaged(self, err: Exception) -> Exception:
        """The one-line error for a store that SQLite (or its JSON) cannot read.

        Other database errors (a bug, a locked file) are returned as they are.

        Args:
          err: the error raised while reading.

        Returns:
          An ``InputError`` naming the store, or ``err``.
        """
        if type(err) is sqlite3.DatabaseError or isinstance(err, json.JSONDecodeError):
            return InputError(
                f"store {self.path!r} is damaged ({err}); restore it from a copy or an "
                "export (biris import)"
            )
        return err

    # ---- plumbing --------------------------------------------------------------------

    def transaction(self):
        """A context manager: the statements inside commit together or not at all.

        Returns:
          The transaction (``with store.transaction(): ...``).
        """
        return _Transaction(self.db)

    def close(self) -> None:
        """Close the database connection."""
        self.db.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        if exc is not None and self.damaged(exc) is not exc:
            raise self.damaged(exc) from None
        return False

    # ---- writing ---------------------------------------------------------------------

    def add_sweep(self, sweep: Sweep) -> None:
        """Register a sweep and its jobs; jobs already in the store keep their rows.

        Args:
          sweep: the expanded ``Sweep``.
        """
        with self.transaction():
            self.db.execute(
                "INSERT INTO sweeps VALUES (?, ?, ?, ?) ON CONFLICT(sweep) DO UPDATE SET "
                "kind = excluded.kind, layout = excluded.layout, spec = excluded.spec",
                (sweep.name, sweep.kind, sweep.layout, canonical_json(sweep.spec)),
            )
            self.db.execute("DELETE FROM sweep_jobs WHERE sweep = ?", (sweep.name,))
            for i, job in enumerate(sweep.jobs):
                self.db.execute(
                    "INSERT OR IGNORE INTO jobs (job_id, kind, label, params, seeds, version, "
                    "status) VALUES (?, ?, ?, ?, ?, ?, 'pending')",
                    (
                        job.job_id,
                        job.kind,
                        job.label,
                        canonical_json(job.params),
                        canonical_json(list(job.seeds)),
                        job.version,
                    ),
                )
                self.db.execute(
                    "INSERT INTO sweep_jobs VALUES (?, ?, ?)", (sweep.name, job.job_id, i)
                )

    def claim(self, job: Job) -> bool:
        """Mark a job running (by this process) unless it is done or another live process holds it.

        Args:
          job: the ``Job``.

        Returns:
          Whether this process should run it.
        """
        with self.transaction():
            row = self.db.execute(
                "SELECT status, owner FROM jobs WHERE job_id = ?", (job.job_id,)
            ).fetchone()
            if row is None or row["status"] == "done":
                return False
            if row["status"] == "running" and row["owner"] != _owner():
                if _owner_alive(row["owner"]):
                    return False
            self.db.execute(
                "UPDATE jobs SET status = 'running', owner = ?, started = ?, error = NULL, "
                "attempts = attempts + 1 WHERE job_id = ?",
                (_owner(), time.time(), job.job_id),
            )
            return True

    def record(self, job: Job, result: JobResult, git_revision: str | None = None) -> None:
        """A finished job: its metrics, curves and status in one transaction.

        Args:
          job: the ``Job``.
          result: what its kind's ``run`` returned.
          git_revision: the code's revision, stored with the job (None: unknown).
        """
        with self.transaction():
            for table in ("metrics", "curves"):
                self.db.execute(f"DELETE FROM {table} WHERE job_id = ?", (job.job_id,))
            self.db.executemany(
                "INSERT INTO metrics VALUES (?, ?, ?, ?, ?)",
                [(job.job_id, v, int(s), n, _real(x)) for v, s, n, x in result.metrics],
            )
            self.db.executemany(
                "INSERT INTO curves VALUES (?, ?, ?, ?, ?, ?)",
                [(job.job_id, v, int(s), n, int(t), _real(x)) for v, s, n, t, x in result.curves],
            )
            self.db.execute(
                "UPDATE jobs SET status = 'done', error = NULL, owner = NULL, finished = ?, "
                "wall_s = ?, info = ?, git_revision = ? WHERE job_id = ?",
                (
                    time.time(),
                    _real(result.info.get("wall_s")),
                    canonical_json(result.info),
                    git_revision,
                    job.job_id,
                ),
            )

    def fail(self, job: Job, error: str) -> None:
        """Record a job as failed, with its error (the next run retries it).

        Args:
          job: the ``Job``.
          error: the error's text (its traceback).
        """
        with self.transaction():
            self.db.execute(
                "UPDATE jobs SET status = 'failed', error = ?, owner = NULL, finished = ? "
                "WHERE job_id = ?",
                (error, time.time(), job.job_id),
            )

    def release(self, job: Job) -> None:
        """Back to pending (a job this process claimed but did not run to the end).

        Args:
          job: the ``Job``.
        """
        with self.transaction():
            self.db.execute(  # only while this process holds it, not another's
                "UPDATE jobs SET status = 'pending', owner = NULL WHERE job_id = ? AND "
                "status = 'running' AND owner = ?",
                (job.job_id, _owner()),
            )

    def forget(self, sweep: str) -> int:
        """Drop a sweep (e.g. one a larger sweep supersedes).

        Its jobs stay, also for the other sweeps that hold them, until ``prune``.

        Args:
          sweep: the sweep's name.

        Returns:
          How many jobs it held.
        """
        names = [r["sweep"] for r in self.db.execute("SELECT sweep FROM sweeps")]
        if sweep not in names:
            raise InputError(
                f"no sweep {sweep!r} in this store{did_you_mean(sweep, names)}; it holds: "
                + (", ".join(sorted(names)) or "none")
            )
        with self.transaction():
            n = self.db.execute(
                "SELECT COUNT(*) FROM sweep_jobs WHERE sweep = ?", (sweep,)
            ).fetchone()[0]
            self.db.execute("DELETE FROM sweep_jobs WHERE sweep = ?", (sweep,))
            self.db.execute("DELETE FROM sweeps WHERE sweep = ?", (sweep,))
        return n

    def prune(self) -> int:
        """Delete the jobs no sweep holds any more (e.g. older code versions of a job), with their
        metrics and curves.

        Returns:
          How many jobs went.
        """
        orphan = "SELECT job_id FROM jobs WHERE job_id NOT IN (SELECT job_id FROM sweep_jobs)"
        with self.transaction():
            n = len(self.db.execute(orphan).fetchall())
            for table in ("metrics", "curves"):
                self.db.execute(f"DELETE FROM {table} WHERE job_id IN ({orphan})")
            self.db.execute(f"DELETE FROM jobs WHERE job_id IN ({orphan})")
        return n

    # ---- reading ---------------------------------------------------------------------

    def status(self, job_ids: Iterable[str] | None = None) -> dict[str, str]:
        """Each job's state.

        Args:
          job_ids: the jobs to look up (default: every job in the store).

        Returns:
          ``{job id: status}`` of the jobs the store holds.
        """
        rows = self.db.execute("SELECT job_id, status FROM jobs").fetchall()
        out = {r["job_id"]: r["status"] for r in rows}
        return out if job_ids is None else {j: out[j] for j in job_ids if j in out}

    def running_elsewhere(self, job_ids: Iterable[str]) -> int:
        """How many of these jobs another live process is running.

        Args:
          job_ids: the jobs.

        Returns:
          Their number.
        """
        ids = set(job_ids)
        rows = self.db.execute("SELECT job_id, owner FROM jobs WHERE status = 'running'")
        return sum(
            r["job_id"] in ids and r["owner"] != _owner() and _owner_alive(r["owner"]) for r in rows
        )

    def counts(self, sweep: str | None = None) -> dict[str, int]:
        """How many jobs are in each state.

        Args:
          sweep: count the jobs of this sweep only (default: all).

        Returns:
          ``{status: count}`` for every state of ``STATUSES``.
        """
        q = "SELECT status, COUNT(*) AS n FROM jobs"
        args: tuple = ()
        if sweep is not None:
            q += " WHERE job_id IN (SELECT job_id FROM sweep_jobs WHERE sweep = ?)"
            args = (sweep,)
        got = {r["status"]: r["n"] for r in self.db.execute(q + " GROUP BY status", args)}
        return {s: got.get(s, 0) for s in STATUSES}

    def sweeps(self) -> list[dict]:
        """Every sweep the store holds, by name.

        Returns:
          One dict per sweep: its columns, with ``spec`` parsed from JSON.
        """
        rows = self.db.execute("SELECT * FROM sweeps ORDER BY sweep").fetchall()
        return [dict(r) | {"spec": json.loads(r["spec"])} for r in rows]

    def jobs(self, sweep: str | None = None, status: str | None = None) -> list[dict]:
        """The jobs of a sweep (in its order) or of the store, with their JSON fields parsed.

        Args:
          sweep: the sweep's name (default: every job, by id).
          status: only jobs in this state.

        Returns:
          One dict per job: ``job_id``, ``kind``, ``label``, ``params``, ``seeds``, ``status``,
          ``info``, ``error``, ...
        """
        q, args = "SELECT j.* FROM jobs j", []
        if sweep is not None:
            q += " JOIN sweep_jobs s ON s.job_id = j.job_id WHERE s.sweep = ?"
            args.append(sweep)
        if status is not None:
            q += (" AND" if sweep is not None else " WHERE") + " j.status = ?"
            args.append(status)
        q += " ORDER BY s.position" if sweep is not None else " ORDER BY j.job_id"
        out = []
        for r in self.db.execute(q, args):
            d = dict(r)
            d["params"] = json.loads(d["params"])
            d["seeds"] = json.loads(d["seeds"])
            d["info"] = json.loads(d["info"]) if d["info"] else {}
            out.append(d)
        return out

    def metrics(self, job_id: str) -> list[sqlite3.Row]:
        """The metrics of a job.

        Args:
          job_id: the job.

        Returns:
          Rows of ``(variant, seed, name, value)``, sorted.
        """
        return self.db.execute(
            "SELECT variant, seed, name, value FROM metrics WHERE job_id = ? "
            "ORDER BY variant, seed, name",
            (job_id,),
        ).fetchall()

    def curves(self, job_id: str) -> list[sqlite3.Row]:
        """The curves of a job.

        Args:
          job_id: the job.

        Returns:
          Rows of ``(variant, seed, name, step, value)``, sorted.
        """
        return self.db.execute(
            "SELECT variant, seed, name, step, value FROM curves WHERE job_id = ? "
            "ORDER BY variant, seed, name, step",
            (job_id,),
        ).fetchall()

    def rows(self, table: str, columns: Sequence[str] | None = None) -> list[tuple]:
        """Every row of a table, sorted by its columns.

        Args:
          table: one of ``COLUMNS``.
          columns: the columns to read (default: all).

        Returns:
          The rows, as tuples.
        """
        if table not in COLUMNS:
            raise InputError(f"table must be one of {tuple(COLUMNS)}, got {table!r}")
        cols = columns or COLUMNS[table]
        key = ", ".join(c for c in COLUMNS[table] if c in cols)
        return [tuple(r) for r in self.db.execute(f"SELECT {key} FROM {table} ORDER BY {key}")]

    # ---- export / import -------------------------------------------------------------

    def export(
        self, out_dir: str | os.PathLike, fmt: str = "csv", digits: int | None = None
    ) -> list[Path]:
        """Every table as ``<table>.csv`` (or ``.parquet``) in ``out_dir``, atomically.

        In CSV, ``metrics.csv`` is wide: one row per (job, variant, seed), one column per
        metric name (empty: the run has no such metric; ``nan``: it is NaN), which makes it
        several times smaller than one row per value.

        Args:
          out_dir: the folder (created if missing).
          fmt: ``"csv"`` or ``"parquet"``.
          digits: CSV floats with this many significant digits (None: exactly, by ``repr``).

        Returns:
          The files written.
        """
        check_export_options(fmt, digits)
        out = Path(out_dir)
        tables = {table: self.rows(table) for table in TABLES}  # all read before any write
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for table, rows in tables.items():
            path = out / f"{table}.{fmt}"
            tmp = path.with_name(path.name + ".tmp")
            if fmt == "csv":
                header, body = COLUMNS[table], rows
                if table == "metrics":
                    header, body = _wide(rows)
                with tmp.open("w", newline="") as f:
                    w = csv.writer(f)
                    w.writerow(header)
                    w.writerows([_csv_cell(v, digits) for v in r] for r in body)
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq

                cols = list(zip(*rows)) if rows else [[] for _ in COLUMNS[table]]
                arrays = {c: list(v) for c, v in zip(COLUMNS[table], cols)}
                pq.write_table(pa.table(arrays), tmp)
            tmp.replace(path)
            written.append(path)
        return written

    @classmethod
    def from_export(cls, src: str | os.PathLike, path: str | os.PathLike = ":memory:") -> Store:
        """A store holding the tables of a CSV export.

        Every row is checked before it goes in (its number of fields, numbers, JSON, job
        status, sweep names, no duplicate): a hand-edited or truncated file is refused with an
        ``InputError`` naming the file and the row. The caller removes a store file that a
        refused export leaves (``biris import`` does).

        Args:
          src: the folder ``export`` wrote.
          path: the new store's file (default: in memory).

        Returns:
          The open ``Store``.
        """
        src = Path(src)
        missing = [t for t in TABLES if not (src / f"{t}.csv").is_file()]
        if missing:
            raise InputError(
                f"{src} is not a store export: missing {', '.join(m + '.csv' for m in missing)}"
            )
        if str(path) != ":memory:" and Path(path).exists():
            raise InputError(f"{path} exists; import into a new file")
        store = cls(path)
        try:
            with store.transaction():
                for table in TABLES:
                    _import_table(store.db, src / f"{table}.csv", table)
                # an export is a snapshot: no process of it runs in the new store
                store.db.execute(
                    "UPDATE jobs SET status = 'pending', owner = NULL WHERE status = 'running'"
                )
        except BaseException:
            store.close()
            raise
        return store


def _import_table(db: sqlite3.Connection, file: Path, table: str) -> None:
    """One CSV file of an export into ``table``, each row checked (``_ExportRows``)."""
    with file.open("rb") as f:  # a file cut short ends without its line end
        f.seek(max(file.stat().st_size - 1, 0))
        text_end = f.read(1)
    with file.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise InputError(f"{file}: empty file (an export has a header row)")
        want = COLUMNS[table] if table != "metrics" else _WIDE_KEYS
        got = tuple(header) if table != "metrics" else tuple(header[:3])
        if got != want:
            raise InputError(
                f"{file}: columns {header} are not those of this version's store export "
                f"(starting {list(want)})"
            )
        if text_end not in (b"\n", b"\r"):
            raise InputError(f"{file}: truncated (its last row has no line end); re-export it")
        rows = _ExportRows(file, table, header, reader)
        marks = ", ".join("?" * len(COLUMNS[table]))
        try:
            db.executemany(f"INSERT INTO {table} VALUES ({marks})", rows)
        except sqlite3.IntegrityError as err:  # the row the insert was at when it failed
            what = "a duplicate row" if "UNIQUE" in str(err) else str(err)
            raise InputError(f"{file}, row {rows.line}: {what} ({err})") from None


class _ExportRows:
    """The checked rows of one exported table, as the store's columns (``line``: the CSV
    line of the row last given, which names the row an insert refuses)."""

    def __init__(self, file: Path, table: str, header: list[str], reader):
        self.file, self.table, self.header, self.reader = file, table, header, reader
        self.line = 1

    def _error(self, what: str) -> InputError:
        return InputError(f"{self.file}, row {self.line}: {what}")

    def __iter__(self):
        for r in self.reader:
            self.line = self.reader.line_num
            if len(r) != len(self.header):
                raise self._error(
                    f"{len(r)} fields, the header has {len(self.header)} (a short, long or cut row)"
                )
            if self.table == "metrics":
                yield from self._long(r)
            else:
                yield [self._cell(c, v) for c, v in zip(self.header, r)]

    def _number(self, column: str, text: str, kind):
        try:
            return kind(text)
        except ValueError:
            noun = "an integer" if kind is int else "a number"
            raise self._error(f"{column} must be {noun}, got {text!r}") from None

    def _cell(self, column: str, text: str):
        if text == "":
            return None
        if column in _NUMERIC:
            return self._number(column, text, int)
        if column in _FLOATS:
            return self._number(column, text, float)
        if column == "status" and text not in STATUSES:
            raise self._error(f"status must be one of {', '.join(STATUSES)}, got {text!r}")
        if column == "sweep":
            check_sweep_name(text, f"{self.file}, row {self.line}")
        if column in _JSON:
            try:
                value = json.loads(text)
            except json.JSONDecodeError as err:
                raise self._error(f"{column} is not valid JSON ({err})") from None
            if not isinstance(value, _JSON[column]):
                raise self._error(
                    f"{column} must be a JSON {_JSON[column].__name__}, got {text[:40]!r}"
                )
        return text

    def _long(self, r):
        job, variant = r[0], r[1]
        seed = self._number("seed", r[2], int)
        for name, text in zip(self.header[3:], r[3:]):
            if text != "":
                v = self._number(name, text, float)
                yield (job, variant, seed, name, None if math.isnan(v) else v)


_JSON = {"params": dict, "seeds": list, "info": dict, "spec": dict}


_WIDE_KEYS = ("job_id", "variant", "seed")


def _wide(rows):
    """Long metric rows (job, variant, seed, name, value) as a wide table."""
    names = sorted({r[3] for r in rows})
    col = {n: 3 + i for i, n in enumerate(names)}
    out: dict[tuple, list] = {}
    for job, variant, seed, name, value in rows:
        row = out.setdefault((job, variant, seed), [job, variant, seed] + [""] * len(names))
        row[col[name]] = math.nan if value is None else value
    return (*_WIDE_KEYS, *names), [out[k] for k in sorted(out)]


_NUMERIC = {"seed", "step", "position", "attempts"}
_FLOATS = {"value", "started", "finished", "wall_s"}


def _csv_cell(v, digits: int | None = None):
    if v is None:
        return ""
    if isinstance(v, float):
        if digits is not None and math.isfinite(v):
            return f"{v:.{digits}g}"
        return repr(v)  # round-trips exactly
    return v


def check_export_options(fmt: str = "csv", digits: int | None = None) -> None:
    """Check ``biris export``'s options before anything is written.

    Args:
      fmt: ``"csv"`` or ``"parquet"``.
      digits: significant digits of CSV floats, in [1, 17], or None (exact).

    Raises:
      InputError: naming the option.
    """
    if fmt not in ("csv", "parquet"):
        raise InputError(f"format must be 'csv' or 'parquet', got {fmt!r}")
    if digits is not None and (isinstance(digits, bool) or not 1 <= int(digits) <= 17):
        raise InputError(f"digits must be an integer in [1, 17], got {digits}")


def _writable(path: Path) -> bool:
    """A store file this process may write, with its folder (for the -wal and -shm files)."""
    read_only_fs = hasattr(os, "statvfs") and os.statvfs(path).f_flag & os.ST_RDONLY
    folder = path.resolve().parent
    return not read_only_fs and os.access(path, os.W_OK) and os.access(folder, os.W_OK | os.X_OK)


def _check_version(path: Path, uri: str | None = None) -> None:
    """Refuse a file that is not a store of this schema, before anything writes to it (a
    plain connection that only reads, whose -wal and -shm files go when it closes)."""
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


class _Transaction:
    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, exc_type, exc, tb):
        self.db.execute("COMMIT" if exc_type is None else "ROLLBACK")
        return False
