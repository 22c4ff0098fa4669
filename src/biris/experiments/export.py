"""A store as files (``biris export``), and such files back as a store (``biris import``,
``biris report DIR``): each whole or not at all.

An export is a folder: every table as ``<table>.csv`` (or ``.parquet``) and, written
last, ``manifest.json``: the export format's version, the store's schema version and,
per file, its number of rows and its sha256.

Writing (``export_store``): the files go into a new folder beside the target,
``.<name>.export-<host>-<pid>``, which replaces the target in one step at the end (on
Linux an exchange of the two names; elsewhere two renames, between which the target is
briefly missing). A killed export leaves the old export whole; the next export removes
the temporary. The target must be new, empty, or an earlier export (export files only):
a folder holding anything else is refused, as the swap replaces the folder whole.

Reading it back: ``biris.experiments.importing``.
"""

from __future__ import annotations

import csv
import ctypes
import errno
import hashlib
import json
import math
import os
import shutil
import sys
from pathlib import Path

from biris.errors import InputError
from biris.experiments._interrupt import (
    leftovers,
    pause_point,
    sigterm_as_interrupt,
    temporary_beside,
)
from biris.experiments.schema import COLUMNS, SCHEMA_VERSION, TABLES, DiskFull

MANIFEST = "manifest.json"
"""The name of an export's manifest: row counts and sha256 per file, written last."""
EXPORT_VERSION = 1
"""The version of the export format (``biris_export`` in the manifest)."""
FORMATS = ("csv", "parquet")
"""The file formats of an export."""


def check_export_options(fmt: str = "csv", digits: int | None = None) -> None:
    """The options of an export, checked before any work.

    Args:
      fmt: "csv" or "parquet".
      digits: CSV: significant digits of floats, 1 to 17 (None: exact).
    """
    if fmt not in FORMATS:
        raise InputError(f"format must be 'csv' or 'parquet', got {fmt!r}")
    if digits is not None and (isinstance(digits, bool) or not 1 <= int(digits) <= 17):
        raise InputError(f"digits must be an integer in [1, 17], got {digits}")


# ---- writing -----------------------------------------------------------------------


def export_store(
    store, out_dir: str | os.PathLike, fmt: str = "csv", digits: int | None = None
) -> list[Path]:
    """Every table of ``store`` as ``<table>.<fmt>``, then ``manifest.json``, in a new
    folder that replaces ``out_dir`` whole at the end (see the module's notes).

    In CSV, ``metrics.csv`` is wide: one row per (job, variant, seed), one column per
    metric name (empty: the run has no such metric; ``nan``: it is NaN), which makes it
    several times smaller than one row per value. Floats are written exactly (``repr``)
    unless ``digits`` asks for that many significant digits.

    Args:
      store: the ``Store`` (checked first: a damaged one is refused).
      out_dir: the export's folder: new, empty, or an earlier export.
      fmt: "csv" or "parquet".
      digits: CSV: significant digits of floats (default: exact).

    Returns:
      the files written, the manifest last.
    """
    check_export_options(fmt, digits)
    target = check_export_target(out_dir)
    store.check()
    tables = {table: store.rows(table) for table in TABLES}  # all read before any write
    for old in leftovers(target, "export") + leftovers(target, "export-old"):
        _remove(old)
    tmp = temporary_beside(target, "export")
    made = [d for d in target.parents if not d.exists()]
    try:
        with sigterm_as_interrupt():
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp.mkdir()
            files = {}
            for table, rows in tables.items():
                path = tmp / f"{table}.{fmt}"
                files[path.name] = {"rows": _write_table(path, table, rows, fmt, digits)}
                files[path.name]["sha256"] = _sha256(path)
                pause_point("export-files")
            manifest = {
                "biris_export": EXPORT_VERSION,
                "store_schema": SCHEMA_VERSION,
                "format": fmt,
                "files": files,
            }
            _write_synced(tmp / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True) + "\n")
            fsync_dir(tmp)
            pause_point("export-swap")
            _swap_in(tmp, target)
    except BaseException as err:
        _remove(tmp)
        if made:
            shutil.rmtree(made[-1], ignore_errors=True)
        if isinstance(err, OSError) and err.errno == errno.ENOSPC:
            raise DiskFull(
                f"cannot write the export {str(out_dir)!r}: the disk is full; nothing was "
                "replaced: free some space and export again"
            ) from None
        raise
    return [Path(out_dir) / name for name in (*files, MANIFEST)]


