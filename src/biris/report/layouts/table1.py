"""The ``table1`` layout: Table 1 in the paper's layout, the per-cell details with CIs,
the box plots (Fig. 1(b) and the appendix), the figures per seed group, and rliable's
probability that X+BIRIS has a smaller |reuse error| (and a larger true improvement) than
X, the (task, m) cells as tasks."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from biris._format import count
from biris.experiments.sweep import file_slug
from biris.gridworld.cell import CellResult
from biris.gridworld.table1 import box_plots, paper_layout, seed_set_rows, summarise
from biris.report.aggregates import Improvement, finite, rliable_pairs, stack_runs
from biris.report.common import group_jobs
from biris.report.document import Block, Figure, Heading, Para, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout
from biris.report.minigrid import table1_cells

_NO_JOBS = "No finished jobs yet."


class MethodCell(NamedTuple):
    """One method in one (task, m) cell of Table 1.

    Attributes:
      task: the task's short label ("8x8").
      m: the buffer size.
      method: the method's name ("PG+IS+BIRIS").
      seeds: the cell's runs.
      rel_bias: the relative reuse bias (mean J_hat - mean J) / mean J.
      rel_bias_lo: its 95% CI's lower end.
      rel_bias_hi: its 95% CI's upper end.
      paper_rel_bias: the paper's figure (NaN where it has none).
      mean_j: the mean true return J of the trained policies.
      mean_j_hat: the mean estimated return J_hat.
      improvement: the mean true improvement J(trained) - J(pi_hat).
      bound_coverage: the fraction of runs within Theorem 4's bound.
      delta: the bound's delta.
    """

    task: str
    m: int
    method: str
    seeds: int
    rel_bias: float
    rel_bias_lo: float
    rel_bias_hi: float
    paper_rel_bias: float
    mean_j: float
    mean_j_hat: float
    improvement: float
    bound_coverage: float
    delta: float


class BirisOdds(NamedTuple):
    """rliable's probabilities that X+BIRIS beats X over the cells.

    Attributes:
      label: "X+BIRIS vs X".
      smaller_error: P(a smaller |J_hat - J|).
      larger_improvement: P(a larger true improvement).
    """

    label: str
    smaller_error: Improvement
    larger_improvement: Improvement


class SeedSpread(NamedTuple):
    """How far one family of methods' figure moves between seed groups.

    Attributes:
      label: the family ("PG+IS and PG+WIS").
      median: the median spread (largest minus smallest group).
      median_share: the median spread over |the all-seed figure|.
      largest: the largest spread.
      within: the (cell, method) pairs whose paper figure lies within the groups' range.
      judged: the pairs with a paper figure.
    """

    label: str
    median: float
    median_share: float
    largest: float
    within: int
    judged: int


@dataclass(frozen=True)
class Table1Data(SectionData):
    """A Table 1 sweep's section.

    Attributes:
      cells: the (task, m) cells, seed groups merged, in the paper's order.
      rows: one row per (cell, method) as ``biris.gridworld.table1.summarise`` gives it.
      results: the same rows as the claims read them.
      odds: rliable's X+BIRIS against X, per base estimator that ran with BIRIS.
      seed_sets: where every cell ran in two or more seed groups, the figure per group
        (``seed_set_rows``); else empty.
      groups: the seed groups per cell (their counts) where ``seed_sets`` is not empty.
      group_sizes: the seeds per group (their counts) likewise.
      spreads: the spread between groups per family of methods, likewise.
    """

    cells: tuple[CellResult, ...] = ()
    rows: tuple[dict, ...] = ()
    results: tuple[MethodCell, ...] = ()
    odds: tuple[BirisOdds, ...] = ()
    seed_sets: tuple[dict, ...] = ()
    groups: tuple[int, ...] = ()
    group_sizes: tuple[int, ...] = ()
    spreads: tuple[SeedSpread, ...] = ()

    def result(self, task: str, m: int, method: str) -> MethodCell | None:
        """One method's figures in one cell.

        Args:
          task: the task's short label ("8x8").
          m: the buffer size.
          method: the method ("PG+IS").

        Returns:
          Its figures, None where it did not run.
        """
        found = [r for r in self.results if (r.task, r.m, r.method) == (task, m, method)]
        return found[-1] if found else None

    def summary(self) -> dict:
        """The rows, rliable's aggregates and the figures per seed group.

        Returns:
          ``table1_rows``, ``aggregates`` and (where any) ``seed_sets``; none without cells.
        """
        if not self.cells:
            return {}
        aggregates = {
            o.label: {
                "p_smaller_error": o.smaller_error.p,
                "p_smaller_error_ci": [o.smaller_error.low, o.smaller_error.high],
                "p_larger_improvement": o.larger_improvement.p,
                "p_larger_improvement_ci": [o.larger_improvement.low, o.larger_improvement.high],
            }
            for o in self.odds
        }
        out = {"table1_rows": list(self.rows), "aggregates": aggregates}
        if self.seed_sets:
            out["seed_sets"] = list(self.seed_sets)
        return out

    def place(self) -> tuple:
        """First of the paper's sections.

        Returns:
          The sort key.
        """
        return (0, ())


def _odds(cells, reps: int) -> tuple[BirisOdds, ...]:
    """rliable's P(X+BIRIS > X) for each base X that ran with BIRIS, per-run scores
    -|J_hat - J| (a NaN the lowest) and J(trained) - J(pi_hat)."""
    methods = [mt.name for mt in cells[0].methods]
    pairs_err, pairs_imp = {}, {}
    for base in ("PG+IS", "PG+WIS"):
        if base not in methods or base + "+BIRIS" not in methods:
            continue
        i, k = methods.index(base), methods.index(base + "+BIRIS")
        err = [[-np.abs(c.j_hat[x] - c.j[x]) for c in cells] for x in (k, i)]
        imp = [[c.improvement[x] for c in cells] for x in (k, i)]
        pairs_err[f"{base}+BIRIS vs {base}"] = tuple(finite(stack_runs(e), -1e300) for e in err)
        pairs_imp[f"{base}+BIRIS vs {base}"] = tuple(stack_runs(e) for e in imp)
    if not pairs_err:
        return ()
    errors, gains = rliable_pairs(pairs_err, reps, 0), rliable_pairs(pairs_imp, reps, 1)
    return tuple(BirisOdds(e.label, e, g) for e, g in zip(errors, gains))


def _spread(label: str, rows: list[dict]) -> SeedSpread | None:
    """The spread between seed groups of the rows of one family (None for no figure)."""
    spreads = [r["spread"] for r in rows if np.isfinite(r["spread"])]
    if not spreads:
        return None
    rel = [r["spread"] / abs(r["all"]) for r in rows if np.isfinite(r["spread"]) and r["all"] != 0]
    judged = [r["paper within range"] for r in rows if r["paper within range"] is not None]
    return SeedSpread(
        label, np.median(spreads), np.median(rel), max(spreads), sum(judged), len(judged)
    )


def _seed_sets(cells, jobs) -> dict:
    """Where every cell ran in two or more seed groups (jobs): each figure per group."""
    sets: dict[tuple, list] = {}
    for group in group_jobs(jobs).values():
        p = group[0]["params"]
        sets[(p["task"], p["m"])] = sorted((tuple(j["seeds"]) for j in group), key=min)
    if not cells or any(len(sets.get((c.task, c.m), ())) < 2 for c in cells):
        return {}
    rows = [r for c in cells for r in seed_set_rows(c, sets[(c.task, c.m)])]
    spreads = []
    for label, biris in (("PG+IS and PG+WIS", False), ("PG+IS+BIRIS and PG+WIS+BIRIS", True)):
        mine = [r for r in rows if r["method"] != "J(pi_hat)" and ("BIRIS" in r["method"]) == biris]
        spreads.append(_spread(label, mine))
    return {
        "seed_sets": tuple(rows),
        "groups": tuple(sorted({len(sets[(c.task, c.m)]) for c in cells})),
        "group_sizes": tuple(sorted({len(x) for c in cells for x in sets[(c.task, c.m)]})),
        "spreads": tuple(s for s in spreads if s is not None),
    }


def _details(rows) -> list[dict]:
    """The per-cell table: each figure with its CI."""
    return [
        {
            "task": r["task"],
            "m": r["m"],
            "method": r["method"],
            "rel. bias [CI]": f"{r['rel_bias']:.2f} [{r['rel_bias_lo']:.2f}, "
            f"{r['rel_bias_hi']:.2f}]",
            "mean of ratios": r["rel_bias_mean_of_ratios"],
            "J": r["mean_j"],
            "J_hat": r["mean_j_hat"],
            "improvement [CI]": f"{r['improvement']:.4f} [{r['improvement_lo']:.4f}, "
            f"{r['improvement_hi']:.4f}]",
            "eps2": r["mean_eps2"],
            "coverage": r["bound_coverage"],
        }
        for r in rows
    ]


def _seed_set_blocks(data: Table1Data) -> list[Block]:
    lines = [
        f"{s.label}: the figure moves between groups by a median of "
        f"{s.median:.3f} ({100 * s.median_share:.0f}% of its all-seed "
        f"value), at most {s.largest:.3f}; the paper's figure lies within the "
        f"groups' range in {s.within}/{s.judged} (cell, method) pairs."
        for s in data.spreads
    ]
    return [
        Heading("Between seed groups", 3),
        Para(
            f"The same cells over {count(list(data.groups), 'disjoint seed group')} of "
            f"{count(list(data.group_sizes), 'seed')}: the relative reuse bias of each group, "
            "of all seeds, and the spread (largest minus smallest group). A figure that one "
            "group gives and another does not is a property of the seeds, not of the method. "
            "The row J(pi_hat) is the behaviour policy's mean exact return per group, the "
            "figure's denominator. " + " ".join(lines)
        ),
        Table(list(data.seed_sets), digits=3),
    ]


def _odds_blocks(data: Table1Data) -> list[Block]:
    rows = [
        {
            "comparison": o.label,
            "P(smaller abs reuse error) [95% CI]": f"{o.smaller_error.p:.3f} "
            f"[{o.smaller_error.low:.3f}, {o.smaller_error.high:.3f}]",
            "P(larger true improvement) [95% CI]": f"{o.larger_improvement.p:.3f} "
            f"[{o.larger_improvement.low:.3f}, {o.larger_improvement.high:.3f}]",
        }
        for o in data.odds
    ]
    reps = data.sweep.reps
    return [
        Heading("rliable aggregates", 3),
        Para(
            f"Probability of improvement (Agarwal et al. 2021) of X+BIRIS over X, the "
            f"{len(data.cells)} (task, m) cells as tasks, per-run scores -|J_hat - J| and "
            f"J(trained) - J(pi_hat); stratified-bootstrap 95% CIs ({reps} resamples). "
            "0.5 = no difference."
        ),
        Table(rows),
    ]


class Table1Layout(Layout):
    """Table 1 of the paper and its details (``layout = "table1"``)."""

    name = "table1"

    def compute(self, store, jobs, sweep: SweepInfo) -> Table1Data:
        """Table 1's cells and rows, the figures per seed group and rliable's odds.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no cells before a job is done).
        """
        cells = table1_cells(store, jobs)
        if not cells:
            return Table1Data(sweep)
        rows = [r for c in cells for r in summarise(c)]
        results = [MethodCell(**{k: r[k] for k in MethodCell._fields}) for r in rows]
        return Table1Data(
            sweep,
            tuple(cells),
            tuple(rows),
            tuple(results),
            _odds(cells, sweep.reps),
            **_seed_sets(cells, jobs),
        )

    def render(self, data: Table1Data, figs: Path) -> list[Block]:
        """Table 1, the per-cell table, the figures per seed group, the box plots, rliable.

        Args:
          data: the section's data.
          figs: the folder for the box plots.

        Returns:
          The blocks.
        """
        if not data.cells:
            return [Para(_NO_JOBS)]
        cells, first = data.cells, data.cells[0].methods
        layout, bold = paper_layout(data.rows)
        n_seeds = sorted({len(c.seeds) for c in cells})
        blocks: list[Block] = [
            Para(
                f"{len({c.task for c in cells})} tasks x {len({c.m for c in cells})} buffer "
                f"sizes x {len(first)} methods, {count(n_seeds, 'seed')} per cell; BIRIS alpha "
                f"{first[-1].alpha:g}, Adam lr {first[0].lr:g}, {first[0].steps} "
                f"steps, delta {cells[0].delta:g}. Relative reuse bias (mean J_hat - mean J) "
                "/ mean J, ours (paper); lowest |bias| of each column in bold."
            ),
            Table(layout, bold),
            Heading("Per cell", 3),
            Para(
                "95% paired-bootstrap CIs; improvement = J(trained) - J(pi_hat); coverage = "
                "fraction of runs with |J_hat_IS - J| <= Theorem 4's bound."
            ),
            Table(_details(data.rows), digits=3),
        ]
        if data.seed_sets:
            blocks += _seed_set_blocks(data)
        slug = file_slug(data.sweep.name)
        box_plots(cells, figs / f"{slug}_boxplots.png")
        caption = (
            "J (blue) and J_hat (green) per method and cell; whiskers min to max, box "
            "quartiles, green plus the mean."
        )
        blocks.append(Figure(figs / f"{slug}_boxplots.png", caption))
        fig1b = [c for c in cells if c.task == "MiniGrid-Empty-8x8-v0" and c.m == 30]
        if fig1b:
            box_plots(fig1b, figs / f"{slug}_fig1b.png")
            caption = "Figure 1(b): MiniGrid-Empty-8x8, m = 30."
            blocks.append(Figure(figs / f"{slug}_fig1b.png", caption))
        return blocks + (_odds_blocks(data) if data.odds else [])


register_layout(Table1Layout())
