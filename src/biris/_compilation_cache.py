"""JAX's persistent compilation cache, on by default under the user's cache folder.

Most of a short run is XLA compiling the same programs again: ``biris table1 --quick``
spends about 14 of its 28 s compiling on a 2-core machine. With the cache, a program
compiled once (by any biris process) is read back from disk, and the numbers are the
same bit for bit (the cached executable is the one that was compiled).

- Where: ``$BIRIS_COMPILATION_CACHE``, else ``$XDG_CACHE_HOME/biris/jax``, else
  ``~/.cache/biris/jax``. The folder is only a cache: deleting it is always safe.
- Off: ``BIRIS_COMPILATION_CACHE=0`` (or ``off``).
- A ``JAX_COMPILATION_CACHE_DIR`` the user set is kept as it is.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

MIN_COMPILE_S = 0.1
"""Programs that compile faster than this are not cached (JAX's default is 1 s, which
leaves out nearly every program of a MiniGrid cell)."""


def cache_dir() -> Path | None:
    """The folder of the compilation cache, None when it is turned off.

    Returns:
      ``$BIRIS_COMPILATION_CACHE``, else the ``biris/jax`` folder of the user's cache
      folder; None for ``BIRIS_COMPILATION_CACHE=0`` or ``off``.
    """
    chosen = os.environ.get("BIRIS_COMPILATION_CACHE", "")
    if chosen.strip().lower() in ("0", "off", "false", "no"):
        return None
    if chosen.strip():
        return Path(chosen).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "biris" / "jax"


def enable() -> None:
    """Point JAX's persistent compilation cache at ``cache_dir()`` unless the user chose
    one: through JAX's environment variables before JAX is imported (worker processes
    inherit them), or its config when it already is."""
    folder = cache_dir()
    if folder is None or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", str(MIN_COMPILE_S))
    jax = sys.modules.get("jax")
    if jax is not None:
        jax.config.update("jax_compilation_cache_dir", str(folder))
        jax.config.update(
            "jax_persistent_cache_min_compile_time_secs",
            float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
        )
