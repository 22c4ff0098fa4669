"""Stopping a command cleanly: SIGTERM unwinds it as Ctrl-C does, and temporaries of a
command killed outright (SIGKILL) are found and removed by the next one.

It also holds the one test hook of the package, ``pause_point``: off unless a test sets
``BIRIS_TEST_PAUSE``, it stops a command at a named point so that the test can kill it
exactly there, rather than at a moment it guesses.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import threading
import time
from pathlib import Path

PAUSE_ENV = "BIRIS_TEST_PAUSE"
"""A test hook: ``POINT:MARKER`` makes ``pause_point(POINT)`` write the file MARKER and
sleep (up to 10 minutes) instead of going on. Never set outside the tests."""


def pause_point(point: str) -> None:
    """Where ``BIRIS_TEST_PAUSE`` names ``point``: write its marker file (this process's
    id) and sleep, for a test to send a signal here. Points: ``import-rows`` (inside the
    import's transaction), ``import-rename`` (the temporary store complete, before its
    rename), ``export-files`` (a file of the new export written), ``export-swap`` (the
    new export complete, before it replaces the old one).

    Args:
      point: the name of this point.
    """
    want, _, marker = os.environ.get(PAUSE_ENV, "").partition(":")
    if want != point or not marker:
        return
    Path(marker).write_text(str(os.getpid()))
    deadline = time.monotonic() + 600.0
    while time.monotonic() < deadline:  # short sleeps: a signal's handler runs at once
        time.sleep(0.05)


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM (``kill``, a scheduler stopping the command) unwinds it as Ctrl-C does
    (``KeyboardInterrupt``), so that what it was doing is cleaned up (jobs back to
    pending, temporaries removed). Only the main thread may set a handler; elsewhere
    SIGTERM keeps its old meaning."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def temporary_beside(target: Path, what: str) -> Path:
    """A name beside ``target`` for a temporary of the command ``what`` (e.g. "import"),
    ``.<name>.<what>-<host>-<pid>``: hidden, and telling which process made it."""
    return target.with_name(f".{target.name}.{what}-{socket.gethostname()}-{os.getpid()}")


def leftovers(target: Path, what: str) -> list[Path]:
    """The temporaries of ``what`` beside ``target`` whose process is gone (killed before
    it could remove them): this machine's, whose process id no longer runs."""
    prefix = f".{target.name}.{what}-{socket.gethostname()}-"
    out = []
    folder = target.parent
    if not folder.is_dir():
        return out
    for path in sorted(folder.iterdir()):
        rest = path.name[len(prefix) :] if path.name.startswith(prefix) else ""
        pid = rest.split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            out.append(path)
    return out


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True
