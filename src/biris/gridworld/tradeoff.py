"""What BIRIS buys: reuse bias against true improvement, and bias over gradient steps.

A large alpha removes the reuse bias trivially by keeping the policy at pi_hat, so the
bias alone says little. The trade-off puts, per task and estimator, three curves in
the (true improvement, relative reuse bias) plane: BIRIS over alpha, and the simpler
remedies without BIRIS, fewer gradient steps and a smaller learning rate. A BIRIS point
*beats* the simple remedies when, at the same true improvement (linear interpolation
along the remedies' curve), its relative reuse bias is smaller in absolute value, by a
paired bootstrap over the seeds that every recipe shares (``paired_verdicts``).
``matched_verdicts`` makes the same comparison against each other registered family of
a sweep's ``remedies`` (PPO's clip, a KL penalty, truncated weights, sample splitting,
...), one curve per family, and ``frontier_points`` gives every recipe's figures with
their CIs from the same resamples.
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
FAMILY_VERDICTS = ("BIRIS lower", "other lower", "no clear difference", "outside the range")
"""The four verdicts of ``matched_verdicts``: BIRIS's |bias| lower, the other family's
lower, neither by the bootstrap, or the BIRIS point outside the family's range."""


def _is_remedy(method) -> bool:
    return "BIRIS" not in method.name or method.alpha == 0.0


def family_of(method) -> str:
    """The trade-off family of a recipe.

    Args:
      method: a ``biris.gridworld.cell.Method`` of ``sweep_methods``.

    Returns:
      "base" (plain PG at the base lr and steps), "BIRIS (alpha)" (alpha > 0), "fewer
      steps", "smaller lr", or, for a recipe of another registered family, its name
      (``"ppo-clip"``, ``"kl"``, ...).
    """
    if method.family != "biris":
        return method.family
    if "BIRIS" in method.name:
        return "base" if method.alpha == 0.0 else "BIRIS (alpha)"
    return _family(method.name)


def resampled_figures(cell, rng, reps: int) -> tuple[np.ndarray, np.ndarray]:
    """Every recipe's relative reuse bias and true improvement on the cell's seeds and on
    ``reps`` resamples of them, one resample serving every recipe (they share the seeds).

    Args:
      cell: a ``CellResult``.
      rng: a numpy ``Generator``; one draw of ``(reps, n_seeds)`` indices is taken.
      reps: bootstrap resamples.

    Returns:
      ``(rel, impr)``, each ``(methods, 1 + reps)``: column 0 on the seeds themselves,
      then one column per resample; a relative bias that is not finite is NaN.
    """
    n = len(cell.seeds)
    idx = np.concatenate([np.arange(n)[None], rng.integers(0, n, (reps, n))])
    mean_j = cell.j[:, idx].mean(axis=-1)  # (methods, 1 + reps); column 0: the sample
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        rel = (cell.j_hat[:, idx].mean(axis=-1) - mean_j) / mean_j
    rel = np.where(np.isfinite(rel), rel, np.nan)
    impr = mean_j - cell.j_behavior[idx].mean(axis=-1)[None]
    return rel, impr


def _against_curve(rel, impr, i, curve, need: float, q: float, words) -> tuple:
    """Point ``i`` against the curve of the recipes ``curve`` at its improvement: the
    curve's bias there, d = |bias(i)| - |bias(curve)|, d's CI and the verdict."""
    ref = _interp_columns(impr[i], impr[curve], rel[curve])
    d = np.abs(rel[i]) - np.abs(ref)
    boot = d[1:]
    if np.isnan(d[0]):
        return ref, d, math.nan, math.nan, words[3]
    lo, hi = (
        np.nanpercentile(boot, [q, 100 - q]) if np.isfinite(boot).any() else (math.nan, math.nan)
    )
    if np.mean(boot < 0) >= need:
        verdict = words[0]
    elif np.mean(boot > 0) >= need:
        verdict = words[1]
    else:
        verdict = words[2]
    return ref, d, lo, hi, verdict


