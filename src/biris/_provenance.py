"""Where a result came from: the git revision of the code that produced it."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

DIRTY = "-dirty"


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], capture_output=True, text=True, cwd=Path(__file__).parent, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.cache
def git_revision() -> str | None:
    """``git rev-parse HEAD`` of the checkout biris runs from, with ``-dirty`` appended
    when a tracked file of the package (its code and shipped sweeps) differs from that
    revision, so that the code that ran is not the revision's; None outside a checkout."""
    rev = _git("rev-parse", "HEAD")
    if not rev:
        return None
    changed = _git("status", "--porcelain", "--untracked-files=no", "--", ".")
    return rev + DIRTY if changed else rev


def short_revision(rev: str) -> str:
    """The first 10 characters of a revision, keeping its ``-dirty`` mark."""
    return rev[:10] + (DIRTY if rev.endswith(DIRTY) else "")
