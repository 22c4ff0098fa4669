"""Figure 2: evaluation curves (mean over seeds with a +-1 std band), one panel per task."""

from __future__ import annotations

import os

import numpy as np

from biris._plotting import new_figure, save_png
from biris.agents.result import RunResult


def plot_curves(
    results: list[RunResult],
    path: str | os.PathLike,
    metric: str = "return_mean",
    labels: list[str] | None = None,
):
    """Write a PNG with one panel per task and one line (+-1 std over seeds) per config.

    Args:
      results: the runs.
      path: the PNG file.
      metric: the evaluation field plotted (``EVAL_FIELDS``).
      labels: one label per run (default: the config names).
    """
    if labels is None:
        labels = [r.config.name for r in results]
    envs = list(dict.fromkeys(r.config.env for r in results))
    fig, axes = new_figure(1, len(envs), figsize=(4.2 * len(envs), 3.4))
    for ax, env in zip(axes[0], envs):
        for r, label in ((r, lb) for r, lb in zip(results, labels) if r.config.env == env):
            x = np.asarray(r.eval_steps)
            y = np.asarray(r.curves[metric])
            mean, std = y.mean(axis=0), y.std(axis=0)
            (line,) = ax.plot(x, mean, label=label)
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(metric.replace("_", " "))
    axes[0][0].legend(fontsize="small")
    fig.tight_layout()
    save_png(fig, path, dpi=120)
