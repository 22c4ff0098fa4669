"""Store rows as the report's sections read them."""

from __future__ import annotations

import math

from biris.experiments.sweep import canonical_json


def value_of(v) -> float:
    """A stored value as a float.

    Args:
      v: the store's value (None for a NaN, which SQLite holds as NULL).

    Returns:
      The float, NaN for None.
    """
    return math.nan if v is None else float(v)


def group_jobs(jobs: list[dict]) -> dict[str, list[dict]]:
    """The done jobs grouped by parameters: different seed groups of one cell together.

    Args:
      jobs: jobs as ``Store.jobs`` gives them.

    Returns:
      {canonical parameters: the done jobs with them}, in the jobs' order.
    """
    groups: dict[str, list[dict]] = {}
    for j in jobs:
        if j["status"] == "done":
            groups.setdefault(canonical_json(j["params"]), []).append(j)
    return groups
