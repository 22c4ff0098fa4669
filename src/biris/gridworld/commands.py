"""``biris table1``, ``biris tradeoff`` and ``biris grad-steps``: the MiniGrid experiments."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from biris._checks import check_int, check_output_dir, check_real
from biris.errors import InputError
from biris.gridworld.mdp import SUPPORTED_TASKS

if TYPE_CHECKING:
    from biris.gridworld.harness import Method
# the harness (JAX) is imported where it runs, so that parsing arguments needs no JAX

QUICK_TASKS = ("MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def check_tasks(tasks, layout_seed: int | None = None) -> tuple[str, ...]:
    """Unknown or non-enumerable tasks fail here, before any training starts."""
    from biris.gridworld.harness import task_mdp

    tasks = tuple(tasks)
    if not tasks:
        raise InputError("tasks must list at least one task")
    for t in tasks:
        try:  # raises ValueError naming the supported ids, or why it cannot be enumerated
            task_mdp(t, layout_seed)
        except ValueError as err:
            if "layout changes" in str(err):
                raise InputError(f"{err}; on the command line: --layout-seed N") from None
            raise
    return tasks


def check_sizes(sizes) -> tuple[int, ...]:
    sizes = tuple(check_int("m (buffer size)", m, minimum=2) for m in sizes)
    if not sizes:
        raise InputError("sizes must list at least one buffer size")
    return sizes


@dataclass
class Table1Command:
    """Table 1: relative reuse bias of PG+IS/WIS with and without BIRIS on MiniGrid (Sec. 5.2)."""

    tasks: tuple[str, ...] | None = None
    """MiniGrid task ids (any deterministic MiniGrid task over a fixed grid). None: the six
    of the paper (with --quick: Empty-5x5 and Empty-8x8)."""
    sizes: tuple[int, ...] | None = None
    """Replay buffer sizes m (trajectories), each >= 2. None: 30 40 50 (--quick: 30)."""
    seeds: int | None = None
    """Runs per cell; seed k fixes network init and buffer; methods share both. None: 50
    (--quick: 20)."""
    first_seed: int = 0
    """Seeds are first_seed ... first_seed + seeds - 1."""
    alpha: float = 0.1
    """BIRIS weight of the +BIRIS methods (>= 0); the paper's code default."""
    lr: float = 1e-4
    """Adam learning rate."""
    steps: int = 20
    """Full-batch gradient steps on the buffer."""
    init: Literal["torch", "flax"] = "torch"
    """CNN initialisation: PyTorch's default (the paper's) or flax's default."""
    sampler: Literal["tables", "env"] = "tables"
    """Sample buffers from the enumerated tables (fast) or the real gymnasium env."""
    delta: float = 0.05
    """Theorem 4's failure probability, in (0, 1)."""
    layout_seed: int | None = None
    """Use the one layout of reset(seed=layout_seed): makes random-layout tasks such as
    MiniGrid-FourRooms-v0 enumerable. Default: the task's own (fixed) grid."""
    quick: bool = False
    """A small subset (5x5 and 8x8, m = 30, 20 seeds) in well under a minute; --tasks,
    --sizes and --seeds given with it replace its choice of them."""
    out: Path = Path("out/table1")
    """Output folder: table1.md, table1.csv, runs.csv, boxplots.png, fig1b.png."""

    def run(self) -> str:
        from biris.gridworld.harness import paper_methods
        from biris.gridworld.table1 import (
            box_plots,
            markdown,
            run_grid,
            summarise,
            write_csv,
            write_runs_csv,
        )

        quick = (QUICK_TASKS, (30,), 20) if self.quick else (SUPPORTED_TASKS, (30, 40, 50), 50)
        given = (self.tasks, self.sizes, self.seeds)
        tasks, sizes, n_seeds = (q if g is None else g for g, q in zip(given, quick))
        check_output_dir("--out", self.out)
        n_seeds = check_int("seeds", n_seeds, minimum=1)
        check_int("first_seed", self.first_seed, minimum=0)
        methods = paper_methods(alpha=self.alpha, lr=self.lr, steps=self.steps)
        check_real("delta", self.delta, low=0.0, high=1.0, low_open=True, high_open=True)
        tasks, sizes = check_tasks(tasks, self.layout_seed), check_sizes(sizes)
        seeds = range(self.first_seed, self.first_seed + n_seeds)
        start = time.perf_counter()
        cells = run_grid(tasks, sizes, seeds, methods, init=self.init, sampler=self.sampler,
                         delta=self.delta, log=_log, layout_seed=self.layout_seed)  # fmt: skip
        elapsed = time.perf_counter() - start
        rows = [r for c in cells for r in summarise(c)]
        self.out.mkdir(parents=True, exist_ok=True)
        header = (
            f"# Table 1 (biris)\n\n{len(tasks)} tasks x {len(sizes)} buffer sizes x "
            f"{len(methods)} methods x {n_seeds} seeds (first seed {self.first_seed}); "
            f"alpha = {self.alpha:g}, Adam lr = {self.lr:g}, {self.steps} steps, init = "
            f"{self.init}, sampler = {self.sampler}, delta = {self.delta:g}"
            + ("" if self.layout_seed is None else f", layout seed {self.layout_seed}")
            + ". "
            f"{len(cells) * len(methods) * n_seeds} trained policies in {elapsed:.0f} s.\n"
        )
        text = markdown(rows, header)
        (self.out / "table1.md").write_text(text)
        write_csv(rows, self.out / "table1.csv")
        write_runs_csv(cells, self.out / "runs.csv")
        box_plots(cells, self.out / "boxplots.png")
        fig1b = [c for c in cells if c.task == "MiniGrid-Empty-8x8-v0" and c.m == 30]
        if fig1b:
            box_plots(fig1b, self.out / "fig1b.png")
        return text + f"\nwrote {self.out}/table1.md, table1.csv, runs.csv, boxplots.png"


