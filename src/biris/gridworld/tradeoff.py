"""What BIRIS buys: reuse bias against true improvement, and bias over gradient steps.

A large alpha removes the reuse bias trivially by keeping the policy at pi_hat, so the
bias alone says little. ``run_tradeoff`` puts, per task and estimator, three curves in
the (true improvement, relative reuse bias) plane: BIRIS over alpha, and the simpler
remedies without BIRIS, fewer gradient steps and a smaller learning rate. A BIRIS point
*beats* the simple remedies when, at the same true improvement (linear interpolation
along the remedies' curve), its relative reuse bias is smaller in absolute value.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from biris._checks import check_int, check_output_dir, check_real
from biris._format import markdown_table
from biris._plotting import new_figure, save_png
from biris.gridworld.harness import Method, paper_methods, run_cell
from biris.gridworld.table1 import TASK_LABELS, summarise, write_csv


def _family(name: str) -> str:
    if "BIRIS" in name:
        return "BIRIS (alpha)"
    return "fewer steps" if "steps=" in name else "smaller lr"


def baseline_bias_at(rows: list[dict], improvement: float) -> float:
    """Relative bias of the no-BIRIS remedies interpolated at a given true improvement.

    The remedies' points (fewer steps, smaller lr, and alpha = 0 at the base recipe)
    are sorted by improvement; NaN outside their range.
    """
    pts = sorted((r["improvement"], r["rel_bias"]) for r in rows)
    xs = np.array([p[0] for p in pts])
    ys = np.array([p[1] for p in pts])
    if not len(xs) or improvement < xs.min() or improvement > xs.max():
        return math.nan
    return float(np.interp(improvement, xs, ys))


def verdicts(rows: list[dict]) -> list[dict]:
    """For each BIRIS point with alpha > 0: its bias against the remedies' at equal improvement."""
    out = []
    for task, est in dict.fromkeys((r["task"], r["estimator"]) for r in rows):
        mine = [r for r in rows if r["task"] == task and r["estimator"] == est]
        remedies = [r for r in mine if "BIRIS" not in r["method"] or r["alpha"] == 0.0]
        for r in mine:
            if "BIRIS" not in r["method"] or r["alpha"] == 0.0:
                continue
            ref = baseline_bias_at(remedies, r["improvement"])
            if math.isnan(ref):
                verdict = "outside the remedies' range"
            else:
                verdict = "BIRIS lower" if abs(r["rel_bias"]) < abs(ref) else "remedies lower"
            out.append(
                {
                    "task": r["task"],
                    "estimator": est,
                    "alpha": r["alpha"],
                    "improvement": r["improvement"],
                    "rel. bias (BIRIS)": r["rel_bias"],
                    "rel. bias (remedies, same improvement)": ref,
                    "verdict": verdict,
                }
            )
    return out


def tradeoff_rows(cells) -> list[dict]:
    """summarise() rows of the cells, each labelled with its family (base, BIRIS (alpha),
    fewer steps, smaller lr)."""
    rows = [r for c in cells for r in summarise(c)]
    for r in rows:
        base = "BIRIS" in r["method"] and r["alpha"] == 0.0  # the base recipe
        r["family"] = "base" if base else _family(r["method"])
    return rows


