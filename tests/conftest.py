"""Opt-in slow tests: ``@pytest.mark.slow`` runs only with ``--runslow`` or ``BIRIS_RUNSLOW=1``."""

import os

import pytest


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run the slow tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow") or os.environ.get("BIRIS_RUNSLOW"):
        return
    skip = pytest.mark.skip(reason="opt-in slow test: pass --runslow or set BIRIS_RUNSLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
