"""Argument checks shared by the public API.

Every public function validates its inputs before doing any work and raises an
``InputError`` (a ``ValueError``) that names the argument, what it got and what is
allowed. Checks that
need concrete values (NaN, ranges of array entries) are skipped for JAX tracers, so the
same functions stay usable under ``jax.jit`` and ``jax.grad``.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from biris.errors import InputError

F32_MAX = float(np.finfo(np.float32).max)
"""The largest float32: a weight beyond it is inf inside the (float32) JAX computations."""
MAX_LR = 1.0
"""The largest learning rate taken: Adam moves every weight by about lr a step, so a larger
one only gives a degenerate policy, or NaN (lr = 1e300 is inf in float32)."""


def is_concrete(x) -> bool:
    """True when ``x`` holds actual values (not a tracer inside jit/grad/vmap)."""
    import jax  # here, not at the top: the argument checks of the CLI need no JAX

    return not isinstance(x, jax.core.Tracer)


def check_int(name: str, value, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


def check_real(
    name: str,
    value,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    finite: bool = True,
) -> float:
    """Check a real scalar lies in the interval given by ``low``/``high`` (closed by default).

    Infinite values are refused, even where the interval is unbounded (an unbounded end
    shows as open: ``[0, inf)``), unless ``finite`` is off, for a parameter where inf has a
    meaning (the unconstrained bound M = inf of Theorem 5).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    lo = "(" if low_open or (finite and math.isinf(low)) else "["
    hi = ")" if high_open or (finite and math.isinf(high)) else "]"
    allowed = f"{lo}{low:g}, {high:g}{hi}"
    below = value <= low if low_open else value < low
    above = value >= high if high_open else value > high
    if math.isnan(value) or below or above or (finite and math.isinf(value)):
        raise InputError(f"{name} must be in {allowed}, got {value:g}")
    return value


def check_no_nan(name: str, x, where=None) -> None:
    """Reject NaN (and +inf) entries of a concrete array, optionally only where ``where``."""
    if not is_concrete(x) or (where is not None and not is_concrete(where)):
        return
    arr = np.asarray(x)
    if where is not None:
        arr = arr[np.broadcast_to(np.asarray(where, dtype=bool), arr.shape)]
    bad = np.isnan(arr) | (arr == np.inf)
    if bad.any():
        kind = "NaN" if np.isnan(arr).any() else "+inf"
        raise InputError(f"{name} contains {kind} entries ({int(bad.sum())} of {arr.size})")


def check_finite_array(name: str, x, where=None) -> None:
    """Reject NaN and +-inf entries of a concrete array."""
    check_no_nan(name, x, where)
    if not is_concrete(x) or (where is not None and not is_concrete(where)):
        return
    arr = np.asarray(x)
    if where is not None:
        arr = arr[np.broadcast_to(np.asarray(where, dtype=bool), arr.shape)]
    if np.isinf(arr).any():
        raise InputError(f"{name} contains -inf entries; it must be finite")


_KIND_NAMES = {
    "b": "booleans",
    "i": "integers",
    "u": "integers",
    "f": "real numbers",
    "c": "complex numbers",
    "U": "strings",
    "S": "bytes",
    "O": "Python objects",
    "M": "dates",
    "m": "time spans",
    "V": "raw records",
}