def _verdict_rows(cells, curves, name, words, reps, confidence, seed) -> list[dict]:
    """Every BIRIS point (alpha > 0) against each curve of ``curves`` (name -> which
    recipes), one resample of the seeds per cell serving them all."""
    rng = np.random.default_rng(seed)
    need = (1 + confidence) / 2
    q = 100 * (1 - confidence) / 2
    out = []
    for cell in cells:
        rel, impr = resampled_figures(cell, rng, reps)
        for est in dict.fromkeys(mt.estimator for mt in cell.methods):
            mine = [i for i, mt in enumerate(cell.methods) if mt.estimator == est]
            points = [i for i in mine if not _is_remedy(cell.methods[i])]
            for family, member in curves.items():
                curve = [i for i in mine if member(cell.methods[i])]
                if not curve:
                    continue
                for i in points:
                    ref, d, lo, hi, verdict = _against_curve(rel, impr, i, curve, need, q, words)
                    row = {"task": TASK_LABELS.get(cell.task, cell.task), "estimator": est}
                    if name != "remedies":
                        row["family"] = family
                    row |= {
                        "alpha": cell.methods[i].alpha,
                        "improvement": float(impr[i, 0]),
                        "rel. bias (BIRIS)": float(rel[i, 0]),
                        f"rel. bias ({name}, same improvement)": float(ref[0]),
                        f"|BIRIS| - |{name}|": float(d[0]),
                        "ci_low": float(lo),
                        "ci_high": float(hi),
                        "verdict": verdict,
                    }
                    if name != "remedies":  # resamples that count for either side
                        row["in range"] = float(np.mean(np.isfinite(d[1:])))
                    out.append(row)
    return out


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
    curves = {"remedies": _is_remedy}
    return _verdict_rows(cells, curves, "remedies", VERDICTS, reps, confidence, seed)


def matched_verdicts(
    cells, *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> list[dict]:
    """Each BIRIS point (alpha > 0) against each other family's curve at the same true
    improvement, by ``paired_verdicts``'s paired bootstrap over the seeds.

    A family's curve runs through its recipes and the base recipe (plain PG at the base
    lr and steps, the point every family reaches as its coefficient loosens), linearly
    between them: a family of one recipe (sample splitting) is the line from it to the
    base, the figures of a recipe that picks one of the two at random. The verdicts are
    ``FAMILY_VERDICTS``, with the rule of ``paired_verdicts``: a resample in which the
    point falls outside the family's range counts for neither side, so a verdict needs
    the point inside the range in most resamples too (``in range``: their share), while
    the CI of d is that of the resamples inside it.

    Args:
      cells: the ``CellResult`` of each task, with ``sweep_methods`` recipes.
      reps: bootstrap resamples.
      confidence: the level, in (0, 1).
      seed: seed of the bootstrap (the resamples are ``frontier_points``'s at that seed).

    Returns:
      One dict per (BIRIS point, family): task, estimator, family, alpha, the figures, the
      verdict and the share of resamples inside the family's range.
    """
    names = [family_of(mt) for c in cells for mt in c.methods]
    others = [f for f in dict.fromkeys(names) if f not in ("base", "BIRIS (alpha)")]
    curves = {f: (lambda mt, f=f: family_of(mt) in (f, "base")) for f in others}
    return _verdict_rows(cells, curves, "family", FAMILY_VERDICTS, reps, confidence, seed)


def frontier_points(
    cells, *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> list[dict]:
    """Every recipe's relative reuse bias and true improvement with percentile-bootstrap
    CIs over the seeds, and its improvement against the base recipe's, paired.

    Args:
      cells: the ``CellResult`` of each task, with ``sweep_methods`` recipes.
      reps: bootstrap resamples (the resamples of ``matched_verdicts`` at the same seed).
      confidence: the level, in (0, 1).
      seed: seed of the bootstrap.

    Returns:
      One dict per (task, recipe): task, estimator, family, method, coefficient, the
      relative bias, the improvement and the improvement less the base's, each with its
      CI (``_lo``, ``_hi``).
    """
    rng = np.random.default_rng(seed)
    q = 100 * (1 - confidence) / 2
    out = []
    for cell in cells:
        rel, impr = resampled_figures(cell, rng, reps)
        for i, mt in enumerate(cell.methods):
            base = next(
                k
                for k, b in enumerate(cell.methods)
                if b.estimator == mt.estimator and family_of(b) == "base"
            )
            row = {
                "task": TASK_LABELS.get(cell.task, cell.task),
                "estimator": mt.estimator,
                "family": family_of(mt),
                "method": mt.name,
                "coef": mt.coef,
            }
            gain = impr[i] - impr[base]
            for key, v in (("rel_bias", rel[i]), ("improvement", impr[i]), ("vs_base", gain)):
                boot = v[1:]
                lo, hi = (
                    np.nanpercentile(boot, [q, 100 - q])
                    if np.isfinite(boot).any()
                    else (math.nan, math.nan)
                )
                row |= {key: float(v[0]), f"{key}_lo": float(lo), f"{key}_hi": float(hi)}
            out.append(row)
    return out


def tradeoff_rows(cells) -> list[dict]:
    """``summarise`` rows of the cells, each labelled with its family.

    The families are base, BIRIS (alpha), fewer steps and smaller lr (``family_of``), and
    the name of any other registered family; point figures only (their CIs are NaN; the
    verdicts' CIs come from ``paired_verdicts``).

    Args:
      cells: the ``CellResult`` of each task.

    Returns:
      The rows, with a ``family`` field.
    """
    rows = []
    for c in cells:
        for r, mt in zip(summarise(c, confidence=None), c.methods):
            rows.append(r | {"family": family_of(mt)})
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
