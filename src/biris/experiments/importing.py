"""An export read back (``biris import``, ``biris report DIR``): a store in memory, or a
new store file made whole or not at all.

Reading (``import_export``): every row is checked as it goes in (its number of fields,
numbers, JSON, job status, sweep names, no duplicate), each file is compared with the
manifest (rows and sha256: files of two exports, or one cut short, are refused, naming
the file), then the store as a whole (``Store.check``). An export without a manifest
(biris wrote none before format 1) is read with the rows and the store checked alone.
A store file is built under a temporary name beside the target and renamed into place
when complete; SIGTERM and Ctrl-C remove it, and the next import removes one that a
SIGKILL left.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import hashlib
import io
import json
import math
import os
import sqlite3
from pathlib import Path

from biris.errors import InputError
from biris.experiments._interrupt import (
    leftovers,
    pause_point,
    sigterm_as_interrupt,
    temporary_beside,
)
from biris.experiments.export import EXPORT_VERSION, MANIFEST, WIDE_KEYS, fsync_dir
from biris.experiments.schema import COLUMNS, STATUSES, TABLES, DiskFull
from biris.experiments.sweep import check_sweep_name


def import_export(store_class, src: str | os.PathLike, path: str | os.PathLike = ":memory:"):
    """A store (in memory by default) holding the tables of a CSV export, every row, the
    manifest and the store checked (see the module's notes): a hand-edited, truncated or
    mixed export is refused with an ``InputError`` naming the file (and the row).

    Args:
      store_class: ``Store`` (``Store.from_export`` passes itself: this module reads
        files, the store module owns the store).
      src: the export's folder.
      path: the new store file (must not exist): built under a temporary name beside it
        and renamed into place only when complete.

    Returns:
      the store, open.
    """
    src = Path(src)
    files = read_manifest(src)
    missing = [t for t in TABLES if not (src / f"{t}.csv").is_file()]
    if missing:
        raise InputError(
            f"{src} is not a store export: missing {', '.join(m + '.csv' for m in missing)}"
        )
    if str(path) == ":memory:":
        store = store_class(":memory:")
        try:
            _fill(store, src, files)
        except BaseException:
            store.close()
            raise
        return store
    target = Path(path)
    if target.exists():
        raise InputError(f"{path} exists; import into a new store file")
    for old in leftovers(target, "import"):
        old.unlink(missing_ok=True)
    tmp = temporary_beside(target, "import")
    made = [d for d in target.parents if not d.exists()]  # removed again on a failure
    try:
        with sigterm_as_interrupt():
            store = store_class(tmp)
            try:
                _fill(store, src, files)
                store.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            finally:
                store.close()  # the last connection: SQLite removes the -wal and -shm
            pause_point("import-rename")
            _link_into_place(tmp, target)
    except BaseException as err:
        for suffix in ("", "-wal", "-shm"):
            Path(f"{tmp}{suffix}").unlink(missing_ok=True)
        for folder in made:
            with contextlib.suppress(OSError):  # only while empty
                folder.rmdir()
        if isinstance(err, DiskFull) or (isinstance(err, OSError) and err.errno == errno.ENOSPC):
            raise DiskFull(
                f"cannot import into {str(target)!r}: the disk is full; nothing was written: "
                "free some space and import again"
            ) from None
        raise
    return store_class(target, create=False)


def _link_into_place(tmp: Path, target: Path) -> None:
    """The complete store ``tmp`` at ``target``, never over a file made meanwhile."""
    with tmp.open("rb+") as f:
        os.fsync(f.fileno())
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise InputError(f"{target} exists; import into a new store file") from None
    except OSError:  # a file system without hard links
        if target.exists():
            raise InputError(f"{target} exists; import into a new store file") from None
        os.replace(tmp, target)
    else:
        tmp.unlink()
    fsync_dir(target.parent)


def _fill(store, src: Path, files: dict | None) -> None:
    with store.transaction():
        for table in TABLES:
            file = src / f"{table}.csv"
            rows, sha = _import_table(store.db, file, table)
            if files is not None:
                _compare(file, files[file.name], rows, sha)
            pause_point("import-rows")
        # an export is a snapshot: no process of it runs in the new store
        store.db.execute(
            "UPDATE jobs SET status = 'pending', owner = NULL WHERE status = 'running'"
        )
    store.check(f"export {str(src)!r}", "export the store again, or restore the export from a copy")


def read_manifest(src: Path) -> dict | None:
    """The files of an export as its ``manifest.json`` lists them, each with ``rows`` and
    ``sha256``; None where there is no manifest (an export of an earlier biris).

    Args:
      src: the export's folder.

    Returns:
      {file name: {"rows": int, "sha256": str}} or None.
    """
    path = src / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{path}: not valid JSON ({err}); export the store again") from None
    version = data.get("biris_export") if isinstance(data, dict) else None
    if isinstance(version, bool) or not isinstance(version, int):
        raise InputError(f"{path}: not a biris export manifest (no biris_export version)")
    if version > EXPORT_VERSION:
        raise InputError(
            f"{path}: written by a newer biris (export format {version}, this version reads "
            f"{EXPORT_VERSION}); upgrade biris to read it"
        )
    if data.get("format") == "parquet":
        raise InputError(
            f"{src} is a Parquet export; import and report read CSV exports (biris export "
            "--format csv)"
        )
    files = data.get("files")
    want = sorted(f"{t}.csv" for t in TABLES)
    if not isinstance(files, dict) or sorted(files) != want:
        got = sorted(files) if isinstance(files, dict) else files
        raise InputError(f"{path} lists {got}, not the files of a CSV export ({want})")
    for name, entry in files.items():
        rows = entry.get("rows") if isinstance(entry, dict) else None
        sha = entry.get("sha256") if isinstance(entry, dict) else None
        if isinstance(rows, bool) or not isinstance(rows, int) or rows < 0 or not _is_sha(sha):
            raise InputError(
                f"{path}: the entry of {name} must hold rows (an integer >= 0) and sha256 "
                f"(64 hex digits), got {entry!r}"
            )
    return files


def _is_sha(text) -> bool:
    return isinstance(text, str) and len(text) == 64 and all(c in "0123456789abcdef" for c in text)


def _compare(file: Path, entry: dict, rows: int, sha: str) -> None:
    """One file against its manifest entry: files of two exports are refused."""
    if rows != entry["rows"]:
        raise InputError(
            f"{file}: {rows} rows where {MANIFEST} lists {entry['rows']}: a mixed or partial "
            "export (files of two exports, or one cut short); export the store again"
        )
    if sha != entry["sha256"]:
        raise InputError(
            f"{file}: not the file {MANIFEST} lists (its sha256 differs): a mixed export, or "
            "a file changed since; export the store again"
        )


class _Hashing(io.RawIOBase):
    """A binary file read through, its sha256 taken on the way."""

    def __init__(self, f):
        self.f, self.sha = f, hashlib.sha256()

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        n = self.f.readinto(b)
        self.sha.update(memoryview(b)[:n])
        return n


def _import_table(db: sqlite3.Connection, file: Path, table: str) -> tuple[int, str]:
    """One CSV file of an export into ``table``, each row checked (``_ExportRows``);
    returns its number of rows and its sha256."""
    with file.open("rb") as raw:
        raw.seek(max(file.stat().st_size - 1, 0))  # a file cut short ends without its line end
        text_end = raw.read(1)
        raw.seek(0)
        hashing = _Hashing(raw)
        text = io.TextIOWrapper(io.BufferedReader(hashing), encoding="utf-8", newline="")
        reader = csv.reader(text)
        try:
            rows = _checked_rows(file, table, reader, text_end)
            marks = ", ".join("?" * len(COLUMNS[table]))
            try:
                db.executemany(f"INSERT INTO {table} VALUES ({marks})", rows)
            except sqlite3.IntegrityError as err:  # the row the insert was at when it failed
                what = "a duplicate row" if "UNIQUE" in str(err) else str(err)
                raise InputError(f"{file}, row {rows.line}: {what} ({err})") from None
        except UnicodeDecodeError:
            raise _not_utf8(file) from None
    return rows.count, hashing.sha.hexdigest()


def _not_utf8(file: Path) -> InputError:
    data = file.read_bytes()
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        where = f"byte 0x{data[err.start]:02x} on line {line}"
    else:  # the file changed while it was read
        where = "it changed while read"
    return InputError(f"{file}: not UTF-8 text ({where}); biris writes exports in UTF-8")


def _checked_rows(file: Path, table: str, reader, text_end: bytes) -> _ExportRows:
    header = next(reader, None)
    if header is None:
        raise InputError(f"{file}: empty file (an export has a header row)")
    want = COLUMNS[table] if table != "metrics" else WIDE_KEYS
    got = tuple(header) if table != "metrics" else tuple(header[:3])
    if got != want:
        raise InputError(
            f"{file}: columns {header} are not those of this version's store export "
            f"(starting {list(want)})"
        )
    if text_end not in (b"\n", b"\r"):
        raise InputError(f"{file}: truncated (its last row has no line end); re-export it")
    return _ExportRows(file, table, header, reader)


class _ExportRows:
    """The checked rows of one exported table, as the store's columns (``line``: the CSV
    line of the row last given, which names the row an insert refuses; ``count``: the
    rows of the file read so far)."""

    def __init__(self, file: Path, table: str, header: list[str], reader):
        self.file, self.table, self.header, self.reader = file, table, header, reader
        self.line, self.count = 1, 0

    def _error(self, what: str) -> InputError:
        return InputError(f"{self.file}, row {self.line}: {what}")

    def __iter__(self):
        for r in self.reader:
            self.line = self.reader.line_num
            self.count += 1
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
_NUMERIC = {"seed", "step", "position", "attempts"}
_FLOATS = {"value", "started", "finished", "wall_s"}
