"""The ``tradeoff`` layout: BIRIS against the simpler remedies (fewer gradient steps, a
smaller learning rate) at equal true improvement, by a paired bootstrap over the seeds."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from biris._format import count
from biris.experiments.sweep import file_slug
from biris.gridworld.tradeoff import VERDICTS, paired_verdicts, tradeoff_plot, tradeoff_rows
from biris.report.document import Block, Figure, Para, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout
from biris.report.minigrid import table1_cells

_DIFF = "|BIRIS| - |remedies|"


@dataclass(frozen=True)
class TradeoffData(SectionData):
    """A trade-off sweep's section.

    Attributes:
      m: the buffer size (0 before a job is done).
      seeds: the seeds per recipe.
      points: one row per (task, estimator, recipe) (``tradeoff_rows``): the figure plotted.
      verdicts: one row per BIRIS point against the remedies (``paired_verdicts``).
      wins: the points where BIRIS has the lower |bias|, CI below 0.
      losses: those where the remedies have, CI above 0.
      unclear: those whose CI spans 0.
      comparable: the points inside the remedies' range of true improvement.
      point_wins: the points where BIRIS is lower on the point estimate alone.
      chosen: per task and estimator, the alpha with the smallest |bias| against alpha 0.
    """

    m: int = 0
    seeds: int = 0
    points: tuple[dict, ...] = ()
    verdicts: tuple[dict, ...] = ()
    wins: int = 0
    losses: int = 0
    unclear: int = 0
    comparable: int = 0
    point_wins: int = 0
    chosen: tuple[dict, ...] = ()

    def summary(self) -> dict:
        """The counts of verdicts, the verdicts and the chosen alphas.

        Returns:
          ``tradeoff``; none before a job is done.
        """
        if not self.points:
            return {}
        keys = ("wins", "losses", "unclear", "comparable", "point_wins")
        counts = {k: getattr(self, k) for k in keys}
        return {
            "tradeoff": counts
            | {"verdicts": list(self.verdicts), "chosen_alpha": list(self.chosen)}
        }

    def place(self) -> tuple:
        """Second of the paper's sections.

        Returns:
          The sort key.
        """
        return (1, ())


def _chosen(rows) -> list[dict]:
    """Per task and estimator, the BIRIS alpha with the smallest |bias| (the base recipe,
    alpha 0, included), beside the base recipe."""
    chosen = []
    for task, est in dict.fromkeys((r["task"], r["estimator"]) for r in rows):
        pts = [
            r
            for r in rows
            if r["task"] == task
            and r["estimator"] == est
            and r["family"] in ("base", "BIRIS (alpha)")
        ]
        best = min(pts, key=lambda r: abs(r["rel_bias"]))
        base = next(r for r in pts if r["family"] == "base")
        chosen.append(
            {
                "task": task,
                "estimator": est,
                "alpha": best["alpha"],
                "rel. bias": best["rel_bias"],
                "improvement": best["improvement"],
                "rel. bias at alpha 0": base["rel_bias"],
                "improvement at alpha 0": base["improvement"],
            }
        )
    return chosen


def _shown(verdicts) -> list[dict]:
    """The verdicts as shown: the difference with its CI in one column."""
    return [
        {k: v for k, v in r.items() if k not in (_DIFF, "ci_low", "ci_high")}
        | {
            f"{_DIFF} [95% CI]": (
                "-"
                if r["verdict"] == VERDICTS[3]
                else f"{r[_DIFF]:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
            )
        }
        for r in verdicts
    ]


class TradeoffLayout(Layout):
    """BIRIS against the simpler remedies (``layout = "tradeoff"``)."""

    name = "tradeoff"

    def compute(self, store, jobs, sweep: SweepInfo) -> TradeoffData:
        """Every recipe's figure and the paired verdicts.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no points before a job is done).
        """
        cells = table1_cells(store, jobs)
        if not cells:
            return TradeoffData(sweep)
        rows = tradeoff_rows(cells)
        table = paired_verdicts(cells, reps=sweep.reps)
        counts = {v: sum(r["verdict"] == v for r in table) for v in VERDICTS}
        return TradeoffData(
            sweep,
            m=cells[0].m,
            seeds=len(cells[0].seeds),
            points=tuple(rows),
            verdicts=tuple(table),
            wins=counts[VERDICTS[0]],
            losses=counts[VERDICTS[1]],
            unclear=counts[VERDICTS[2]],
            comparable=len(table) - counts[VERDICTS[3]],
            point_wins=sum(r[_DIFF] < 0 for r in table),  # NaN compares False
            chosen=tuple(_chosen(rows)),
        )

    def render(self, data: TradeoffData, figs: Path) -> list[Block]:
        """The verdicts, the chosen alphas and the plot of every recipe.

        Args:
          data: the section's data.
          figs: the folder for the plot.

        Returns:
          The blocks.
        """
        if not data.points:
            return [Para("No finished jobs yet.")]
        path = figs / f"{file_slug(data.sweep.name)}_tradeoff.png"
        tradeoff_plot(list(data.points), path)
        return [
            Para(
                f"m = {data.m}, {count(data.seeds, 'seed')}; every recipe of a task shares the "
                "seeds' networks and buffers. A BIRIS point is compared with the remedies "
                "without BIRIS (fewer steps, smaller lr) at the same true improvement "
                "J(trained) - J(pi_hat), by a paired bootstrap over the seeds of d = "
                f"|bias(BIRIS)| - |bias(remedies)| ({data.sweep.reps} resamples, 95%). Of "
                f"{data.comparable} comparable points, **BIRIS is lower in {data.wins}, the "
                f"remedies in {data.losses}, and {data.unclear} show no clear difference** "
                f"(on point estimates alone BIRIS would be lower in {data.point_wins})."
            ),
            Table(_shown(data.verdicts)),
            Para(
                "The alpha with the smallest |bias| per task and estimator (chosen by "
                "outcome, declared as such), against the base recipe (alpha 0):"
            ),
            Table(list(data.chosen), digits=4),
            Figure(
                path,
                "Relative reuse bias against true improvement: BIRIS over alpha, "
                "fewer steps, smaller lr (top: IS, bottom: WIS).",
            ),
        ]


register_layout(TradeoffLayout())
