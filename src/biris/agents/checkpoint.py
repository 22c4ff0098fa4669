"""Checkpoint files that hold data only: reading one can never run code.

A checkpoint is one ``.npz`` archive (``CHECKPOINT_FILE``): the arrays, each a member, and
a JSON header member (``meta.npy``, UTF-8 bytes) with the scalars, lists, RNG states and
the format's name and version. It is read with ``numpy.load(allow_pickle=False)`` and
``json.loads``, neither of which runs code; a pickle, or anything else that is not such an
archive, is refused with a ``ValueError``. Being one file, it is replaced atomically:
written under a temporary name beside it, then renamed over the old one, so that a reader
(a resumed run, a job on another node) sees the old checkpoint or the new one, never half.

``pack``/``unpack`` turn a nested state (dicts, lists, scalars, numpy arrays) into the
header and the arrays, and back.
"""

from __future__ import annotations

import json
import os
import uuid
import zipfile
from pathlib import Path

import numpy as np

CHECKPOINT_FILE = "checkpoint.npz"
FORMAT = "biris-checkpoint"
VERSION = 1
"""The format version: a checkpoint of another version is refused, not guessed at."""
_META = "meta"
_ARRAY = "__array__"
_ZIP_MAGIC = b"PK\x03\x04"


def pack(state, arrays: dict[str, np.ndarray], prefix: str = "a"):
    """The JSON-able form of ``state``: every numpy array moved into ``arrays`` (under a
    key derived from its place) and replaced by ``{"__array__": key}``."""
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
    """The inverse of ``pack`` (lists stay lists); a missing array raises ValueError."""
    if isinstance(state, dict):
        if set(state) == {_ARRAY}:
            key = state[_ARRAY]
            if not isinstance(key, str) or key not in arrays:
                raise ValueError(f"the array {key!r} is missing")
            return arrays[key]
        return {k: unpack(v, arrays) for k, v in state.items()}
    if isinstance(state, list):
        return [unpack(v, arrays) for v in state]
    return state


def write(f, state: dict) -> None:
    """Write ``state`` (a dict for ``pack``) to the binary file object ``f``."""
    arrays: dict[str, np.ndarray] = {}
    meta = {"format": FORMAT, "version": VERSION, "state": pack(state, arrays)}
    header = np.frombuffer(json.dumps(meta, allow_nan=True).encode(), np.uint8)
    if _META in arrays:
        raise ValueError(f"{_META!r} is reserved in a checkpoint")
    np.savez(f, allow_pickle=False, **{_META: header}, **arrays)


def read(f, where: str) -> dict:
    """The state written by ``write``, from the binary file object ``f`` (``where`` names
    it in errors). ValueError for anything but a checkpoint of this format and version."""
    head = f.read(len(_ZIP_MAGIC))
    if head != _ZIP_MAGIC:
        raise ValueError(
            f"{where} is not a biris checkpoint (not an .npz archive; pickle files are never "
            "read, as loading one can run code)"
        )
    f.seek(0)
    try:
        with np.load(f, allow_pickle=False) as z:
            arrays = {name: z[name] for name in z.files}
        meta = json.loads(bytes(arrays.pop(_META)).decode())
    except (zipfile.BadZipFile, OSError, EOFError, KeyError, ValueError, UnicodeError) as err:
        raise ValueError(f"{where} is a damaged checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{where} is not a biris checkpoint (no {FORMAT!r} header)")
    if meta.get("version") != VERSION:
        raise ValueError(
            f"{where} is a checkpoint of format version {meta.get('version')!r}; this biris "
            f"reads version {VERSION} only (start the run again, or resume it with the biris "
            "that wrote it)"
        )
    try:
        return unpack(meta["state"], arrays)
    except (KeyError, ValueError) as err:
        raise ValueError(f"{where} is a damaged checkpoint ({err})") from None


class CheckpointDir:
    """The folder of one run's checkpoint (``CHECKPOINT_FILE`` in it), on local disk."""

    def __init__(self, where: str | os.PathLike):
        self.where = where
        self.path = Path(where)
        self.file = self.path / CHECKPOINT_FILE

    def __str__(self) -> str:
        return str(self.file)

    def exists(self) -> bool:
        return self.file.is_file()

    def save(self, state: dict) -> None:
        """Write the checkpoint atomically (a temporary file beside it, then a rename)."""
        self.path.mkdir(parents=True, exist_ok=True)
        tmp = self.path / f".{CHECKPOINT_FILE}.{uuid.uuid4().hex}.tmp"
        try:
            with open(tmp, "wb") as f:
                write(f, state)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.file)
        finally:
            tmp.unlink(missing_ok=True)

    def load(self) -> dict:
        if not self.exists():
            raise ValueError(self._missing())
        with open(self.file, "rb") as f:
            return read(f, str(self.file))

    def _missing(self) -> str:
        text = f"no checkpoint to resume: {self.file} does not exist"
        if (self.path / "checkpoint.pkl").exists():
            text += " (checkpoint.pkl files of earlier versions are not read: they could run code)"
        return text

    def remove(self) -> None:
        """Delete the folder and everything in it (the job it served is done)."""
        import shutil

        shutil.rmtree(self.path, ignore_errors=True)
