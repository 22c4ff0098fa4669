"""Store rows as the report's sections read them."""

from __future__ import annotations

import math

from biris.experiments.sweep import canonical_json


def value_of(v):
    return math.nan if v is None else float(v)


def group_jobs(jobs: list[dict]) -> dict[str, list[dict]]:
    """Done jobs with equal parameters (different seed groups) belong together."""
    groups: dict[str, list[dict]] = {}
    for j in jobs:
        if j["status"] == "done":
            groups.setdefault(canonical_json(j["params"]), []).append(j)
    return groups