def check_array(name: str, x, *, kinds: str = "iuf", what: str = "an array of real numbers"):
    """``x`` as an array whose dtype kind is one of ``kinds`` (numpy's letters: b bool, i/u
    integers, f floats), or InputError naming ``name``: for None, a string, a ragged
    nested list (rows of unequal length), complex numbers or Python objects. A JAX array
    (a tracer under jit/grad/vmap too) passes as it is: only its dtype is looked at.

    Returns ``x`` unchanged when it is a JAX array, else ``numpy.asarray(x)``."""
    jax = sys.modules.get("jax")
    if jax is not None and isinstance(x, jax.Array):
        arr = x
    elif x is None or isinstance(x, str | bytes):
        raise InputError(f"{name} must be {what}, got {x!r}")
    else:
        try:
            arr = np.asarray(x)
        except (ValueError, TypeError) as err:
            ragged = "inhomogeneous" in str(err) or "sequence" in str(err)
            got = "a ragged nested list (rows of unequal length)" if ragged else repr(x)[:80]
            raise InputError(f"{name} must be {what}, got {got}") from None
    if arr.dtype.kind not in kinds:
        got = _KIND_NAMES.get(arr.dtype.kind, str(arr.dtype))
        if arr.dtype.kind == "O" and arr.ndim == 0:
            got = f"a {type(x).__name__}"
        elif arr.dtype.kind == "O":
            got = "Python objects (a ragged nested list, or entries that are not numbers)"
        raise InputError(f"{name} must be {what}, got {got} (dtype {arr.dtype})")
    return arr


def check_callable(name: str, fn, signature: str) -> None:
    """``fn`` must be callable; ``signature`` says what it takes and returns."""
    if not callable(fn):
        raise InputError(f"{name} must be a callable {signature}, got {fn!r}")


def check_same_shape(name: str, x, ref_name: str, ref) -> None:
    """``x`` must have the shape of ``ref`` (both array-likes with a ``shape``)."""
    if tuple(x.shape) != tuple(ref.shape):
        raise InputError(
            f"{name} must have the shape of {ref_name} {tuple(ref.shape)}, got {tuple(x.shape)}"
        )


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (where the missing folders will be made)."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    return existing


def _where_writable(name: str, path: Path, target: Path, probe: bool = True) -> None:
    """``path`` (a folder, maybe not there yet) can be created and written: its nearest
    existing ancestor is a folder this process may write in, on a writable file system,
    and (with ``probe``) a folder can be made in it (``probe_writable``). ``target``: the
    path the option gave, for the message."""
    existing = _nearest_existing(path)
    where = f"{name}: cannot write {str(target)!r}"
    if not existing.is_dir():
        raise InputError(f"{where}: {str(existing)!r} is a file, not a folder")
    if hasattr(os, "statvfs") and os.statvfs(existing).f_flag & os.ST_RDONLY:
        raise InputError(
            f"{where}: {str(existing)!r} is on a read-only file system; give a "
            "path on a writable one"
        )
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(
            f"{where}: no permission to write in {str(existing)!r}; give a path "
            "in a folder you may write in"
        )
    if probe:
        probe_writable(name, path, target)


def probe_writable(name: str, path, target=None) -> None:
    """Prove that the folder ``path`` (maybe not there yet) can be written, by making a
    folder in it, or in its nearest existing ancestor, and removing it again: what the
    permission bits do not tell (``/proc``, a full disk, a root squashed by NFS) is found
    here, before any work, not when the first file is written. Leaves nothing behind.
    ``target``: the path the option gave, for the message (default ``path``)."""
    path = Path(path)
    existing = _nearest_existing(path)
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".biris-probe-", dir=existing))
    except OSError as err:
        raise InputError(
            f"{name}: cannot write {str(target or path)!r}: no folder can be made in "
            f"{str(existing)!r} ({err.strerror or err})"
        ) from None


def check_output_file(name: str, path, *, probe: bool = True) -> Path:
    """A file a command will write (or replace): not a folder, writable if it exists, and
    in a folder that can be created and written (files are written beside, then renamed).
    Leaves nothing behind (``probe``: off, no probe folder is made either, see
    ``probe_writable``). ``name`` says which option it is, e.g. ``--out``."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{name} must be a file path, {str(path)!r} is a folder")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{name}: {str(path)!r} is read-only; give a file you may write")
    _where_writable(name, path.parent, path, probe)
    return path


def check_output_dir(name: str, path, *, probe: bool = True) -> Path:
    """A folder a command will write files into (created if missing): not a file, and
    writable. Leaves nothing behind (see ``check_output_file``)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{name} must be a folder, {str(path)!r} is a file")
    _where_writable(name, path, path, probe)
    return path


