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

``Store.check`` is the one integrity check that ``biris status``, ``sweep``, ``export``
and ``report`` run first: SQLite's own, then biris's invariants (see ``invariants``).
Export and import (CSV, Parquet, the manifest) live in ``biris.experiments.export``.
"""

from __future__ import annotations

import json
import math
import os
import socket
import sqlite3
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

from biris.errors import InputError
from biris.experiments._sqlite import Transaction, connect, damaged_error
from biris.experiments.kinds import JobResult, current_name
from biris.experiments.schema import (
    COLUMNS,
    RESULT_ROWS,
    SCHEMA_VERSION,
    STATUSES,
    TABLES,
    invariants,
)
from biris.experiments.sweep import Job, Sweep, canonical_json, did_you_mean

# the tables, their columns and the checks of a store live in biris.experiments.schema
__all__ = ["COLUMNS", "RESULT_ROWS", "SCHEMA_VERSION", "STATUSES", "TABLES", "Store"]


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
        # readonly: True when opened read-only, as the file cannot be written
        self.db, self.readonly = connect(self.path, create=create, readonly=readonly)

    def damaged(self, err: Exception) -> Exception:
        """The one-line error for a store that SQLite (or its JSON) cannot read, or whose
        disk is full; other database errors (a bug, a locked file) are returned as they
        are.

        Args:
          err: the exception a read or a write of the store raised.

        Returns:
          an ``InputError`` that says what is wrong, or ``err`` itself.
        """
        return damaged_error(self.path, err)

    # ---- plumbing --------------------------------------------------------------------

    def transaction(self):
        """A context manager: the statements inside commit together or not at all.

        Returns:
          The transaction (``with store.transaction(): ...``).
        """
        return Transaction(self.db, self.damaged)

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
        """A finished job: its metrics, curves and status in one transaction; its info
        keeps how many of each it has (``RESULT_ROWS``), for ``check``.

        Args:
          job: the job, claimed by this process.
          result: what it gave back.
          git_revision: the revision of the code that ran it.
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
                    canonical_json(
                        result.info | {RESULT_ROWS: [len(result.metrics), len(result.curves)]}
                    ),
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
          One dict per sweep: its columns, with ``spec`` parsed from JSON and ``kind`` the
          kind's current name (``current_name``: a store may hold a former one).
        """
        rows = self.db.execute("SELECT * FROM sweeps ORDER BY sweep").fetchall()
        return [
            dict(r) | {"kind": current_name(r["kind"]), "spec": json.loads(r["spec"])} for r in rows
        ]

    def jobs(self, sweep: str | None = None, status: str | None = None) -> list[dict]:
        """The jobs of a sweep (in its order) or of the store, with their JSON fields parsed.

        Args:
          sweep: the sweep's name (default: every job, by id).
          status: only jobs in this state.

        Returns:
          One dict per job: ``job_id``, ``kind`` (its current name, as ``current_name``
          gives it), ``label``, ``params``, ``seeds``, ``status``, ``info``, ``error``, ...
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
            d["kind"] = current_name(d["kind"])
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

    # ---- integrity -------------------------------------------------------------------

    def check(self, name: str | None = None, advice: str | None = None) -> None:
        """Refuse a damaged store before anything reads or writes its results: SQLite's
        integrity check, then biris's own invariants (``invariants``). ``biris status``,
        ``sweep``, ``export``, ``report`` and ``import`` all run it.

        Args:
          name: what the message calls the store (default: ``store '<path>'``).
          advice: what the message says to do (default: restore it).

        Raises:
          InputError: naming the store and what is wrong (the first few problems).
        """
        name = name or f"store {self.path!r}"
        try:
            # one read transaction: one snapshot, whatever other sweeps commit meanwhile
            self.db.execute("BEGIN")
            try:
                memory = self.path == ":memory:"  # an export read: no pages on disk to damage
                sqlite_says = [] if memory else self.db.execute("PRAGMA integrity_check(3)")
                problems = [
                    f"SQLite's integrity check: {r[0]}" for r in sqlite_says if r[0] != "ok"
                ]
                problems = problems or invariants(self.db)
            finally:
                if self.db.in_transaction:
                    self.db.execute("ROLLBACK")
        except sqlite3.DatabaseError as err:
            raise self.damaged(err) from None
        if problems:
            more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
            advice = advice or "restore it from a copy or an earlier export (biris import)"
            raise InputError(f"{name} is damaged: {'; '.join(problems[:3])}{more}; {advice}")

    # ---- export / import (biris.experiments.export) ----------------------------------

    def export(
        self, out_dir: str | os.PathLike, fmt: str = "csv", digits: int | None = None
    ) -> list[Path]:
        """Every table as ``<table>.csv`` (or ``.parquet``) and a ``manifest.json``, in a
        new folder that replaces ``out_dir`` whole at the end (see
        ``biris.experiments.export.export_store``).

        Args:
          out_dir: the export's folder: new, empty, or an earlier export.
          fmt: "csv" or "parquet".
          digits: CSV: significant digits of floats (default: exact).

        Returns:
          the files written.
        """
        from biris.experiments.export import export_store

        return export_store(self, out_dir, fmt, digits)

    @classmethod
    def from_export(cls, src: str | os.PathLike, path: str | os.PathLike = ":memory:") -> Store:
        """A store (in memory by default) holding the tables of a CSV export, every row,
        the manifest and the store checked (see ``biris.experiments.importing``).

        Args:
          src: the export's folder.
          path: the new store file (must not exist), made whole or not at all.

        Returns:
          the store, open.
        """
        from biris.experiments.importing import import_export

        return import_export(cls, src, path)
