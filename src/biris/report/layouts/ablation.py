"""The ``ablation`` layout: one row per value of the swept parameter, each run with BIRIS
set against the same run without it (rliable's P(X > Y)), with the return curves."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from biris._format import format_mean_std as _pm
from biris.agents.plots import plot_curves
from biris.agents.result import RunResult
from biris.experiments.sweep import file_slug
from biris.published import PAPER_TABLE2_TASKS
from biris.report.aggregates import Improvement, rliable_pairs
from biris.report.document import Block, Figure, Para, Table
from biris.report.layout import OTHER_PLACE, Layout, SectionData, SweepInfo, register_layout
from biris.report.mujoco import DIVERGED_RULE, diverged_note, mujoco_results, n_diverged, smoothness

PAPER_ABLATIONS = ("biris_beta", "biris_alpha")
"""The paper's ablations (Appendix D), in its order: of the clip (C9) and of alpha (C10)."""


class AblationRow(NamedTuple):
    """One run of an ablation.

    Attributes:
      label: the row's values of the varied keys, as text ("biris_beta -1").
      key: {varied key: its value}; "n/a" for a BIRIS setting of a run without BIRIS.
      method: the method, as configured.
      env: the task.
      steps: the steps of a run.
      seeds: the seeds counted.
      figure: Table 2's (mean, std).
      best_per_seed: (mean, std) over seeds of each seed's best evaluation.
      smoothness: the curve spread of C11.
      final: (mean, std) of the last evaluation over the seeds that reached it, None if none.
      final_seeds: those seeds.
      final_reuse_error: their mean reuse error there, None if none.
      diverged: the seeds that diverged after an evaluation (counted).
      diverged_early: those that diverged before their first one (not counted).
      vs_base: rliable's P(this > the same run with BIRIS off), None where there is none.
      base_seeds: that run's seeds (0 where there is none).
    """

    label: str
    key: dict
    method: str
    env: str
    steps: int
    seeds: int
    figure: tuple[float, float]
    best_per_seed: tuple[float, float]
    smoothness: float
    final: tuple[float, float] | None
    final_seeds: int
    final_reuse_error: float | None
    diverged: int
    diverged_early: int
    vs_base: Improvement | None
    base_seeds: int


@dataclass(frozen=True)
class AblationData(SectionData):
    """An ablation sweep's section.

    Attributes:
      varied: the keys the sweep varies (``varied_keys``).
      rows: one per run, n/a first, then by value.
      runs: the same runs, for the curves.
    """

    varied: tuple[str, ...] = ()
    rows: tuple[AblationRow, ...] = ()
    runs: tuple[RunResult, ...] = ()

    def on_paper_tasks(self) -> bool:
        """Whether it is one of the paper's: it ran, and only on Table 2's tasks.

        Returns:
          True if so.
        """
        return bool(self.rows) and all(r.env in PAPER_TABLE2_TASKS for r in self.rows)

    def size(self) -> tuple[int, int]:
        """How large the budget is: most steps of a run, fewest seeds.

        Returns:
          The size (zeros for no runs).
        """
        if not self.rows:
            return (0, 0)
        return (max(r.steps for r in self.rows), min(r.seeds for r in self.rows))

    def summary(self) -> dict:
        """Every row's figures.

        Returns:
          ``ablation`` (row label: figures); none without rows.
        """
        if not self.rows:
            return {}
        out = {}
        for r in self.rows:
            out[r.label] = {
                "key": r.key,
                "table2": r.figure,
                "best_per_seed": r.best_per_seed,
                "smoothness": r.smoothness,
                "final": list(r.final) if r.final else None,
                "steps": r.steps,
                "seeds": r.seeds,
                "env": r.env,
                "diverged": r.diverged,
                "diverged_early": r.diverged_early,
            }
            if r.vs_base:
                p = r.vs_base
                out[r.label]["p_vs_biris_off"] = {"p": p.p, "ci": [p.low, p.high]}
        return {"ablation": out}

    def place(self) -> tuple:
        """After Table 2, the paper's ablations in its order, by budget, largest first;
        any other after the paper's sections.

        Returns:
          The sort key.
        """
        if self.on_paper_tasks():
            for k, key in enumerate(PAPER_ABLATIONS):
                if set(self.varied) == {key}:
                    return (4 + k, tuple(-x for x in self.size()))
        return OTHER_PLACE


def varied_keys(spec: dict) -> list[str]:
    """The parameters an ablation sweep varies: grid keys with more than one value, then
    the keys on which its ``[[variant]]`` blocks differ (a variant without a key has the
    value of ``[fixed]``, or the default).

    Args:
      spec: the sweep as stored.

    Returns:
      The keys; ``["label"]`` if none.
    """
    grid = [k for k, v in spec.get("grid", {}).items() if len(v) > 1]
    variants, fixed = spec.get("variant", []), spec.get("fixed", {})
    keys = [k for v in variants for k in v if k not in grid]
    differ = [
        k for k in dict.fromkeys(keys) if len({repr(v.get(k, fixed.get(k))) for v in variants}) > 1
    ]
    return grid + differ or ["label"]


