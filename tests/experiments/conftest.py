"""Training jobs in these tests compile at XLA optimisation level 0 (same results, faster)."""

import os

os.environ.setdefault("BIRIS_FAST_COMPILE", "1")
