"""The data-only archive of a checkpoint: arrays and a JSON header in one ``.npz``.

The arrays are members of the archive; a JSON header member (``meta.npy``, UTF-8 bytes)
holds the scalars, lists, RNG states and the format's name and version. It is read with
``numpy.load(allow_pickle=False)`` and ``json.loads``, neither of which runs code; a
pickle, or anything else that is not such an archive, is refused.

``pack``/``unpack`` turn a nested state (dicts, lists, scalars, numpy arrays) into the
header and the arrays, and back; ``write``/``read`` put them in a file and take them out.
"""

from __future__ import annotations

import json
import math
import os
import zipfile

import numpy as np

from biris._checks import check_version
from biris.errors import InputError

FORMAT = "biris-checkpoint"
"""The format name written in every checkpoint; any other file is refused."""
VERSION = 1
"""The format version: a checkpoint of another version is refused, not guessed at."""
_META = "meta"
_ARRAY = "__array__"
_ZIP_MAGIC = b"PK\x03\x04"


def pack(state, arrays: dict[str, np.ndarray], prefix: str = "a"):
    """The JSON-able form of ``state``: every numpy array moved into ``arrays``.

    Each array is stored under a key derived from its place and replaced by
    ``{"__array__": key}``.

    Args:
      state: nested dicts, lists and scalars holding numpy arrays.
      arrays: the dict the arrays are moved into (filled in place).
      prefix: the key of ``state``'s place.

    Returns:
      ``state`` with every array replaced by its reference.
    """
    if isinstance(state, np.ndarray):
        if state.dtype.hasobject:
            raise TypeError(f"{prefix}: object arrays cannot go into a checkpoint")
        arrays[prefix] = state
        return {_ARRAY: prefix}
    if isinstance(state, dict):
        if not all(isinstance(k, str) for k in state):
            raise TypeError(f"{prefix}: checkpoint dict keys must be strings")
        return {k: pack(v, arrays, f"{prefix}.{k}") for k, v in state.items()}
    if isinstance(state, list | tuple):
        return [pack(v, arrays, f"{prefix}.{i}") for i, v in enumerate(state)]
    if isinstance(state, np.bool_):
        return bool(state)
    if isinstance(state, np.integer):
        return int(state)
    if isinstance(state, np.floating):
        return float(state)
    if state is None or isinstance(state, str | bool | int | float):
        return state
    raise TypeError(f"{prefix}: a {type(state).__name__} cannot go into a checkpoint")


def unpack(state, arrays: dict[str, np.ndarray]):
    """The inverse of ``pack`` (lists stay lists).

    Args:
      state: what ``pack`` returned.
      arrays: the arrays ``pack`` moved out.

    Returns:
      ``state`` with its arrays back.

    Raises:
      ValueError: when an array is missing.
    """
    if isinstance(state, dict):
        if set(state) == {_ARRAY}:
            key = state[_ARRAY]
            if not isinstance(key, str) or key not in arrays:
                raise InputError(f"the array {key!r} is missing")
            return arrays[key]
        return {k: unpack(v, arrays) for k, v in state.items()}
    if isinstance(state, list):
        return [unpack(v, arrays) for v in state]
    return state


def write(f, state: dict) -> None:
    """Write ``state`` (a dict for ``pack``) to the binary file object ``f`` as one npz.

    Args:
      f: a binary file object open for writing.
      state: the state.
    """
    arrays: dict[str, np.ndarray] = {}
    meta = {"format": FORMAT, "version": VERSION, "state": pack(state, arrays)}
    header = np.frombuffer(json.dumps(meta, allow_nan=True).encode(), np.uint8)
    if _META in arrays:
        raise InputError(f"{_META!r} is reserved in a checkpoint")
    np.savez(f, allow_pickle=False, **{_META: header}, **arrays)