def export_names() -> set[str]:
    """The names an export folder may hold: the tables in either format, the manifest,
    and the ``.tmp`` files an export of an earlier biris left when it was killed.

    Returns:
      The file names.
    """
    names = {f"{t}.{fmt}" for t in TABLES for fmt in FORMATS}
    return names | {n + ".tmp" for n in names} | {MANIFEST}


def check_export_target(out_dir: str | os.PathLike) -> Path:
    """The folder an export replaces (a link's target, not the link), refused where the
    swap would remove other files or cannot be done; checked before any work.

    Args:
      out_dir: the export's folder, as given.

    Returns:
      the folder the export will replace, absolute.
    """
    out = Path(out_dir)
    if out.is_symlink():
        out = out.resolve()
    out = out.absolute()
    if out.exists():
        if not out.is_dir():
            raise InputError(f"export folder {str(out)!r} is a file, not a folder")
        foreign = sorted(p.name for p in out.iterdir() if p.name not in export_names())
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise InputError(
                f"export folder {str(out)!r} holds files that are not an export's ({shown}): "
                "an export replaces its folder whole, so give a new or empty folder, or an "
                "earlier export"
            )
        if os.path.ismount(out) or not os.access(out.parent, os.W_OK | os.X_OK):
            raise InputError(
                f"export folder {str(out)!r} cannot be replaced whole (it is a mount point, "
                f"or {str(out.parent)!r} is not writable); give a folder inside it"
            )
    return out


def _write_table(path: Path, table: str, rows: list[tuple], fmt: str, digits) -> int:
    """One table as a file; returns its number of rows (of the wide table for metrics)."""
    if fmt == "csv":
        header, body = COLUMNS[table], rows
        if table == "metrics":
            header, body = _wide(rows)
        with path.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows([_csv_cell(v, digits) for v in r] for r in body)
            f.flush()
            os.fsync(f.fileno())
        return len(body)
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(zip(*rows)) if rows else [[] for _ in COLUMNS[table]]
    arrays = {c: list(v) for c, v in zip(COLUMNS[table], cols)}
    pq.write_table(pa.table(arrays), path)
    with path.open("rb") as f:
        os.fsync(f.fileno())
    return len(rows)


def _write_synced(path: Path, text: str) -> None:
    with path.open("w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def fsync_dir(folder: Path) -> None:
    """A folder's entries (new names, renames) on disk, where the system allows it.

    Args:
      folder: the folder whose entries are flushed.

    Returns:
      None.
    """
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _swap_in(new: Path, target: Path) -> None:
    """``new`` (a complete export) at ``target``'s name; the old export there removed."""
    if not os.path.lexists(target):
        os.rename(new, target)
    elif _exchange(new, target):
        _remove(new)  # now the old export
    else:
        old = temporary_beside(target, "export-old")
        os.rename(target, old)
        os.rename(new, target)
        _remove(old)
    fsync_dir(target.parent)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two names in one step (Linux's renameat2 with RENAME_EXCHANGE, man 2 rename);
    False where the system or the file system cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # a C library older than glibc 2.28
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _sha256(path: Path) -> str:
    sha = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


WIDE_KEYS = ("job_id", "variant", "seed")
"""The key columns of ``metrics.csv``, whose other columns are one metric each."""


def _wide(rows):
    """Long metric rows (job, variant, seed, name, value) as a wide table."""
    names = sorted({r[3] for r in rows})
    col = {n: 3 + i for i, n in enumerate(names)}
    out: dict[tuple, list] = {}
    for job, variant, seed, name, value in rows:
        row = out.setdefault((job, variant, seed), [job, variant, seed] + [""] * len(names))
        row[col[name]] = math.nan if value is None else value
    return (*WIDE_KEYS, *names), [out[k] for k in sorted(out)]


def _csv_cell(v, digits: int | None = None):
    if v is None:
        return ""
    if isinstance(v, float):
        if digits is not None and math.isfinite(v):
            return f"{v:.{digits}g}"
        return repr(v)  # round-trips exactly
    return v
