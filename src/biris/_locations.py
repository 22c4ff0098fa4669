"""Where checkpoints live: a local folder or a URI of any filesystem pyarrow or fsspec
knows (``s3://bucket/ckpt``), with nothing of the checkpoint format.

- ``is_uri`` / ``join`` / ``filesystem``: tell a URI from a path, add a name to either,
  and open a URI's filesystem.
- ``check_root`` / ``probe_root``: a root as every node receives it, checked, and proved
  writable before any job runs.
- ``remove``: delete a folder (a job's checkpoint once the job is done).

The training code (``biris.agents.checkpoint``) and the sweep runner both use them.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from pathlib import Path

from biris.errors import InputError


def is_uri(where) -> bool:
    """Whether ``where`` is a ``scheme://...`` location (a filesystem of pyarrow or fsspec).

    Args:
      where: a path or a URI.

    Returns:
      True for a URI, False for a local path.
    """
    return isinstance(where, str) and "://" in where


def join(root: str | os.PathLike, name: str) -> str:
    """``root/name`` for a local path or a URI (a URI's ``?query`` stays at the end).

    Args:
      root: a folder or a URI.
      name: the name to add.

    Returns:
      The joined location, as a string.
    """
    if not is_uri(root):
        return str(Path(root) / name)
    base, sep, query = str(root).partition("?")
    return f"{base.rstrip('/')}/{name}{sep}{query}"


def filesystem(uri: str):
    """``(pyarrow.fs.FileSystem, path)`` of a URI.

    pyarrow's own schemes (file, s3, gs, hdfs, ...), else any fsspec scheme wrapped for
    pyarrow.

    Args:
      uri: the location.

    Returns:
      The filesystem and the path inside it.

    Raises:
      ValueError: if neither pyarrow nor fsspec knows the scheme.
    """
    try:
        import pyarrow
        import pyarrow.fs as pafs
    except ImportError:
        raise InputError(
            f"a checkpoint URI ({uri}) needs pyarrow: python -m pip install pyarrow"
        ) from None
    try:
        return pafs.FileSystem.from_uri(uri)
    except pyarrow.ArrowInvalid as err:
        if "Unrecognized filesystem type" not in str(err):
            raise InputError(f"checkpoint location {uri!r}: {err}") from None
    except (OSError, pyarrow.ArrowException) as err:
        raise InputError(f"checkpoint location {uri!r}: {err}") from None
    try:
        import fsspec
    except ImportError:
        fsspec = None
    if fsspec is not None:
        try:
            fs, path = fsspec.core.url_to_fs(uri)
        except (ValueError, ImportError, OSError) as err:
            raise InputError(f"checkpoint location {uri!r}: {err}") from None
        return pafs.PyFileSystem(pafs.FSSpecHandler(fs)), path
    raise InputError(
        f"checkpoint location {uri!r}: unknown scheme; allowed: a local folder, or a URI of "
        "pyarrow.fs (file://, s3://, gs://, hdfs://) or, with fsspec installed, of fsspec"
    )


def remove(where: str | os.PathLike) -> None:
    """Delete a folder and everything in it; one already gone, or a store that refuses,
    is no matter.

    Args:
      where: a folder, or a URI.
    """
    if is_uri(where):
        fs, path = filesystem(str(where))
        with contextlib.suppress(OSError):
            fs.delete_dir(path)
        return
    shutil.rmtree(where, ignore_errors=True)


def check_root(root: str | os.PathLike, name: str = "checkpoint root") -> str:
    """A checkpoint root as jobs on any node receive it (a local path made absolute, since
    a worker's folder is not the driver's); InputError if it cannot hold checkpoints.

    Args:
      root: a folder, or a URI of a filesystem pyarrow or fsspec knows.
      name: what the message calls it, e.g. ``--checkpoint-root``.

    Returns:
      The root: the URI as given, or the folder's absolute path.
    """
    if not str(root).strip():  # Path("") is the current folder: never meant
        raise InputError(
            f"{name} must be a folder or a URI (s3://..., file:///...), got {str(root)!r}; "
            "give '.' for the current folder"
        )
    if is_uri(root):
        filesystem(str(root))  # an unknown scheme, or one whose library is missing
        return str(root)
    path = Path(root).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise InputError(f"{name} {str(root)!r} exists and is not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{name} {str(root)!r}: cannot write in {parent}")
    return str(path)


def probe_root(root: str, name: str = "checkpoint root") -> None:
    """Write and delete a small file under a checkpoint root, so that a root that cannot
    hold checkpoints (``file:///proc/x``, a bucket without write access) is refused before
    any job runs, not at a job's first checkpoint. The folders it makes to do so are
    removed again.

    Args:
      root: a root as ``check_root`` returns it (a URI, or an absolute folder).
      name: what the message calls it, e.g. ``--checkpoint-root``.
    """
    from biris._checks import probe_writable

    if not is_uri(root):
        probe_writable(name, root)
        return
    import pyarrow
    import pyarrow.fs as pafs

    fs, path = filesystem(root)
    path = path.rstrip("/")
    probe = f"{path}/.biris-probe-{uuid.uuid4().hex}"
    made = None  # the topmost folder the probe makes, removed after it
    try:
        top = path
        while top and fs.get_file_info(top).type == pafs.FileType.NotFound:
            made, top = top, top.rpartition("/")[0]
        fs.create_dir(path, recursive=True)
        with fs.open_output_stream(probe) as f:
            f.write(b"biris")
        fs.delete_file(probe)
    except (OSError, pyarrow.ArrowException) as err:
        raise InputError(f"{name} {root!r} cannot be written ({err})") from None
    finally:
        if made is not None:
            with contextlib.suppress(OSError, pyarrow.ArrowException):
                fs.delete_dir(made)
