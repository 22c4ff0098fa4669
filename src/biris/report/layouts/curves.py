"""The ``curves`` layout: any task's training runs (a user's own sweep, ``biris train
--store``): return and reuse-error curves with std bands, best return with a CI, and
rliable's probability that one variant beats another on the same task."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from biris._format import format_mean_std as _pm
from biris.agents.plots import plot_curves
from biris.agents.result import RunResult
from biris.experiments.sweep import file_slug
from biris.report.aggregates import Improvement, rliable_pairs
from biris.report.document import Block, Figure, Heading, Para, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout
from biris.report.mujoco import DIVERGED_RULE, diverged_note, mujoco_results, n_diverged

_CURVES = (
    ("return_mean", "Test return (mean ± std over seeds)."),
    (
        "reuse_error",
        "Actor-critic reuse error (Sec. 4.3): mean Q(s, "
        "pi(s)) over buffer states - discounted MC test return.",
    ),
)


class MeanCI(NamedTuple):
    """A mean over seeds with its 95% percentile-bootstrap CI.

    Attributes:
      mean: the mean of the finite values.
      low: the CI's lower end (NaN for fewer than two values).
      high: its upper end (likewise).
      n: the finite values.
    """

    mean: float
    low: float
    high: float
    n: int


class CurvesRow(NamedTuple):
    """One variant on one task.

    Attributes:
      label: the variant's label.
      env: the task.
      steps: the steps of a run.
      seeds: the seeds counted.
      figure: Table 2's (mean, std).
      best_per_seed: (mean, std) over seeds of each seed's best evaluation.
      best: the mean of each seed's best, with its CI.
      final: (mean, std) of the last evaluation over the seeds that reached it, None if none.
      final_seeds: those seeds.
      final_reuse_error: their mean reuse error there, None if none.
      diverged: the seeds that diverged after an evaluation (counted).
      diverged_early: those that diverged before their first one (not counted).
    """

    label: str
    env: str
    steps: int
    seeds: int
    figure: tuple[float, float]
    best_per_seed: tuple[float, float]
    best: MeanCI
    final: tuple[float, float] | None
    final_seeds: int
    final_reuse_error: float | None
    diverged: int
    diverged_early: int


@dataclass(frozen=True)
class CurvesData(SectionData):
    """A training runs sweep's section.

    Attributes:
      rows: one per (variant, task), by task then label.
      runs: the same runs, for the curves.
      pairs: rliable's P(X > Y) of each two variants on the same task.
    """

    rows: tuple[CurvesRow, ...] = ()
    runs: tuple[RunResult, ...] = ()
    pairs: tuple[Improvement, ...] = ()

    def summary(self) -> dict:
        """Every row's figures and every pair's probability of improvement.

        Returns:
          ``curves`` ("label|task" and "P pair": figures); none without rows.
        """
        if not self.rows:
            return {}
        out: dict = {
            f"{r.label}|{r.env}": {
                "table2": r.figure,
                "best_per_seed": r.best_per_seed,
                "seeds": r.seeds,
                "steps": r.steps,
                "diverged": r.diverged,
            }
            for r in self.rows
        }
        for p in self.pairs:
            out[f"P {p.label}"] = {"p": p.p, "ci": [p.low, p.high]}
        return {"curves": out}


def _mean_ci(x: np.ndarray) -> MeanCI:
    """Mean of the finite entries of ``x`` with its 95% percentile-bootstrap CI."""
    from biris.ope.reuse import bootstrap_ci

    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return MeanCI(x.mean() if len(x) else np.nan, np.nan, np.nan, len(x))
    lo, hi = bootstrap_ci(lambda a, axis=-1: np.mean(a, axis=axis), x)
    return MeanCI(x.mean(), lo, hi, len(x))


def _ci_text(m: MeanCI) -> str:
    if m.n < 2:
        return f"{m.mean:.1f}" if m.n else "n/a"
    return f"{m.mean:.1f} [{m.low:.1f}, {m.high:.1f}]"


def _row(r: RunResult, label: str) -> CurvesRow:
    final = np.asarray(r.curves["return_mean"])[:, -1]
    ended = ~np.isnan(final)
    done = bool(ended.any())
    return CurvesRow(
        label,
        r.config.env,
        r.config.steps,
        len(r.seeds),
        r.table2_figure(),
        r.best_per_seed(),
        _mean_ci(r.best()),
        (final[ended].mean(), final[ended].std()) if done else None,
        int(ended.sum()),
        float(np.asarray(r.curves["reuse_error"])[ended, -1].mean()) if done else None,
        n_diverged(r),
        n_diverged(r, counted=False),
    )


def _shown(rows) -> list[dict]:
    return [
        {
            "variant": r.label,
            "env": r.env,
            "steps x seeds": f"{r.steps} x {r.seeds}"
            + diverged_note(r.diverged, r.diverged_early, r.seeds),
            "best return": _pm(r.figure, r.seeds),
            "best per seed [95% CI]": _ci_text(r.best),
            "final return": _pm(r.final, r.final_seeds) if r.final else "n/a",
            "final reuse error": "n/a" if r.final is None else r.final_reuse_error,
        }
        for r in rows
    ]


class CurvesLayout(Layout):
    """Any task's training runs (``layout = "curves"``)."""

    name = "curves"

    def compute(self, store, jobs, sweep: SweepInfo) -> CurvesData:
        """Every run's figures and rliable's P(X > Y) between variants of a task.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no rows before a job is done).
        """
        results = mujoco_results(store, jobs)
        if not results:
            return CurvesData(sweep)
        results.sort(key=lambda x: (x[0].config.env, x[1]))
        pairs = {}
        for i, (x, lx) in enumerate(results):
            for y, ly in results[i + 1 :]:
                if x.config.env == y.config.env:
                    pairs[f"{lx} vs {ly} ({x.config.env})"] = (x.best()[:, None], y.best()[:, None])
        return CurvesData(
            sweep,
            tuple(_row(r, label) for r, label in results),
            tuple(r for r, _ in results),
            tuple(rliable_pairs(pairs, sweep.reps, 3)) if pairs else (),
        )

    def render(self, data: CurvesData, figs: Path) -> list[Block]:
        """The table, rliable's aggregates and the curves.

        Args:
          data: the section's data.
          figs: the folder for the curves.

        Returns:
          The blocks.
        """
        if not data.rows:
            return [Para("No finished jobs yet.")]
        blocks: list[Block] = [
            Para(
                "Best return: the maximum over the evaluations after the random warm-up of "
                "the across-seed mean test return (std at that evaluation); best per seed: the "
                "mean of each seed's best, with a 95% bootstrap CI over seeds."
            ),
            Table(_shown(data.rows), digits=2),
        ]
        if any(r.diverged for r in data.runs):
            blocks.insert(0, Para(DIVERGED_RULE))
        if data.pairs:
            p_rows = [
                {
                    "comparison": p.label,
                    "P(X > Y) [95% CI]": f"{p.p:.3f} [{p.low:.3f}, {p.high:.3f}]",
                }
                for p in data.pairs
            ]
            blocks += [
                Heading("rliable aggregates", 3),
                Para(
                    "Probability of improvement (Agarwal et al. 2021) of each variant over "
                    "another on the same task, over each seed's best return; stratified-"
                    f"bootstrap 95% CIs ({data.sweep.reps} resamples). 0.5 = no difference."
                ),
                Table(p_rows),
            ]
        labels = [r.label for r in data.rows]
        for metric, caption in _CURVES:
            path = figs / f"{file_slug(data.sweep.name)}_{metric}.png"
            plot_curves(list(data.runs), path, metric=metric, labels=labels)
            blocks.append(Figure(path, caption))
        return blocks


register_layout(CurvesLayout())
