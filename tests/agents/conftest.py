"""Agent tests compile at XLA optimisation level 0 (same results, ~5x faster compiles).

The slow tests (``-m slow`` with ``--runslow`` or ``BIRIS_RUNSLOW=1``) are opt-in.
"""

import os

import pytest

os.environ.setdefault("BIRIS_FAST_COMPILE", "1")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow", default=False) or os.environ.get("BIRIS_RUNSLOW"):
        return
    skip = pytest.mark.skip(reason="opt-in slow test: pass --runslow or set BIRIS_RUNSLOW=1")
    for item in items:
        if "slow" in item.keywords and "tests/agents" in str(item.fspath):
            item.add_marker(skip)
