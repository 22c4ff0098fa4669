"""What the MiniGrid layouts of a report share: the stored per-run metrics read back as
``CellResult`` (plain data, no JAX)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from biris.experiments.store import Store
from biris.gridworld.cell import CellResult
from biris.gridworld.kind import MINIGRID_METRICS, MinigridKind
from biris.gridworld.table1 import TASK_LABELS
from biris.report.common import group_jobs, value_of


def table1_cells(store: Store, jobs: list[dict], checkpoint: int | None = None) -> list[CellResult]:
    """The (task, m) cells of a sweep's MiniGrid jobs, rebuilt from the stored per-run
    metrics, seed groups merged.

    Args:
      store: the results store.
      jobs: the sweep's jobs (only those done are read).
      checkpoint: the cells of a checkpointed job after that many steps; None: at its end.

    Returns:
      The cells, in the paper's order of tasks, then by m.
    """
    kind = MinigridKind()
    cells = []
    for group in group_jobs(jobs).values():
        params = group[0]["params"]
        methods = kind.methods(params)
        values: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
        for j in group:
            for r in store.metrics(j["job_id"]):
                values[(r["variant"], r["seed"])][r["name"]] = value_of(r["value"])
        seeds = sorted({s for _, s in values})
        tag = "" if checkpoint is None else f"@{checkpoint}"
        arr = {
            name: np.array([[values[(mt.name + tag, s)][name] for s in seeds] for mt in methods])
            for name in MINIGRID_METRICS
        }
        cells.append(
            CellResult(
                task=params["task"],
                m=params["m"],
                seeds=tuple(seeds),
                methods=methods,
                delta=params["delta"],
                j=arr["j"],
                j_hat=arr["j_hat"],
                j_hat_is=arr["j_hat_is"],
                j_hat_wis=arr["j_hat_wis"],
                p_goal=arr["p_goal"],
                eps1=arr["eps1"],
                eps2=arr["eps2"],
                ess=arr["ess"],
                j_behavior=arr["j_behavior"][0],
                buffer_return=arr["buffer_return"][0],
            )
        )
    order = list(TASK_LABELS)
    cells.sort(key=lambda c: (order.index(c.task) if c.task in order else len(order), c.task, c.m))
    return cells