def read(f, where: str) -> dict:
    """The state written by ``write``, from the binary file object ``f``.

    Args:
      f: a binary file object open for reading.
      where: names the file in errors.

    Returns:
      The state, arrays back in place.

    Raises:
      InputError: for anything but a checkpoint of this format and version (one of a newer
        version says so). Every array member's ``.npy`` header is checked against the
        bytes the member holds before any array is allocated, so a header that declares a
        huge shape is refused, not allocated; object arrays (pickles) are never read.
    """
    head = f.read(len(_ZIP_MAGIC))
    if not head:
        raise InputError(f"{where} is empty (0 bytes), not a biris checkpoint")
    if head != _ZIP_MAGIC:
        raise InputError(
            f"{where} is not a biris checkpoint (not an .npz archive; pickle files are never "
            "read, as loading one can run code)"
        )
    try:
        arrays = _read_arrays(f, where)
        header = arrays.pop(_META)
        if header.dtype != np.uint8 or header.ndim != 1:
            raise InputError(f"{where} is a damaged checkpoint: its header is not JSON bytes")
        meta = json.loads(header.tobytes().decode())
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, RuntimeError) as err:
        raise InputError(f"{where} is a damaged checkpoint ({type(err).__name__}: {err})") from None
    except (OSError, EOFError, KeyError, ValueError, UnicodeError) as err:
        if isinstance(err, InputError):
            raise
        raise InputError(f"{where} is a damaged checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputError(f"{where} is not a biris checkpoint (no {FORMAT!r} header)")
    check_version(
        str(where),
        meta.get("version"),
        VERSION,
        "checkpoint",
        " only: resume it with the biris that wrote it",
        " only (start the run again, or resume it with the biris that wrote it)",
    )
    if "state" not in meta:
        raise InputError(f"{where} is a damaged checkpoint: its header has no 'state'")
    try:
        return unpack(meta["state"], arrays)
    except (KeyError, ValueError, RecursionError) as err:
        raise InputError(f"{where} is a damaged checkpoint ({err})") from None


def _read_arrays(f, where: str) -> dict[str, np.ndarray]:
    """The arrays of the archive ``f``, each checked before it is allocated: a stored (not
    compressed) ``.npy`` member whose header's shape and dtype account for exactly the
    bytes the member holds, inside the file."""
    f.seek(0, os.SEEK_END)
    size = f.tell()
    f.seek(0)
    arrays = {}
    with zipfile.ZipFile(f) as z:
        infos = z.infolist()
        names = [info.filename for info in infos]
        if len(set(names)) != len(names):
            raise InputError(f"{where} is a damaged checkpoint: a member appears twice")
        if sum(info.compress_size for info in infos) > size:
            raise InputError(
                f"{where} is a damaged checkpoint: its members declare more bytes than the "
                f"file's {size}"
            )
        for info in infos:
            name = info.filename.removesuffix(".npy")
            what = f"{where} is a damaged checkpoint: member {info.filename!r}"
            if not info.filename.endswith(".npy") or info.compress_type != zipfile.ZIP_STORED:
                raise InputError(f"{what} is not a stored .npy array")
            if info.file_size != info.compress_size:
                raise InputError(
                    f"{what} declares {info.file_size} bytes, stores {info.compress_size}"
                )
            with z.open(info) as m:
                version = np.lib.format.read_magic(m)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(m)
                elif version == (2, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(m)
                else:
                    raise InputError(f"{what} has .npy format version {version}")
                if dtype.hasobject:
                    raise InputError(
                        f"{what} holds Python objects (never read: loading them can run code)"
                    )
                nbytes = math.prod(shape) * dtype.itemsize
                held = info.file_size - m.tell()
                if nbytes != held:
                    raise InputError(
                        f"{what} declares a {dtype} array of shape {list(shape)} ({nbytes} "
                        f"bytes), and holds {held} bytes"
                    )
                data = bytearray(nbytes)
                if m.readinto(data) != nbytes:
                    raise InputError(f"{what} is cut short")
            arr = np.frombuffer(data, dtype)
            arrays[name] = arr.reshape(shape, order="F" if fortran else "C")
    return arrays
