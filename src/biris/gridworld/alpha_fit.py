"""The one BIRIS alpha that comes closest to the paper's BIRIS columns of Table 1 (no JAX).

A fit made after seeing the results, and declared as such: Table 1 itself keeps the
public script's alpha = 0.1. For every Table 1 cell (task, m) and estimator E in {IS,
WIS}, our relative reuse bias r(alpha) of PG+E+BIRIS (a ratio of means over the seeds)
is known at the swept alphas and read between them by linear interpolation in log alpha.
The fitted alpha minimises, over the swept range, the sum of squared log ratios

    L(alpha) = sum_k log(max(r_k(alpha), FLOOR) / p_k)^2

over the paper's figures p_k (all 36, or the 18 of one estimator), on a grid of
``GRID`` alphas evenly spaced in log alpha. ``FLOOR`` stands in for a figure at or below
0 (a bias that BIRIS turned negative has no log ratio): it is the resolution of the
paper's table, which prints two decimals. The CI of the fitted alpha is a percentile
bootstrap over the seeds: every cell's runs of one seed are resampled together (the
cells of a task share the seed's network, and its buffers are nested across m), every
figure is recomputed and the fit made again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from biris.errors import InputError
from biris.gridworld.cell import CellResult
from biris.gridworld.table1 import TASK_LABELS
from biris.published import PAPER_TABLE1

FLOOR = 0.01
"""The relative reuse bias that stands in for one at or below it in the log ratio: the
resolution of the paper's Table 1 (two decimals)."""
GRID = 241
"""Alphas of the fit's grid, evenly spaced in log alpha over the swept range."""
_PAPER_NAME = {"is": "PG+IS+BIRIS", "wis": "PG+WIS+BIRIS"}


def _alphas(cells: Sequence[CellResult]) -> np.ndarray:
    """The BIRIS alphas (> 0) every cell and estimator ran, sorted."""
    sets = {
        (c.task, c.m, est): sorted(mt.alpha for mt in c.methods if mt.estimator == est and mt.alpha)
        for c in cells
        for est in _PAPER_NAME
    }
    first = next(iter(sets.values()))
    if len(first) < 2 or any(v != first for v in sets.values()):
        raise InputError(
            "an alpha fit needs the same two or more BIRIS alphas (> 0) in every cell and "
            f"estimator, got {sets}"
        )
    return np.asarray(first, np.float64)


def _resampled(cells, alphas, reps: int, seed: int):
    """Per figure (cell, estimator) of the paper: r and the improvement at every alpha,
    on the seeds (column 0) and on ``reps`` joint resamples of them."""
    seeds = cells[0].seeds
    if any(c.seeds != seeds for c in cells):
        raise InputError("an alpha fit resamples the seeds of every cell together: give them all")
    n = len(seeds)
    rng = np.random.default_rng(seed)
    idx = np.concatenate([np.arange(n)[None], rng.integers(0, n, (reps, n))])
    keys, paper, rel, impr, base = [], [], [], [], []
    for c in cells:
        behaviour = c.j_behavior[idx].mean(axis=-1)
        for est, name in _PAPER_NAME.items():
            p = PAPER_TABLE1.get((c.task, c.m, name))
            if p is None:
                continue
            by_alpha = {mt.alpha: i for i, mt in enumerate(c.methods) if mt.estimator == est}
            order = [by_alpha[a] for a in alphas]
            mean_j = c.j[order][:, idx].mean(axis=-1)  # (alphas, 1 + reps)
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                r = (c.j_hat[order][:, idx].mean(axis=-1) - mean_j) / mean_j
            keys.append((TASK_LABELS.get(c.task, c.task), c.m, est))
            paper.append(p)
            rel.append(np.where(np.isfinite(r), r, np.inf))
            impr.append(mean_j - behaviour[None])
            i0 = by_alpha.get(0.0)
            base.append(math.nan if i0 is None else float(c.improvement[i0].mean()))
    if not keys:
        raise InputError("no cell of the paper's Table 1 among the cells")
    return keys, np.asarray(paper), np.stack(rel), np.stack(impr), np.asarray(base)