def check_png_path(path, option: str = "plot", *, probe: bool = True) -> Path:
    """A .png file a command will write (see ``check_output_file``)."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"{option} must be a path ending in .png, got {str(path)!r}")
    return check_output_file(option, path, probe=probe)


def machine_memory() -> int | None:
    """This machine's physical memory in bytes; None where it cannot be read (no
    ``sysconf``, as on Windows): counts are then not checked against it."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def _size_text(n_bytes: float) -> str:
    if math.isinf(n_bytes):
        return "more than 1e308 bytes"
    for unit, scale in (("PiB", 2**50), ("TiB", 2**40), ("GiB", 2**30)):
        if n_bytes >= scale or unit == "GiB":
            value = n_bytes / scale
            return f"{value:.3g} {unit}" if value < 1e6 else f"{value:.2e} {unit}"
    raise AssertionError  # unreachable: GiB is the last unit


def check_fits(
    name: str, count: int, bytes_each: float, what: str, *, advice: str | None = None
) -> int:
    """A count that sizes memory (seeds, curve points, simulated buffers, ...): ``count``
    items of about ``bytes_each`` bytes must fit in this machine's memory. Checked before
    anything is allocated, as ``ExperimentConfig.check_memory`` checks the replay buffers:
    an absurd count is an ``InputError`` naming it and the largest that fits, not a
    ``MemoryError`` (or a machine swapping) later.

    Args:
      name: the parameter, as the message names it (e.g. ``seeds``).
      count: its value (an integer, already checked to be one).
      bytes_each: memory that one unit of it takes, about (an upper estimate).
      what: what the memory is for, e.g. "the seed list".
      advice: what to do instead (default: give ``name`` at most the count that fits).

    Returns:
      ``count``.
    """
    ram = machine_memory()
    try:
        need = float(count) * bytes_each
    except OverflowError:  # a count of hundreds of digits
        need = math.inf
    if ram is not None and need > ram:
        advice = advice or f"give {name} <= {int(ram // bytes_each)}"
        raise InputError(
            f"{name} {count} needs {_size_text(need)} for {what}, more than this machine's "
            f"{ram / 2**30:.1f} GiB; {advice}"
        )
    return count


def check_version(where: str, version, current: int, kind: str, newer: str, other: str) -> None:
    """A file's format version must be this biris's: one of a newer biris says so.

    Args:
      where: names the file in errors.
      version: the version the file's header gives (any JSON value).
      current: the version this biris writes and reads.
      kind: what the file is, e.g. ``"policy"`` or ``"checkpoint"``.
      newer: what to do with a file of a newer biris.
      other: what to do with a file of another version (appended in brackets, or "").

    Raises:
      InputError: naming the file and both versions.
    """
    if type(version) is int and version > current:
        raise InputError(
            f"{where} was written by a newer biris ({kind} format version {version}); this "
            f"biris reads version {current}{newer}"
        )
    if version != current or type(version) is not int:
        raise InputError(
            f"{where} is a {kind} of format version {version!r}; this biris reads version "
            f"{current}{other}"
        )


def check_seed_list(name: str, seeds, k: int, per: str) -> list[int]:
    """``seeds``: one reset seed (an integer >= 0) per ``per`` (``k`` of them).

    Args:
      name: the argument's name, for the message.
      seeds: the value given.
      k: how many seeds it must hold.
      per: what each seed is for ("env", "episode").

    Returns:
      The seeds as a list of ints.
    """
    if isinstance(seeds, str | bytes) or not isinstance(seeds, Sequence | np.ndarray):
        raise InputError(f"{name} must be a list of one seed per {per} ({k}), got {seeds!r}")
    if len(seeds) != k:
        raise InputError(f"{name} must hold one seed per {per} ({k}), got {len(seeds)}")
    for s in seeds:
        check_int(f"each of {name}", s, minimum=0)
    return [int(s) for s in seeds]
