"""Agent tests compile at XLA optimisation level 0 (same results, ~5x faster compiles).

The slow tests are opt-in (``--runslow`` or ``BIRIS_RUNSLOW=1``, see tests/conftest.py).
"""

import os

os.environ.setdefault("BIRIS_FAST_COMPILE", "1")