def _at(values: np.ndarray, alphas: np.ndarray, alpha: float) -> np.ndarray:
    """``values`` (k, alphas, b) read at ``alpha``, linearly in log alpha: (k, b)."""
    la = np.log(alphas)
    j = int(np.clip(np.searchsorted(la, math.log(alpha), side="right") - 1, 0, len(la) - 2))
    t = min(max((math.log(alpha) - la[j]) / (la[j + 1] - la[j]), 0.0), 1.0)
    if t == 0.0:
        return values[:, j]
    if t == 1.0:
        return values[:, j + 1]
    return (1 - t) * values[:, j] + t * values[:, j + 1]


def _loss(r: np.ndarray, paper: np.ndarray) -> np.ndarray:
    """L per resample, (b,), from r of (k, b) and the paper's figures (k,)."""
    with np.errstate(invalid="ignore"):
        ratio = np.log(np.maximum(r, FLOOR) / paper[:, None])
    return np.sum(ratio**2, axis=0)


def fit_alpha(
    cells: Sequence[CellResult], *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> dict:
    """The alpha that fits the paper's BIRIS figures, overall and per estimator, with its
    bootstrap CI, and every figure at it and at the smallest swept alpha.

    Args:
      cells: Table 1 cells of a trade-off recipe whose BIRIS alphas (> 0) are the same
        in every cell, with the same seeds.
      reps: bootstrap resamples.
      confidence: the level of every CI, in (0, 1).
      seed: seed of the bootstrap.

    Returns:
      A dict: ``alphas`` (swept), ``fits`` (one per estimator set, "all", "is", "wis":
      the fitted alpha, its CI, the loss there and at the smallest alpha, whether it lies
      at an end of the range, and the count of paper figures inside our CI at it and at
      the smallest alpha), ``figures`` (per cell and estimator: the paper's figure and ours
      with its CI at every fitted alpha and at the smallest, and the mean true
      improvement there) and ``curve`` (L over the grid for each estimator set).
    """
    alphas = _alphas(cells)
    keys, paper, rel, impr, base = _resampled(cells, alphas, reps, seed)
    grid = np.exp(np.linspace(math.log(alphas[0]), math.log(alphas[-1]), GRID))
    grid[0], grid[-1] = alphas[0], alphas[-1]
    q = 100 * (1 - confidence) / 2
    sets = {"all": ("is", "wis"), "is": ("is",), "wis": ("wis",)}
    chosen = {n: np.array([key[2] in ests for key in keys]) for n, ests in sets.items()}
    loss = np.zeros((len(sets), GRID, rel.shape[-1]))
    for g, a in enumerate(grid):
        r = _at(rel, alphas, a)
        for s, k in enumerate(chosen.values()):
            loss[s, g] = _loss(r[k], paper[k])

    def figures_at(a: float):
        r = _at(rel, alphas, a)
        lo, hi = np.nanpercentile(r[:, 1:], [q, 100 - q], axis=-1)
        ins = (lo <= paper) & (paper <= hi)
        return r[:, 0], lo, hi, ins, _at(impr, alphas, a)[:, 0]

    at = {"smallest": figures_at(alphas[0])}
    fits, curve = {}, {}
    for s, (name, k) in enumerate(chosen.items()):
        best = np.argmin(loss[s], axis=0)
        boot = grid[best[1:]]
        g = int(best[0])
        at[name] = figures_at(grid[g])
        fits[name] = {
            "alpha": float(grid[g]),
            "alpha_lo": float(np.percentile(boot, q)),
            "alpha_hi": float(np.percentile(boot, 100 - q)),
            "at_edge": g in (0, GRID - 1),
            "loss": float(loss[s, g, 0]),
            "loss_at_smallest": float(loss[s, 0, 0]),
            "figures": int(k.sum()),
            "inside": int(at[name][3][k].sum()),
            "inside_at_smallest": int(at["smallest"][3][k].sum()),
        }
        curve[name] = [float(v) for v in loss[s, :, 0]]
    figures = []
    for i, (task, m, est) in enumerate(keys):
        row = {"task": task, "m": m, "estimator": est, "paper": float(paper[i])}
        for name, (r, lo, hi, ins, imp) in at.items():
            row |= {
                f"ours_{name}": float(r[i]),
                f"ours_{name}_lo": float(lo[i]),
                f"ours_{name}_hi": float(hi[i]),
                f"inside_{name}": bool(ins[i]),
                f"improvement_{name}": float(imp[i]),
            }
        row["improvement_alpha0"] = float(base[i])
        figures.append(row)
    return {
        "alphas": [float(a) for a in alphas],
        "grid": [float(a) for a in grid],
        "fits": fits,
        "figures": figures,
        "curve": curve,
    }