def run_tradeoff(cfg, log: Callable[[str], None] | None = None) -> str:
    from biris.gridworld.commands import check_tasks, sweep_methods

    check_output_dir("--out", cfg.out)
    tasks = check_tasks(cfg.tasks)
    m = check_int("m", cfg.m, minimum=2)
    seeds = range(check_int("seeds", cfg.seeds, minimum=2))
    alphas = tuple(check_real("alpha", a, low=0.0) for a in cfg.alphas)
    if 0.0 not in alphas:
        alphas = (0.0, *alphas)  # the base recipe anchors both curves
    methods = sweep_methods(("is", "wis"), alphas, cfg.step_counts, cfg.lrs, cfg.lr, cfg.steps)
    cells = []
    start = time.perf_counter()
    for k, task in enumerate(tasks):
        t0 = time.perf_counter()
        cells.append(run_cell(task, m, seeds, methods, init=cfg.init))
        if log:
            log(f"[{k + 1}/{len(tasks)}] {TASK_LABELS.get(task, task)}: {len(methods)} recipes x "
                f"{len(seeds)} seeds in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    rows = tradeoff_rows(cells)
    cfg.out.mkdir(parents=True, exist_ok=True)  # after the work: a failed run leaves no folder
    write_csv(rows, cfg.out / "tradeoff.csv")
    table = verdicts(rows)
    tradeoff_plot(rows, cfg.out / "tradeoff.png")
    wins = sum(v["verdict"] == "BIRIS lower" for v in table)
    comparable = sum(v["verdict"] != "outside the remedies' range" for v in table)
    text = (
        f"# Reuse bias vs true improvement (m = {m}, {len(seeds)} seeds, base: lr {cfg.lr:g}, "
        f"{cfg.steps} steps; {time.perf_counter() - start:.0f} s)\n\n"
        "A BIRIS point is compared with the no-BIRIS remedies (fewer steps, smaller lr) "
        "at the same true improvement J(trained) - J(pi_hat); lower = smaller |bias|.\n\n"
        f"{markdown_table(table)}\n\nBIRIS has the lower bias in {wins} of {comparable} "
        "comparable points.\n"
    )
    (cfg.out / "tradeoff.md").write_text(text)
    return text + f"\nwrote {cfg.out}/tradeoff.csv, tradeoff.md, tradeoff.png"


def tradeoff_plot(rows, path) -> None:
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
                ax.plot([r["improvement"] for r in pts], [r["rel_bias"] for r in pts], style,
                        label=fam, markersize=4)  # fmt: skip
            ax.set_title(f"{task}, PG+{est.upper()}", fontsize=9)
            ax.set_xlabel("true improvement", fontsize=8)
            ax.set_ylabel("relative reuse bias", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_png(fig, path)


def run_grad_steps(cfg, log: Callable[[str], None] | None = None) -> str:
    from biris.gridworld.commands import check_tasks

    check_output_dir("--out", cfg.out)
    tasks = check_tasks(cfg.tasks)
    m = check_int("m", cfg.m, minimum=2)
    seeds = range(check_int("seeds", cfg.seeds, minimum=2))
    checkpoints = sorted({check_int("checkpoint", c, minimum=1) for c in cfg.checkpoints})
    methods: list[Method] = list(paper_methods(alpha=cfg.alpha, lr=cfg.lr))
    rows = []
    for k, task in enumerate(tasks):
        t0 = time.perf_counter()
        cells = run_cell(task, m, seeds, methods, init=cfg.init, checkpoints=checkpoints)
        for n, cell in zip(checkpoints, cells):
            for r in summarise(cell):
                r["steps"] = n
                rows.append(r)
        if log:
            log(f"[{k + 1}/{len(tasks)}] {TASK_LABELS.get(task, task)}: up to {checkpoints[-1]} "
                f"steps, {len(seeds)} seeds in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    cfg.out.mkdir(parents=True, exist_ok=True)  # after the work: a failed run leaves no folder
    write_csv(rows, cfg.out / "grad_steps.csv")
    grad_steps_plot(rows, cfg.out / "grad_steps.png")
    table = grad_steps_table(rows)
    text = (
        f"# Reuse bias over gradient steps (m = {m}, {len(seeds)} seeds, lr {cfg.lr:g}, "
        f"BIRIS alpha {cfg.alpha:g})\n\n{markdown_table(table)}\n"
    )
    (cfg.out / "grad_steps.md").write_text(text)
    return text + f"\nwrote {cfg.out}/grad_steps.csv, grad_steps.md, grad_steps.png"


def grad_steps_table(rows: list[dict]) -> list[dict]:
    return [
        {"task": r["task"], "method": r["method"], "steps": r["steps"], "rel. bias": r["rel_bias"],
         "improvement": r["improvement"], "mean eps2": r["mean_eps2"]}
        for r in rows
    ]  # fmt: skip


def grad_steps_plot(rows: list[dict], path) -> None:
    """Relative bias (top) and true improvement (bottom) against steps, a panel per task."""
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
