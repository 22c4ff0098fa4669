"""Every output of a command checked before any work: ``preflight(outputs)``.

A command lists its outputs (``outputs()``: an ``OutputPath`` per option that names a file or a
folder it writes) and calls ``preflight`` with them once its inputs are checked, before
any work starts. First every output is checked without touching anything: a file is not
a folder, a folder not a file, an existing store is opened and read as a biris store, an
empty checkpoint root is refused; then each is probed: a folder is made and removed in the
folder it will be written in (or, where that does not exist yet, its nearest existing
ancestor, where the missing folders will be made), and a URI checkpoint root gets a file
written and deleted through its filesystem. So ``/proc/nope/x``, a text file given as
``--store`` or ``file:///proc/x`` are refused in a second, not after hours of training.
The probes leave nothing behind; a refusal is an ``InputError`` naming the option.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from biris._checks import check_output_dir, check_output_file, check_png_path, probe_writable

OutputKind = Literal["file", "folder", "store", "png", "checkpoint-root"]


@dataclass(frozen=True)
class OutputPath:
    """One output of a command: the option that names it, its path and what it is.

    ``kind``: ``file`` (written or replaced, beside then renamed), ``folder`` (files are
    written in it, made if missing), ``store`` (a results store: made if missing, else
    opened and checked as one), ``png`` (a file ending in .png) or ``checkpoint-root`` (a
    folder or a pyarrow/fsspec URI that jobs keep checkpoints under). A ``path`` of None
    is an output not asked for, and is skipped.
    """

    option: str
    path: str | os.PathLike | None
    kind: OutputKind = "file"


def preflight(outputs: Iterable[OutputPath]) -> None:
    """Check every output, then probe each (see the module's docstring); InputError for
    the first that cannot be written.

    Args:
      outputs: the command's outputs (those with a path of None are skipped).
    """
    outputs = [o for o in outputs if o.path is not None]
    for o in outputs:  # nothing is touched until every output has passed these
        _check(o)
    for o in outputs:
        _probe(o)


def _check(o: OutputPath) -> None:
    from biris._locations import check_root, is_uri

    if o.kind == "folder":
        check_output_dir(o.option, o.path, probe=False)
    elif o.kind == "png":
        check_png_path(o.path, o.option, probe=False)
    elif o.kind == "checkpoint-root":
        root = check_root(o.path, o.option)
        if not is_uri(root):
            check_output_dir(o.option, root, probe=False)
    elif o.kind in ("file", "store"):
        check_output_file(o.option, o.path, probe=False)
        if o.kind == "store" and os.path.exists(o.path):
            check_store(o.option, o.path)
    else:
        raise ValueError(f"unknown output kind {o.kind!r}")


def _probe(o: OutputPath) -> None:
    from biris._locations import check_root, probe_root

    if o.kind == "checkpoint-root":
        probe_root(check_root(o.path, o.option), o.option)
    elif o.kind == "folder":
        probe_writable(o.option, o.path)
    else:
        probe_writable(o.option, os.path.dirname(os.path.abspath(o.path)), o.path)


def check_store(option: str, path) -> None:
    """An existing store a command will write into, checked as ``Store.check`` checks it
    (SQLite's integrity check, then biris's own invariants), so that a text file or a
    damaged store is refused with the store's own message before any work.

    Args:
      option: the option that named it, e.g. ``--store``.
      path: the store file (it exists).

    Raises:
      InputError: naming the option, the store and what is wrong.
    """
    from biris.experiments.store import Store

    with Store(path, create=False) as st:
        st.check(name=f"{option}: store {str(path)!r}")
