"""What the MuJoCo layouts of a report share: the stored curves read as ``RunResult``
(plain data, no JAX), the diverged runs, the curve spread and a budget's size."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from biris.agents.kind import MujocoKind
from biris.agents.result import EVAL_FIELDS, RunResult, diverged_records
from biris.experiments.store import Store
from biris.report.common import group_jobs, value_of


def mujoco_results(store: Store, jobs: list[dict]) -> list[tuple[RunResult, str]]:
    """The runs of a sweep's MuJoCo jobs, seeds of equal parameters merged.

    A seed that diverged (a NaN loss) has no evaluations after it: NaN there, and its
    entry of the job's ``info`` in the result's ``diverged``; one that diverged before its
    first evaluation is not among the result's seeds (``counted`` False in its entry), and
    a group of only such seeds has no result.

    Args:
      store: the results store.
      jobs: the sweep's jobs (only those done are read).

    Returns:
      (RunResult, label) per parameter group.
    """
    kind = MujocoKind()
    out = []
    for group in group_jobs(jobs).values():
        params = group[0]["params"]
        per_seed: dict[int, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
        wall, diverged = 0.0, []
        for j in group:
            wall += j["wall_s"] or 0.0
            rows = store.curves(j["job_id"])
            reached = {r["seed"] for r in rows}
            diverged += [
                d | {"counted": bool(reached & set(d["seeds"]))}
                for d in diverged_records(j["info"], j["seeds"])
            ]
            for r in rows:
                per_seed[r["seed"]][r["name"]][r["step"]] = value_of(r["value"])
        seeds = sorted(per_seed)
        if not seeds:  # every run diverged before its first evaluation: nothing to show
            continue
        steps = sorted(set.union(*(set(per_seed[s]["return_mean"]) for s in seeds)))
        curves = {
            name: np.array([[per_seed[s][name].get(t, math.nan) for t in steps] for s in seeds])
            for name in EVAL_FIELDS
        }
        cfg = kind.config(params, seeds)
        out.append(
            (
                RunResult(cfg, seeds, steps, curves, wall_s=wall, diverged=diverged),
                group[0]["label"],
            )
        )
    return out


def smoothness(r: RunResult) -> float:
    """The curve spread of C11: the across-seed std of the test return, averaged over the
    evaluations after the warm-up that every seed reached.

    Args:
      r: the run.

    Returns:
      The spread (lower = smoother across seeds).
    """
    return float(r.complete()[1].std(axis=0).mean())


DIVERGED_RULE = (
    "A run marked diverged stopped on a NaN or infinite loss; it counts with the "
    "evaluations before that: its seed's best is over the evaluations it reached, the "
    "across-seed figures over the evaluations every seed reached (the runs are listed "
    "below the section)."
)
"""How a section counts the runs that diverged, said where one did."""


def n_diverged(r: RunResult, counted: bool = True) -> int:
    """The seeds of a run that diverged.

    Args:
      r: the run.
      counted: those with evaluations before it, which are among ``r.seeds``; else those
        that diverged before their first one, which are not.

    Returns:
      How many.
    """
    return sum(len(d["seeds"]) for d in r.diverged if d.get("counted", True) == counted)


def diverged_note(diverged: int, early: int, seeds: int) -> str:
    """The note of a cell with diverged runs.

    Args:
      diverged: its seeds that diverged after an evaluation (counted).
      early: those that diverged before their first evaluation (not counted).
      seeds: its seeds counted.

    Returns:
      " (k of n diverged; m more diverged before ...)", or "" for none.
    """
    k, m = diverged, early
    parts = [f"{k} of {seeds} diverged"] if k else []
    if m:
        parts.append(
            f"{m} more diverged before {'its' if m == 1 else 'their'} first evaluation, not counted"
        )
    return f" ({'; '.join(parts)})" if parts else ""


def budget_size(steps, seeds, tasks) -> tuple[int, int, int]:
    """How large a budget is, for ordering (larger first).

    Args:
      steps: the steps of each run.
      seeds: the seeds of each run (or cell).
      tasks: the tasks.

    Returns:
      (most steps of a run, fewest seeds, how many tasks); zeros for no runs.
    """
    steps, seeds = list(steps), list(seeds)
    if not steps:
        return (0, 0, 0)
    return (max(steps), min(seeds), len(set(tasks)))
