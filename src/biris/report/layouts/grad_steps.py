"""The ``grad-steps`` layout: the relative reuse bias and the true improvement of the
same training runs evaluated after each checkpointed number of gradient steps."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from biris._format import count
from biris.experiments.sweep import file_slug
from biris.gridworld.table1 import summarise
from biris.gridworld.tradeoff import grad_steps_plot, grad_steps_table
from biris.report.document import Block, Figure, Para, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout
from biris.report.minigrid import table1_cells


@dataclass(frozen=True)
class GradStepsData(SectionData):
    """A gradient-steps sweep's section.

    Attributes:
      jobs_done: the sweep's jobs done (none: the section says so and holds nothing).
      rows: one row per (cell, method, checkpoint) (``summarise`` without CIs, with
        ``steps``), by task, method and steps: the figure plotted.
      table: the table of ``grad_steps_table``.
      checkpoints: the gradient steps evaluated.
      seeds: the seeds per cell (their counts).
      m: the buffer size.
      lr: Adam's learning rate.
      alpha: BIRIS's alpha.
    """

    jobs_done: int = 0
    rows: tuple[dict, ...] = ()
    table: tuple[dict, ...] = ()
    checkpoints: tuple[int, ...] = ()
    seeds: tuple[int, ...] = ()
    m: int = 0
    lr: float = 0.0
    alpha: float = 0.0

    def summary(self) -> dict:
        """The table.

        Returns:
          ``grad_steps``; none before a job is done.
        """
        return {"grad_steps": list(self.table)} if self.jobs_done else {}

    def place(self) -> tuple:
        """Third of the paper's sections.

        Returns:
          The sort key.
        """
        return (2, ())


class GradStepsLayout(Layout):
    """The bias over gradient steps (``layout = "grad-steps"``)."""

    name = "grad-steps"

    def compute(self, store, jobs, sweep: SweepInfo) -> GradStepsData:
        """Every checkpoint's cells, summarised.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no rows before a job is done).
        """
        done = [j for j in jobs if j["status"] == "done"]
        if not done:
            return GradStepsData(sweep)
        checkpoints = sorted({n for j in done for n in j["params"].get("checkpoints") or []})
        rows, seeds = [], set()
        for n in checkpoints:
            for cell in table1_cells(store, done, checkpoint=n):
                seeds.add(len(cell.seeds))
                for r in summarise(cell, confidence=None):  # the table shows no CIs
                    rows.append(r | {"steps": n})
        rows.sort(key=lambda r: (r["task"], r["method"], r["steps"]))
        p = done[0]["params"]
        return GradStepsData(
            sweep,
            jobs_done=len(done),
            rows=tuple(rows),
            table=tuple(grad_steps_table(rows)),
            checkpoints=tuple(checkpoints),
            seeds=tuple(sorted(seeds)),
            m=p["m"],
            lr=p["lr"],
            alpha=p["alpha"],
        )

    def render(self, data: GradStepsData, figs: Path) -> list[Block]:
        """The table and the plot.

        Args:
          data: the section's data.
          figs: the folder for the plot.

        Returns:
          The blocks.
        """
        if not data.jobs_done:
            return [Para("No finished jobs yet.")]
        path = figs / f"{file_slug(data.sweep.name)}_grad_steps.png"
        grad_steps_plot(list(data.rows), path)
        return [
            Para(
                f"m = {data.m}, {count(list(data.seeds), 'seed')}, Adam lr {data.lr:g}, "
                f"BIRIS alpha {data.alpha:g}: the same training runs evaluated after "
                f"{', '.join(map(str, data.checkpoints))} steps."
            ),
            Table(list(data.table)),
            Figure(
                path, "Relative reuse bias (top) and true improvement (bottom) over gradient steps."
            ),
        ]


register_layout(GradStepsLayout())
