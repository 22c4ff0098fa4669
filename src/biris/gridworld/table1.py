"""Table 1, Figure 1(b) and the appendix box plots, from cell results (no JAX).

Per cell (task, m) and method: the relative reuse bias as the paper computes it
(``(mean J_hat - mean J) / mean J`` over the runs, with a paired bootstrap CI), the mean
of per-run ratios, the true improvement ``J(trained) - J(pi_hat)`` and Theorem 4's
coverage (the fraction of runs with ``|J_hat_IS - J| <= bound`` at ``delta``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from biris._format import format_value
from biris._plotting import new_figure, save_png
from biris.gridworld.cell import CellResult
from biris.ope.reuse import relative_reuse_bias, reuse_bias
from biris.published import PAPER_TABLE1

TASK_LABELS = {
    "MiniGrid-Empty-5x5-v0": "5x5",
    "MiniGrid-Empty-Random-5x5-v0": "5x5-random",
    "MiniGrid-Empty-6x6-v0": "6x6",
    "MiniGrid-Empty-Random-6x6-v0": "6x6-random",
    "MiniGrid-Empty-8x8-v0": "8x8",
    "MiniGrid-Empty-16x16-v0": "16x16",
}
"""The column label of each Table 1 task (``"5x5"``, ``"5x5-random"``, ...)."""
CSV_FIELDS = (
    "task",
    "m",
    "method",
    "estimator",
    "alpha",
    "lr",
    "steps",
    "seeds",
    "rel_bias",
    "rel_bias_lo",
    "rel_bias_hi",
    "rel_bias_mean_of_ratios",
    "paper_rel_bias",
    "reuse_bias",
    "reuse_bias_lo",
    "reuse_bias_hi",
    "mean_j",
    "mean_j_hat",
    "mean_j_behavior",
    "improvement",
    "improvement_lo",
    "improvement_hi",
    "mean_eps1",
    "mean_eps2",
    "bound_coverage",
    "delta",
)
"""The fields of a ``summarise`` row, the columns of table1.csv."""


def _mean_ci(x: np.ndarray, confidence: float, seed: int) -> tuple[float, float, float]:
    """Mean and its percentile-bootstrap CI (the paired reuse_bias against zeros)."""
    est = reuse_bias(x, np.zeros_like(x), confidence=confidence, seed=seed)
    return est.value, est.ci_low, est.ci_high


def summarise(cell: CellResult, confidence: float | None = 0.95, seed: int = 0) -> list[dict]:
    """One row per method of a cell: Table 1's figure with its CI, and Theorem 4's terms.

    Args:
      cell: the cell's result.
      confidence: the level of the bootstrap CIs, or None for none (NaN).
      seed: seed of the bootstrap.

    Returns:
      One dict of ``CSV_FIELDS`` per method.
    """
    rows = []
    label = TASK_LABELS.get(cell.task, cell.task)
    for i, mt in enumerate(cell.methods):
        j_hat, j = cell.j_hat[i], cell.j[i]
        conf = confidence if len(j) >= 2 else None
        finite = bool(np.isfinite(j_hat).all())
        if finite and j.mean() > 0:
            rel = relative_reuse_bias(j_hat, j, confidence=conf, seed=seed)
            mor = relative_reuse_bias(j_hat, j, form="mean_of_ratios", confidence=None).value
            bias = reuse_bias(j_hat, j, confidence=conf, seed=seed)
            rel_v, rel_lo, rel_hi = rel.value, rel.ci_low, rel.ci_high
            b_v, b_lo, b_hi = bias.value, bias.ci_low, bias.ci_high
        else:  # an estimate overflowed: report it as such rather than drop the run
            rel_v = rel_lo = rel_hi = mor = b_v = b_lo = b_hi = math.inf
        impr = cell.improvement[i]
        if conf is None:
            im_v, im_lo, im_hi = float(impr.mean()), math.nan, math.nan
        else:
            im_v, im_lo, im_hi = _mean_ci(impr, confidence, seed)
        rows.append(
            dict(
                task=label,
                m=cell.m,
                method=mt.name,
                estimator=mt.estimator,
                alpha=mt.alpha,
                lr=mt.lr,
                steps=mt.steps,
                seeds=len(cell.seeds),
                rel_bias=rel_v,
                rel_bias_lo=rel_lo,
                rel_bias_hi=rel_hi,
                rel_bias_mean_of_ratios=mor,
                paper_rel_bias=PAPER_TABLE1.get((cell.task, cell.m, mt.name), math.nan),
                reuse_bias=b_v,
                reuse_bias_lo=b_lo,
                reuse_bias_hi=b_hi,
                mean_j=float(j.mean()),
                mean_j_hat=float(j_hat.mean()),
                mean_j_behavior=float(cell.j_behavior.mean()),
                improvement=im_v,
                improvement_lo=im_lo,
                improvement_hi=im_hi,
                mean_eps1=float(cell.eps1[i].mean()),
                mean_eps2=float(cell.eps2[i].mean()),
                bound_coverage=float(cell.bound_held[i].mean()),
                delta=cell.delta,
            )
        )
    return rows


def seed_set_rows(cell: CellResult, sets: Sequence[Sequence[int]]) -> list[dict]:
    """How the relative reuse bias of each method moves between disjoint seed sets of a cell.

    One row per method with the figure on each set (``"seeds a-b"``), on all of them, the
    spread (largest minus smallest set) and whether the paper's figure lies within the
    sets' range; one more row, ``"J(pi_hat)"``, holds the behaviour policy's mean exact
    return per set (the figure's denominator moves with it).

    Args:
      cell: the cell's result.
      sets: disjoint lists of the cell's seeds.

    Returns:
      The rows.
    """
    pos = {s: k for k, s in enumerate(cell.seeds)}
    idx = [np.array([pos[s] for s in seeds]) for seeds in sets]
    names = [f"seeds {min(seeds)}-{max(seeds)}" for seeds in sets]
    label = TASK_LABELS.get(cell.task, cell.task)
    rows = []
    for i, mt in enumerate(cell.methods):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            per = [
                float((cell.j_hat[i, k].mean() - cell.j[i, k].mean()) / cell.j[i, k].mean())
                for k in idx
            ]
            whole = float((cell.j_hat[i].mean() - cell.j[i].mean()) / cell.j[i].mean())
        paper = PAPER_TABLE1.get((cell.task, cell.m, mt.name), math.nan)
        within = None if math.isnan(paper) else bool(min(per) <= paper <= max(per))
        rows.append(
            {
                "task": label,
                "m": cell.m,
                "method": mt.name,
                **dict(zip(names, per)),
                "all": whole,
                "spread": max(per) - min(per),
                "paper": paper,
                "paper within range": within,
            }
        )
    behaviour = [float(cell.j_behavior[k].mean()) for k in idx]
    rows.append(
        {
            "task": label,
            "m": cell.m,
            "method": "J(pi_hat)",
            **dict(zip(names, behaviour)),
            "all": float(cell.j_behavior.mean()),
            "spread": max(behaviour) - min(behaviour),
            "paper": math.nan,
            "paper within range": None,
        }
    )
    return rows


def _cell_text(row: dict) -> str:
    ours = format_value(row["rel_bias"], 2)
    paper = row["paper_rel_bias"]
    return ours if math.isnan(paper) else f"{ours} ({paper:.2f})"


def paper_layout(rows: Sequence[dict]) -> tuple[list[dict], set[tuple[int, str]]]:
    """Table 1 in the paper's layout.

    Args:
      rows: ``summarise`` rows of every cell.

    Returns:
      ``(table, best)``: one row per (m, method), one column per task holding
      "ours (paper)"; and the (row, column) cells with the lowest |bias| of their m.
    """
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    sizes = list(dict.fromkeys(r["m"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by_key = {(r["task"], r["m"], r["method"]): r for r in rows}
    out, bold = [], set()
    for m in sizes:
        best = {
            t: min(
                (by_key[(t, m, me)]["rel_bias"] for me in methods if (t, m, me) in by_key),
                key=abs,
            )
            for t in tasks
        }
        for me in methods:
            row = {"m": m, "method": me}
            for t in tasks:
                r = by_key.get((t, m, me))
                row[t] = "" if r is None else _cell_text(r)
                if r is not None and r["rel_bias"] == best[t]:
                    bold.add((len(out), t))
            out.append(row)
    return out, bold


def box_plots(cells: Sequence[CellResult], path: Path, methods: Sequence[str] | None = None):
    """J (blue) and J_hat (green) per method for every cell, like Fig. 1(b) and the appendix.

    Whiskers span min to max, the box the quartiles; orange dotted line: median;
    green plus: mean.

    Args:
      cells: the cells' results.
      path: the PNG file to write.
      methods: the methods shown (default: all).
    """
    from matplotlib.patches import Rectangle

    tasks = list(dict.fromkeys(c.task for c in cells))
    sizes = list(dict.fromkeys(c.m for c in cells))
    fig, axes = new_figure(len(sizes), len(tasks), figsize=(3.2 * len(tasks), 2.8 * len(sizes)))
    for c in cells:
        ax = axes[sizes.index(c.m)][tasks.index(c.task)]
        names = [mt.name for mt in c.methods if methods is None or mt.name in methods]
        data, colors = [], []
        for name in names:
            i = c.method_index(name)
            data += [c.j[i], np.where(np.isfinite(c.j_hat[i]), c.j_hat[i], np.nan)]
            colors += ["tab:blue", "tab:green"]
        bp = ax.boxplot(
            [d[np.isfinite(d)] for d in data],
            whis=(0, 100),
            patch_artist=True,
            showmeans=True,
            meanprops=dict(marker="+", markeredgecolor="green", markersize=7),
            medianprops=dict(color="orange", linestyle=":"),
            widths=0.7,
        )
        for patch, col in zip(bp["boxes"], colors):
            patch.set_facecolor(col)
            patch.set_alpha(0.55)
        ax.set_xticks([2 * k + 1.5 for k in range(len(names))])
        ax.set_xticklabels([n.replace("PG+", "") for n in names], fontsize=7)
        ax.set_title(f"{TASK_LABELS.get(c.task, c.task)}, m={c.m}", fontsize=9)
        ax.tick_params(axis="y", labelsize=7)
    fig.legend(
        handles=[
            Rectangle((0, 0), 1, 1, color="tab:blue", alpha=0.55),
            Rectangle((0, 0), 1, 1, color="tab:green", alpha=0.55),
        ],
        labels=["J (exact)", "J_hat (same buffer)"],
        loc="lower center",
        ncol=2,
        fontsize=8,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save_png(fig, path)
