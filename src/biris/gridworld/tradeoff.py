"""What BIRIS buys: reuse bias against true improvement, and bias over gradient steps.

A large alpha removes the reuse bias trivially by keeping the policy at pi_hat, so the
bias alone says little. The trade-off puts, per task and estimator, three curves in
the (true improvement, relative reuse bias) plane: BIRIS over alpha, and the simpler
remedies without BIRIS, fewer gradient steps and a smaller learning rate. A BIRIS point
*beats* the simple remedies when, at the same true improvement (linear interpolation
along the remedies' curve), its relative reuse bias is smaller in absolute value, by a
paired bootstrap over the seeds that every recipe shares (``paired_verdicts``).
"""

from __future__ import annotations

import math

import numpy as np

from biris._plotting import new_figure, save_png
from biris.gridworld.table1 import TASK_LABELS, summarise


def _family(name: str) -> str:
    if "BIRIS" in name:
        return "BIRIS (alpha)"
    return "fewer steps" if "steps=" in name else "smaller lr"


def _interp_columns(x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Per column b, the curve through the points (xs[:, b], ys[:, b]) (any order) read
    at x[b] by linear interpolation; NaN outside the points' range or where a point's y
    is not finite."""
    order = np.argsort(xs, axis=0, kind="stable")
    xs, ys = np.take_along_axis(xs, order, 0), np.take_along_axis(ys, order, 0)
    if len(xs) == 1:
        return np.where(x == xs[0], ys[0], np.nan)
    cols = np.arange(xs.shape[1])
    k = np.clip(np.sum(xs <= x[None], axis=0) - 1, 0, len(xs) - 2)
    x0, x1, y0, y1 = xs[k, cols], xs[k + 1, cols], ys[k, cols], ys[k + 1, cols]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(x1 > x0, (x - x0) / (x1 - x0), 0.0)
    inside = (xs[0] <= x) & (x <= xs[-1]) & np.isfinite(ys).all(axis=0)
    return np.where(inside, y0 + t * (y1 - y0), np.nan)


VERDICTS = ("BIRIS lower", "remedies lower", "no clear difference", "outside the remedies' range")
"""The four verdicts of ``paired_verdicts``."""


def _is_remedy(method) -> bool:
    return "BIRIS" not in method.name or method.alpha == 0.0


def paired_verdicts(
    cells, *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> list[dict]:
    """For each BIRIS point (alpha > 0): its |relative bias| against the remedies' at the same
    true improvement, with a paired bootstrap over the seeds.

    Every recipe of a task shares each seed's network and buffer, so one resample of the
    seeds serves them all: per resample, every recipe's relative bias (a ratio of means)
    and true improvement are recomputed, the remedies' curve is interpolated at the BIRIS
    point's improvement, and ``d = |bias(BIRIS)| - |bias(remedies)|``. The verdict is
    "BIRIS lower" (or "remedies lower") when d < 0 (> 0) in at least a share
    ``(1 + confidence) / 2`` of the resamples (a resample where the point falls outside
    the remedies' range counts for neither side), else "no clear difference"; a point
    outside the remedies' range on the full sample is "outside the remedies' range".

    Args:
      cells: the ``CellResult`` of each task, with ``sweep_methods`` recipes.
      reps: bootstrap resamples.
      confidence: the level, in (0, 1).
      seed: seed of the bootstrap.

    Returns:
      One dict per BIRIS point: task, estimator, alpha, its figures and the verdict.
    """
    rng = np.random.default_rng(seed)
    need = (1 + confidence) / 2
    q = 100 * (1 - confidence) / 2
    out = []
    for cell in cells:
        n = len(cell.seeds)
        idx = np.concatenate([np.arange(n)[None], rng.integers(0, n, (reps, n))])
        mean_j = cell.j[:, idx].mean(axis=-1)  # (methods, 1 + reps); column 0: the sample
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            rel = (cell.j_hat[:, idx].mean(axis=-1) - mean_j) / mean_j
        rel = np.where(np.isfinite(rel), rel, np.nan)
        impr = mean_j - cell.j_behavior[idx].mean(axis=-1)[None]
        for est in dict.fromkeys(mt.estimator for mt in cell.methods):
            mine = [i for i, mt in enumerate(cell.methods) if mt.estimator == est]
            remedies = [i for i in mine if _is_remedy(cell.methods[i])]
            for i in mine:
                if i in remedies:
                    continue
                ref = _interp_columns(impr[i], impr[remedies], rel[remedies])
                d = np.abs(rel[i]) - np.abs(ref)
                boot = d[1:]
                if np.isnan(d[0]):
                    verdict, lo, hi = VERDICTS[3], math.nan, math.nan
                else:
                    lo, hi = (
                        np.nanpercentile(boot, [q, 100 - q])
                        if np.isfinite(boot).any()
                        else (math.nan, math.nan)
                    )
                    if np.mean(boot < 0) >= need:
                        verdict = VERDICTS[0]
                    elif np.mean(boot > 0) >= need:
                        verdict = VERDICTS[1]
                    else:
                        verdict = VERDICTS[2]
                out.append(
                    {
                        "task": TASK_LABELS.get(cell.task, cell.task),
                        "estimator": est,
                        "alpha": cell.methods[i].alpha,
                        "improvement": float(impr[i, 0]),
                        "rel. bias (BIRIS)": float(rel[i, 0]),
                        "rel. bias (remedies, same improvement)": float(ref[0]),
                        "|BIRIS| - |remedies|": float(d[0]),
                        "ci_low": float(lo),
                        "ci_high": float(hi),
                        "verdict": verdict,
                    }
                )
    return out


def tradeoff_rows(cells) -> list[dict]:
    """``summarise`` rows of the cells, each labelled with its family.

    The families are base, BIRIS (alpha), fewer steps and smaller lr; point figures only
    (their CIs are NaN; the verdicts' CIs come from ``paired_verdicts``).

    Args:
      cells: the ``CellResult`` of each task.

    Returns:
      The rows, with a ``family`` field.
    """
    rows = [r for c in cells for r in summarise(c, confidence=None)]
    for r in rows:
        base = "BIRIS" in r["method"] and r["alpha"] == 0.0  # the base recipe
        r["family"] = "base" if base else _family(r["method"])
    return rows


def tradeoff_plot(rows, path) -> None:
    """Relative reuse bias against true improvement, one panel per task and estimator.

    Args:
      rows: ``tradeoff_rows``.
      path: the PNG file to write.
    """
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = new_figure(2, len(tasks), figsize=(3.3 * len(tasks), 6.0))
    styles = {"BIRIS (alpha)": "o-", "fewer steps": "s--", "smaller lr": "^:"}
    for j, task in enumerate(tasks):
        for i, est in enumerate(("is", "wis")):
            ax = axes[i][j]
            mine = [r for r in rows if r["task"] == task and r["estimator"] == est]
            base = [r for r in mine if r["alpha"] == 0.0 and "BIRIS" in r["method"]]
            for fam, style in styles.items():
                pts = [r for r in mine if _family(r["method"]) == fam and r["alpha"] != 0.0]
                if fam != "BIRIS (alpha)":
                    pts = [r for r in mine if _family(r["method"]) == fam]
                pts = sorted(pts + base, key=lambda r: r["improvement"])
                ax.plot(
                    [r["improvement"] for r in pts],
                    [r["rel_bias"] for r in pts],
                    style,
                    label=fam,
                    markersize=4,
                )
            ax.set_title(f"{task}, PG+{est.upper()}", fontsize=9)
            ax.set_xlabel("true improvement", fontsize=8)
            ax.set_ylabel("relative reuse bias", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)


def grad_steps_table(rows: list[dict]) -> list[dict]:
    """The grad-steps rows as table rows (task, method, steps, bias, improvement, eps2).

    Args:
      rows: the grad-steps rows.

    Returns:
      The table rows.
    """
    return [
        {
            "task": r["task"],
            "method": r["method"],
            "steps": r["steps"],
            "rel. bias": r["rel_bias"],
            "improvement": r["improvement"],
            "mean eps2": r["mean_eps2"],
        }
        for r in rows
    ]


def grad_steps_plot(rows: list[dict], path) -> None:
    """Relative bias (top) and true improvement (bottom) against steps, a panel per task.

    Args:
      rows: the grad-steps rows.
      path: the PNG file to write.
    """
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, axes = new_figure(2, len(tasks), figsize=(3.6 * len(tasks), 6.0))
    for j, task in enumerate(tasks):
        for name in methods:
            pts = [r for r in rows if r["task"] == task and r["method"] == name]
            xs = [r["steps"] for r in pts]
            axes[0][j].plot(xs, [r["rel_bias"] for r in pts], "o-", label=name, markersize=3)
            axes[1][j].plot(xs, [r["improvement"] for r in pts], "o-", label=name, markersize=3)
        axes[0][j].set_title(task, fontsize=9)
        axes[0][j].set_ylabel("relative reuse bias", fontsize=8)
        axes[1][j].set_ylabel("true improvement", fontsize=8)
        for ax in axes[:, j]:
            ax.set_xscale("log")
            ax.set_xlabel("gradient steps", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)