def _base_index(r, results) -> int | None:
    """Where in ``results`` the run an ablation row with BIRIS on is set against lies:
    BIRIS off, with the same algorithm, replay, task and budget (None where there is none)."""

    def setting(c):
        return c.env, c.algo, c.replay, c.steps

    if r.config.biris_alpha == 0:
        return None
    return next(
        (
            i
            for i, (b, _) in enumerate(results)
            if b.config.biris_alpha == 0 and setting(b.config) == setting(r.config)
        ),
        None,
    )


def _value(config, key: str, label: str):
    """A varied key's value in a row; a BIRIS setting of a run without BIRIS is "n/a"."""
    if key.startswith("biris_") and key != "biris_alpha" and config.biris_alpha == 0:
        return "n/a"
    return getattr(config, key, label)


def _order(varied):
    def order(x):  # n/a (a run without BIRIS) first, numbers in numeric order, then text
        vals = [_value(x[0].config, k, x[1]) for k in varied]
        return tuple(
            (-1, 0, "")
            if v == "n/a"
            else (0, v, "")
            if isinstance(v, int | float)
            else (1, 0, str(v))
            for v in vals
        )

    return order


def _row(r: RunResult, label: str, varied, vs_base, base_seeds: int) -> AblationRow:
    key = {k: _value(r.config, k, label) for k in varied}
    # the last evaluation, of the seeds that reached it (a diverged one did not)
    final = np.asarray(r.curves["return_mean"])[:, -1]
    ended = ~np.isnan(final)
    final = final[ended]
    text = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in key.items())
    return AblationRow(
        text,
        key,
        r.config.name,
        r.config.env,
        r.config.steps,
        len(r.seeds),
        r.table2_figure(),
        r.best_per_seed(),
        smoothness(r),
        (float(final.mean()), float(final.std())) if len(final) else None,
        len(final),
        float(np.asarray(r.curves["reuse_error"])[ended, -1].mean()) if len(final) else None,
        n_diverged(r),
        n_diverged(r, counted=False),
        vs_base,
        base_seeds,
    )


def _shown(data: AblationData) -> list[dict]:
    """The table: a row per run, its varied keys first."""
    rows = []
    compared = any(r.vs_base for r in data.rows)
    for r in data.rows:
        row = {
            **r.key,
            "method": r.method,
            "env": r.env,
            "steps x seeds": f"{r.steps} x {r.seeds}"
            + diverged_note(r.diverged, r.diverged_early, r.seeds),
            "best return": _pm(r.figure, r.seeds),
            "best per seed": _pm(r.best_per_seed, r.seeds),
            "final return": _pm(r.final, r.final_seeds) if r.final else "n/a",
            "final reuse error": "n/a" if r.final is None else r.final_reuse_error,
        }
        if compared:
            p = r.vs_base
            row["P(> BIRIS off) [95% CI] (seeds)"] = (
                f"{p.p:.2f} [{p.low:.2f}, {p.high:.2f}] ({r.seeds} vs {r.base_seeds})" if p else ""
            )
        rows.append(row)
    return rows


class AblationLayout(Layout):
    """One row per value of the swept parameter (``layout = "ablation"``)."""

    name = "ablation"

    def compute(self, store, jobs, sweep: SweepInfo) -> AblationData:
        """Every run's figures, each against the same run with BIRIS off.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep (its spec says which keys it varies).

        Returns:
          The section's data (no rows before a job is done).
        """
        results = mujoco_results(store, jobs)
        varied = varied_keys(sweep.spec)
        if not results:
            return AblationData(sweep, tuple(varied))
        results.sort(key=_order(varied))
        # rliable's P(row > the same run with BIRIS off), over each seed's best return
        base = [_base_index(r, results) for r, _ in results]
        best = [r.best()[:, None] for r, _ in results]
        pairs = {i: (best[i], best[b]) for i, b in enumerate(base) if b is not None}
        vs = {p.label: p for p in rliable_pairs(pairs, sweep.reps, 2)} if pairs else {}
        rows = [
            _row(r, label, varied, vs.get(i), len(results[base[i]][0].seeds) if i in vs else 0)
            for i, (r, label) in enumerate(results)
        ]
        return AblationData(sweep, tuple(varied), tuple(rows), tuple(r for r, _ in results))

    def render(self, data: AblationData, figs: Path) -> list[Block]:
        """The table and the curves.

        Args:
          data: the section's data.
          figs: the folder for the curves.

        Returns:
          The blocks.
        """
        if not data.rows:
            return [Para("No finished jobs yet.")]
        path = figs / f"{file_slug(data.sweep.name)}_return_mean.png"
        plot_curves(list(data.runs), path, labels=[r.label for r in data.rows])
        blocks: list[Block] = [
            Para(
                "Best return as in Table 2's sections: the maximum over the evaluations "
                "after the random warm-up of the across-seed mean test return (best per "
                "seed: each seed's own maximum); final return: the last evaluation."
            ),
            Table(_shown(data), digits=2),
            Figure(path, f"Test return (mean ± std over seeds) by {', '.join(data.varied)}."),
        ]
        if any(r.diverged for r in data.runs):
            rule = DIVERGED_RULE + " Its final return is of the seeds that ran to the end."
            blocks.insert(0, Para(rule))
        return blocks


register_layout(AblationLayout())