def sweep_methods(estimators, alphas, step_counts, lrs, base_lr, base_steps) -> list[Method]:
    """BIRIS over alpha, and the simpler remedies (fewer steps, smaller lr) without it."""
    from biris.gridworld.harness import Method

    methods = []
    for e in estimators:
        tag = e.upper()
        for a in alphas:
            methods.append(Method(f"{tag}+BIRIS a={a:g}", e, a, base_lr, base_steps))
        for n in step_counts:
            methods.append(Method(f"{tag} steps={n}", e, 0.0, base_lr, n))
        for lr in lrs:
            methods.append(Method(f"{tag} lr={lr:g}", e, 0.0, lr, base_steps))
    return methods


@dataclass
class TradeoffCommand:
    """Reuse bias against true improvement: BIRIS over alpha vs fewer or smaller steps."""

    tasks: tuple[str, ...] = SUPPORTED_TASKS
    """MiniGrid task ids."""
    m: int = 30
    """Replay buffer size."""
    seeds: int = 50
    """Runs per point (paired: every point of a task shares the seeds' networks and buffers)."""
    alphas: tuple[float, ...] = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
    """BIRIS weights (at the base lr and steps)."""
    step_counts: tuple[int, ...] = (1, 2, 5, 10)
    """Fewer gradient steps, without BIRIS (at the base lr)."""
    lrs: tuple[float, ...] = (1e-5, 2e-5, 5e-5)
    """Smaller learning rates, without BIRIS (at the base steps)."""
    lr: float = 1e-4
    """Base Adam learning rate."""
    steps: int = 20
    """Base number of gradient steps."""
    init: Literal["torch", "flax"] = "torch"
    """CNN initialisation."""
    out: Path = Path("out/tradeoff")
    """Output folder: tradeoff.csv, tradeoff.md, tradeoff.png."""

    def run(self) -> str:
        from biris.gridworld.tradeoff import run_tradeoff

        return run_tradeoff(self, log=_log)


@dataclass
class GradStepsCommand:
    """Beyond the paper: reuse bias as the policy leaves pi_hat, over 20 ... 2000 steps."""

    tasks: tuple[str, ...] = ("MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0")
    """MiniGrid task ids."""
    m: int = 30
    """Replay buffer size."""
    seeds: int = 50
    """Runs per point."""
    checkpoints: tuple[int, ...] = (20, 50, 100, 200, 500, 1000, 2000)
    """Gradient-step counts at which the same training runs are evaluated."""
    alpha: float = 0.1
    """BIRIS weight of the +BIRIS curves."""
    lr: float = 1e-4
    """Adam learning rate."""
    init: Literal["torch", "flax"] = "torch"
    """CNN initialisation."""
    out: Path = Path("out/grad_steps")
    """Output folder: grad_steps.csv, grad_steps.md, grad_steps.png."""

    def run(self) -> str:
        from biris.gridworld.tradeoff import run_grad_steps

        return run_grad_steps(self, log=_log)


__all__ = [
    "GradStepsCommand",
    "Table1Command",
    "TradeoffCommand",
    "check_sizes",
    "check_tasks",
    "sweep_methods",
]
