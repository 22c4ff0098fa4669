"""The ``plain`` layout, the default: the mean of every metric of every job."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biris.report.common import value_of
from biris.report.document import Block, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout


@dataclass(frozen=True)
class PlainData(SectionData):
    """A sweep's metrics, averaged.

    Attributes:
      rows: one per (job label, variant, metric): its runs and their mean.
    """

    rows: tuple[dict, ...] = ()


class PlainLayout(Layout):
    """The mean of every metric (``layout = "plain"``, and any name nobody registered)."""

    name = "plain"

    def compute(self, store, jobs, sweep: SweepInfo) -> PlainData:
        """The mean of every metric of the jobs done.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data.
        """
        acc: dict[tuple, list[float]] = defaultdict(list)
        for j in jobs:
            if j["status"] != "done":
                continue
            for r in store.metrics(j["job_id"]):
                acc[(j["label"], r["variant"], r["name"])].append(value_of(r["value"]))
        rows = [
            {
                "job": k[0],
                "variant": k[1],
                "metric": k[2],
                "runs": len(v),
                "mean": float(np.mean(v)),
            }
            for k, v in sorted(acc.items())
        ]
        return PlainData(sweep, tuple(rows))

    def render(self, data: PlainData, figs: Path) -> list[Block]:
        """The table.

        Args:
          data: the section's data.
          figs: unused (no figures).

        Returns:
          The blocks.
        """
        return [Table(list(data.rows))]


register_layout(PlainLayout(), default=True)
