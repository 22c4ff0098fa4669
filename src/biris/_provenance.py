"""Where a result came from: the git revision of the code that produced it."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path


@functools.cache
def git_revision() -> str | None:
    """``git rev-parse HEAD`` of the checkout biris runs from (None outside a checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=5,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None
