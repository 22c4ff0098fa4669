"""Opening a store's SQLite file, and its transactions: the plumbing under ``Store``.

``connect`` refuses what is not a store of this version before SQLite touches it (a
folder, an empty file, another schema version, a read-only file that a writer needs),
makes a new store whole or not at all, and opens a read-only one as it is.
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

from biris._checks import check_output_file
from biris.errors import InputError
from biris.experiments._interrupt import leftovers
from biris.experiments.schema import (
    SCHEMA_SQL,
    SCHEMA_VERSION,
    DiskFull,
    check_not_empty,
    check_version,
    is_disk_full,
)


def connect(path: str, *, create: bool, readonly: bool) -> tuple[sqlite3.Connection, bool]:
    """Open (or make) the store file at ``path``, its schema in place.

    Args:
      path: the store file, or ``":memory:"``.
      create: make the file (and its folders) when it is missing; else refuse.
      readonly: the caller only reads: a file this process may not write is then opened
        read-only, as it is, rather than refused.

    Returns:
      ``(connection, opened_read_only)``.

    Raises:
      InputError: naming the store and what is wrong with it (``DiskFull`` for a full disk).
    """
    target, made, opened_readonly = path, [], False
    if path != ":memory:":
        p = Path(path)
        if not p.exists() and not create:
            left = leftovers(p, "import")
            raise InputError(
                f"store {path!r} does not exist"
                + (" (an import into it was cut short: run biris import again)" if left else "")
            )
        if p.exists():
            opened_readonly = _check_existing(p, path, readonly)
            if opened_readonly:  # no -shm/-wal files can be made beside it: read as is
                target = p.resolve().as_uri() + "?mode=ro&immutable=1"
            check_version(p, target if opened_readonly else None)
        else:
            check_output_file("store", p)
            made = [p, *(d for d in p.parents if not d.exists())]  # removed on a failure
            p.parent.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(target, timeout=60, isolation_level=None, uri=opened_readonly)
    db.row_factory = sqlite3.Row
    if opened_readonly:
        return db, True
    try:
        _set_up(db, path)
    except (sqlite3.DatabaseError, InputError) as err:
        db.close()
        if made:  # e.g. a full disk: no half-made store stays behind
            _remove_made(made)
            if isinstance(err, DiskFull) or is_disk_full(err):
                raise DiskFull(
                    f"cannot make the store {path!r}: the disk is full; nothing was "
                    "written: free some space and run the command again"
                ) from None
        raise damaged_error(path, err) from None
    return db, False


def _check_existing(p: Path, path: str, readonly: bool) -> bool:
    """An existing store file: a non-empty file, writable unless only read. Returns
    whether it must be opened read-only."""
    if not p.is_file():
        raise InputError(f"store {path!r} is a folder, not a store file")
    check_not_empty(p)
    writable = _writable(p)
    if not writable and not readonly:
        raise InputError(
            f"store {path!r} is read-only (read-only media or no write "
            "permission); status, export and report read it, to run a sweep "
            "into it copy it somewhere writable"
        )
    return not writable


def _set_up(db: sqlite3.Connection, path: str) -> None:
    """The journal, the pragmas and the schema of a store opened for writing."""
    if path != ":memory:":
        db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=NORMAL")
    db.execute("PRAGMA foreign_keys=ON")
    with Transaction(db, lambda err: damaged_error(path, err)):
        for stmt in SCHEMA_SQL.strip().split(";\n"):
            if stmt.strip():
                db.execute(stmt)
        db.execute(
            "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
        )


def damaged_error(path: str, err: Exception) -> Exception:
    """The one-line error for a store that SQLite (or its JSON) cannot read, or whose disk
    is full; other database errors (a bug, a locked file) are returned as they are.

    Args:
      path: the store file.
      err: the exception a read or a write of the store raised.

    Returns:
      an ``InputError`` that says what is wrong, or ``err`` itself.
    """
    if type(err) is sqlite3.DatabaseError or isinstance(err, json.JSONDecodeError):
        return InputError(
            f"store {path!r} is damaged ({err}); restore it from a copy or an export (biris import)"
        )
    if is_disk_full(err):
        return DiskFull(
            f"store {path!r}: the disk is full (SQLite: {err}); the store is intact, "
            "without the change that did not fit: free some space and run the command again"
        )
    return err


def _remove_made(made: list[Path]) -> None:
    """A store file this process made (with its -wal and -shm), then the folders made for
    it, as long as they are empty."""
    for suffix in ("", "-wal", "-shm"):
        Path(f"{made[0]}{suffix}").unlink(missing_ok=True)
    for folder in made[1:]:
        try:
            folder.rmdir()
        except OSError:
            break


def _writable(path: Path) -> bool:
    """A store file this process may write, with its folder (for the -wal and -shm files)."""
    read_only_fs = hasattr(os, "statvfs") and os.statvfs(path).f_flag & os.ST_RDONLY
    folder = path.resolve().parent
    return not read_only_fs and os.access(path, os.W_OK) and os.access(folder, os.W_OK | os.X_OK)


class Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` on an exception. SQLite rolls
    some failed statements back itself (a full disk): then the rollback is skipped, and
    the error that caused it is the one raised (as the store's ``damaged`` words it)."""

    def __init__(self, db: sqlite3.Connection, damaged):
        """Args:
        db: the connection.
        damaged: maps an error to the one the store raises (``damaged_error``).
        """
        self.db, self.damaged = db, damaged

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                self.db.execute("COMMIT")
                return False
            except sqlite3.OperationalError as err:
                exc = err
        if self.db.in_transaction:
            try:
                self.db.execute("ROLLBACK")
            except sqlite3.OperationalError:
                pass  # the error that made the rollback is the one to tell
        if exc is not None and is_disk_full(exc):
            raise self.damaged(exc) from None
        if exc_type is None:
            raise exc
        return False
