"""The ``table2`` layout: Table 2 (max over the evaluations after the warm-up of the
across-seed mean return, std at that evaluation; the paper's 1M-step figure beside it),
learning curves with std bands (Fig. 2), the reuse error curves, SAC and TD3 against
Tianshou's published learning curve at the same number of gradient updates, the IQM of
scores normalised by the paper's SAC figure and the probability of improvement of X+BIRIS
(and X+PER) over X."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from biris._format import count
from biris._format import format_mean_std as _pm
from biris.agents.plots import plot_curves
from biris.agents.result import RunResult
from biris.experiments.sweep import file_slug
from biris.published import PAPER_TABLE2, PAPER_TABLE2_TASKS, TIANSHOU_CURVES
from biris.report.aggregates import (
    Improvement,
    IqmEstimate,
    rliable_iqm,
    rliable_pairs,
    stack_runs,
)
from biris.report.document import Block, Figure, Heading, Para, Table
from biris.report.layout import OTHER_PLACE, Layout, SectionData, SweepInfo, register_layout
from biris.report.mujoco import (
    DIVERGED_RULE,
    budget_size,
    diverged_note,
    mujoco_results,
    n_diverged,
    smoothness,
)

_ORDER = ("sac", "sac+per", "sac+biris", "td3", "td3+per", "td3+biris")
_CURVES = (
    ("return_mean", "Test return (mean ± std over seeds), Figure 2."),
    (
        "reuse_error",
        "Actor-critic reuse error (Sec. 4.3): mean "
        "Q(s, pi(s)) over buffer states - discounted MC test return.",
    ),
)


class Published(NamedTuple):
    """Ours against Tianshou's published curve at the largest update count both have.

    Attributes:
      updates: the gradient updates done.
      steps: our environment steps at that many updates (the warm-up's added).
      ours: our across-seed (mean, std) of the test return there.
      tianshou: Tianshou's published (mean, std) there.
    """

    updates: int
    steps: int
    ours: tuple[float, float]
    tianshou: tuple[float, float]


class Table2Cell(NamedTuple):
    """One method on one task.

    Attributes:
      method: the method, as configured ("sac+biris").
      env: the task.
      figure: Table 2's (mean, std) (``RunResult.table2_figure``).
      best_per_seed: (mean, std) over seeds of each seed's best evaluation.
      smoothness: the curve spread of C11 (``biris.report.mujoco.smoothness``).
      steps: the steps of a run.
      seeds: the seeds counted.
      paper: the paper's (mean, std) at 1M steps, None where it has none.
      diverged: the seeds that diverged after an evaluation (counted).
      diverged_early: those that diverged before their first one (not counted).
      published: ours against Tianshou's curve, None where there is none.
    """

    method: str
    env: str
    figure: tuple[float, float]
    best_per_seed: tuple[float, float]
    smoothness: float
    steps: int
    seeds: int
    paper: tuple[float, float] | None
    diverged: int
    diverged_early: int
    published: Published | None


@dataclass(frozen=True)
class Table2Data(SectionData):
    """A Table 2 sweep's section.

    Attributes:
      cells: one per (method, task) that ran, method by method.
      methods: the methods, in the paper's order.
      envs: the tasks, by name.
      runs: the runs, task by task, for the curves.
      budget: every (steps, seeds) of a run.
      any_diverged: whether a run diverged.
      normalised: the tasks whose scores rliable read (a paper SAC figure, every method).
      iqm: rliable's IQM and mean per method (upper case), over ``normalised``.
      pairs: rliable's P(X > Y) per pair "X+BIRIS vs X" (and "X+PER vs X") that ran.
    """

    cells: tuple[Table2Cell, ...] = ()
    methods: tuple[str, ...] = ()
    envs: tuple[str, ...] = ()
    runs: tuple[RunResult, ...] = ()
    budget: tuple[tuple[int, int], ...] = ()
    any_diverged: bool = False
    normalised: tuple[str, ...] = ()
    iqm: dict[str, IqmEstimate] = dataclasses.field(default_factory=dict)
    pairs: tuple[Improvement, ...] = ()

    def cell(self, method: str, env: str) -> Table2Cell | None:
        """One method's cell on one task.

        Args:
          method: the method ("sac+biris").
          env: the task.

        Returns:
          The cell, None where it did not run.
        """
        return next((c for c in self.cells if c.method == method and c.env == env), None)

    def pair(self, label: str) -> Improvement | None:
        """rliable's P(X > Y) of one pair.

        Args:
          label: "X vs Y" ("SAC+BIRIS vs SAC").

        Returns:
          It, None where rliable did not compare the pair.
        """
        return next((p for p in self.pairs if p.label == label), None)

    def on_paper_tasks(self) -> Table2Data:
        """The section cut to the cells on Table 2's tasks: what the paper's claims judge.

        Returns:
          The same section with only those cells.
        """
        keep = tuple(c for c in self.cells if c.env in PAPER_TABLE2_TASKS)
        return dataclasses.replace(self, cells=keep)

    def size(self) -> tuple[int, int, int]:
        """How large the budget is: most steps, fewest seeds of a cell, tasks.

        Returns:
          The size (zeros for no cells).
        """
        cells = self.cells
        return budget_size(
            (c.steps for c in cells), (c.seeds for c in cells), (c.env for c in cells)
        )

    def summary(self) -> dict:
        """Every cell's figures and rliable's aggregates.

        Returns:
          ``table2`` ("method|task": figures) and ``aggregates``; none without cells.
        """
        if not self.cells:
            return {}
        cells = {}
        for c in self.cells:
            cells[f"{c.method}|{c.env}"] = {
                "table2": c.figure,
                "best_per_seed": c.best_per_seed,
                "smoothness": c.smoothness,
                "steps": c.steps,
                "seeds": c.seeds,
                "paper": c.paper,
                "diverged": c.diverged,
                "diverged_early": c.diverged_early,
            }
            if c.published:
                p = c.published
                cells[f"{c.method}|{c.env}"]["published"] = {
                    "updates": p.updates,
                    "ours": p.ours,
                    "tianshou": p.tianshou,
                }
        agg = {p.label: {"p": p.p, "ci": [p.low, p.high]} for p in self.pairs}
        for k, v in self.iqm.items():
            agg[f"IQM {k}"] = {
                "iqm": float(v.iqm.value),
                "ci": [float(v.iqm.low), float(v.iqm.high)],
            }
        return {"table2": cells, "aggregates": agg}

    def place(self) -> tuple:
        """After the MiniGrid sections, by budget, largest first; one on tasks of one's
        own after the paper's sections.

        Returns:
          The sort key.
        """
        paper = self.on_paper_tasks()
        return (3, tuple(-x for x in paper.size())) if paper.cells else OTHER_PLACE


def published(r: RunResult) -> Published | None:
    """A run against Tianshou's published curve at the largest update count both have.

    Args:
      r: the run.

    Returns:
      The comparison, None where Tianshou published no curve of it or none at our counts.
    """
    curve = TIANSHOU_CURVES.get((r.config.name, r.config.env))
    if curve is None:
        return None
    warmup = r.config.warmup
    steps, complete = r.complete()
    done = [t - warmup for t in steps if t - warmup in curve]
    if not done:
        return None
    u = max(done)
    ret = complete[:, steps.index(u + warmup)]
    return Published(u, u + warmup, (float(ret.mean()), float(ret.std())), curve[u])


def _cell(r: RunResult) -> Table2Cell:
    name, env = r.config.name, r.config.env
    return Table2Cell(
        name,
        env,
        r.table2_figure(),
        r.best_per_seed(),
        smoothness(r),
        r.config.steps,
        len(r.seeds),
        PAPER_TABLE2.get((name, env)),
        n_diverged(r),
        n_diverged(r, counted=False),
        published(r),
    )


def _rliable(by: dict, names, envs, reps: int) -> dict:
    """rliable's IQM per method and P(X > Y) per pair, each seed's best return divided by
    the paper's SAC figure of the task, on the tasks that have one and every method."""
    norm = {e: PAPER_TABLE2.get(("sac", e), (None,))[0] for e in envs}
    envs_n = [e for e in envs if norm[e] and all((n, e) in by for n in names)]
    if not envs_n:
        return {}
    scores = {n.upper(): stack_runs([by[(n, e)].best() / norm[e] for e in envs_n]) for n in names}
    pairs = {}
    for algo in ("sac", "td3"):
        for variant in ("biris", "per"):
            x, y = f"{algo}+{variant}".upper(), algo.upper()
            if x in scores and y in scores:
                pairs[f"{x} vs {y}"] = (scores[x], scores[y])
    return {
        "normalised": tuple(envs_n),
        "iqm": rliable_iqm(scores, reps, 0),
        "pairs": tuple(rliable_pairs(pairs, reps, 1)) if pairs else (),
    }


def _tables(data: Table2Data) -> tuple[list[dict], set, list[dict], list[dict]]:
    """Table 2 (with its bold cells), the best per seed and the curve spread, a row per
    method and a column per task."""
    best = {e: max(c.figure[0] for c in data.cells if c.env == e) for e in data.envs}
    table, bold, best_rows, smooth_rows = [], set(), [], []
    for n in data.methods:
        row, brow, srow = {"method": n.upper()}, {"method": n.upper()}, {"method": n.upper()}
        for e in data.envs:
            c = data.cell(n, e)
            if c is None:
                row[e] = brow[e] = srow[e] = ""
                continue
            note = diverged_note(c.diverged, c.diverged_early, c.seeds)
            paper = f" ({_pm(c.paper)})" if c.paper else ""
            row[e] = _pm(c.figure, c.seeds) + paper + note
            brow[e] = _pm(c.best_per_seed, c.seeds) + note
            srow[e] = c.smoothness if c.seeds > 1 else "n/a (1 seed)"
            if c.figure[0] == best[e]:
                bold.add((len(table), e))
        table.append(row)
        best_rows.append(brow)
        smooth_rows.append(srow)
    return table, bold, best_rows, smooth_rows


def _published_blocks(data: Table2Data) -> list[Block]:
    cells = sorted((c for c in data.cells if c.published), key=lambda c: (c.env, c.method))
    if not cells:
        return []
    rows = []
    for c in cells:
        p = c.published
        ratio = f"{p.ours[0] / p.tianshou[0]:.2f}" if p.tianshou[0] > 0 else ""
        rows.append(
            {
                "method": c.method.upper(),
                "task": c.env,
                "updates": p.updates,
                "steps (ours)": p.steps,
                "ours": _pm(p.ours, c.seeds),
                "Tianshou": _pm(p.tianshou),
                "ours / Tianshou": ratio,
            }
        )
    return [
        Para(
            "Against a published learning curve at the same number of gradient updates "
            "(Tianshou's MuJoCo benchmark, v3 tasks, 10 seeds; its x axis counts steps "
            "after the random warm-up): ours is the across-seed mean ± std of the test "
            "return at the evaluation where that many updates were done."
        ),
        Table(rows),
    ]


def _rliable_blocks(data: Table2Data) -> list[Block]:
    def ci(v) -> str:
        return f"{v.value:.3f} [{v.low:.3f}, {v.high:.3f}]"

    iqm_rows = [
        {"method": k, "IQM [95% CI]": ci(v.iqm), "mean [95% CI]": ci(v.mean)}
        for k, v in data.iqm.items()
    ]
    p_rows = [
        {"comparison": p.label, "P(X > Y) [95% CI]": f"{p.p:.3f} [{p.low:.3f}, {p.high:.3f}]"}
        for p in data.pairs
    ]
    return [
        Heading("rliable aggregates", 3),
        Para(
            f"Scores: each seed's best test return divided by the paper's SAC figure of "
            f"the task ({', '.join(data.normalised)}); stratified-bootstrap 95% CIs "
            f"({data.sweep.reps} resamples). Probability of improvement 0.5 = no difference."
        ),
        Table(iqm_rows),
        Table(p_rows) if p_rows else Para("(no X+BIRIS / X pair)"),
    ]


class Table2Layout(Layout):
    """Table 2 of the paper and its curves (``layout = "table2"``)."""

    name = "table2"

    def compute(self, store, jobs, sweep: SweepInfo) -> Table2Data:
        """Every (method, task) cell's figures and rliable's aggregates.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no cells before a job is done).
        """
        results = [r for r, _ in mujoco_results(store, jobs)]
        if not results:
            return Table2Data(sweep)
        names = sorted(
            {r.config.name for r in results},
            key=lambda n: (_ORDER.index(n) if n in _ORDER else 99, n),
        )
        envs = list(dict.fromkeys(sorted(r.config.env for r in results)))
        by = {(r.config.name, r.config.env): r for r in results}
        cells = [_cell(by[(n, e)]) for n in names for e in envs if (n, e) in by]
        return Table2Data(
            sweep,
            cells=tuple(cells),
            methods=tuple(names),
            envs=tuple(envs),
            runs=tuple(by[(n, e)] for e in envs for n in names if (n, e) in by),
            budget=tuple(sorted({(r.config.steps, len(r.seeds)) for r in results})),
            any_diverged=any(r.diverged for r in results),
            **_rliable(by, names, envs, sweep.reps),
        )

    def render(self, data: Table2Data, figs: Path) -> list[Block]:
        """The tables, the published comparison, the curves and rliable's aggregates.

        Args:
          data: the section's data.
          figs: the folder for the curves.

        Returns:
          The blocks.
        """
        if not data.cells:
            return [Para("No finished jobs yet.")]
        table, bold, best_rows, smooth_rows = _tables(data)
        budget_text = "; ".join(f"{s} steps x {count(k, 'seed')}" for s, k in data.budget)
        blocks: list[Block] = [
            Para(
                f"Budget: {budget_text} per cell (the paper: 1M steps, 10 seeds). Best return "
                "as Tianshou computes it: the maximum over evaluations of the across-seed mean "
                "test return, with the across-seed std at that evaluation; every figure here "
                "counts the evaluations after the random warm-up only (those before it test "
                "the untrained actor, the same for every variant of a seed); in brackets the "
                "paper's 1M-step figure, which a smaller budget is not expected to reach. Best "
                "of each column in bold."
            ),
            Table(table, bold),
            Para("Alternative figure: mean ± std over seeds of each seed's best evaluation."),
            Table(best_rows),
            Para(
                "Curve spread (C11): across-seed std of the test return, averaged over the "
                "evaluations after the warm-up (lower = smoother across seeds)."
            ),
            Table(smooth_rows, digits=1),
        ]
        if data.any_diverged:
            blocks.insert(2, Para(DIVERGED_RULE))
        blocks += _published_blocks(data)
        for metric, caption in _CURVES:
            path = figs / f"{file_slug(data.sweep.name)}_{metric}.png"
            plot_curves(list(data.runs), path, metric=metric)
            blocks.append(Figure(path, caption))
        return blocks + (_rliable_blocks(data) if data.normalised else [])


register_layout(Table2Layout())
