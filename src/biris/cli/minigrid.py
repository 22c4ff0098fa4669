"""``biris table1``, ``biris tradeoff`` and ``biris grad-steps``: the MiniGrid experiments.

Each runs its shipped sweep (``sweeps/table1.toml``, ``tradeoff.toml``,
``grad_steps.toml``) with its flags applied, into ``--store``, and writes that sweep's
report section to ``--out``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

from biris._checks import check_fits, check_int
from biris.cli._pipeline import (
    flag_overrides,
    listed,
    run_and_report,
    shipped_spec,
    sweep_of,
    write_rows_csv,
)
from biris.cli._preflight import OutputPath
from biris.errors import InputError
from biris.experiments.overrides import format_override
from biris.experiments.sweep import JOB_BYTES

QUICK_TASKS = ("MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0")
QUICK = {"tasks": QUICK_TASKS, "sizes": (30,), "seeds": 20}


@dataclass
class _Run:
    """Where a MiniGrid command runs and writes."""

    store: Path | None = None
    """Results store: finished jobs there are skipped, so the command resumes (default: a
    temporary store, gone when the command ends)."""
    progress: bool = True
    """Show the progress line on stderr."""

    def outputs(self) -> list[OutputPath]:
        """What the command writes: the report folder (each command's --out) and the store."""
        return [OutputPath("--out", self.out, "folder"), OutputPath("--store", self.store, "store")]


def _seeds(first: int, n: int, given: bool, minimum: int = 1) -> list[str]:
    """The override of the seeds ``first ... first + n - 1``: none where they are the
    shipped sweep's (not ``given``, from 0), else ``seeds=n`` or, not from 0, their list."""
    first = check_int("first_seed", first, minimum=0)
    n = check_fits("seeds", check_int("seeds", n, minimum=minimum), JOB_BYTES, "their jobs")
    if not given and first == 0:
        return []
    return [format_override("seeds", n if first == 0 else list(range(first, first + n)))]


def _finish(
    shipped: str, overrides: list[str], source: str, out: Path, run: _Run, csv_name, rows_of
) -> str:
    sweep = sweep_of(shipped, overrides, source)  # every job checked before any work
    text, data, written = run_and_report(
        sweep,
        outputs=run.outputs(),
        store=run.store,
        out=out,
        progress=run.progress,
        command=source,
    )
    rows = rows_of(data)
    if rows:
        written.append(write_rows_csv(rows, out / csv_name))
    return text + "\nwrote " + ", ".join(str(p) for p in written)


@dataclass
class Table1Command(_Run):
    """Table 1: relative reuse bias of PG+IS/WIS with and without BIRIS on MiniGrid (Sec. 5.2)."""

    tasks: tuple[str, ...] | None = None
    """MiniGrid task ids (any deterministic MiniGrid task with a fixed grid and start, or
    one layout of a random one with --layout-seed; default: the paper's six Empty tasks)."""
    sizes: tuple[int, ...] | None = None
    """Replay buffer sizes m (trajectories), each >= 2 (default: 30 40 50)."""
    seeds: int | None = None
    """Runs per cell; seed k fixes network init and buffer; methods share both (default 50,
    the paper's count). Run in groups of 50: --seeds 200 gives the jobs of the shipped
    table1_200seeds sweep, and the report adds how each figure moves between the groups."""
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
    """Use the one layout and start of reset(seed=layout_seed): makes tasks whose layout or
    start is random, such as MiniGrid-FourRooms-v0, enumerable. Default: the task's own
    (fixed) grid and start."""
    quick: bool = False
    """A small subset (5x5 and 8x8, m = 30, 20 seeds) in well under a minute; refused
    together with --tasks, --sizes or --seeds."""
    out: Path = Path("out/table1")
    """Output folder: report.md, report.html, summary.json, table1.csv, figures/."""

    def run(self) -> str:
        given = [f"--{k}" for k in QUICK if getattr(self, k) is not None]
        if self.quick and given:
            raise InputError(
                f"--quick fixes the tasks, sizes and seeds; drop {', '.join(given)} or --quick"
            )
        pick = {k: (QUICK[k] if self.quick else getattr(self, k)) for k in QUICK}
        sets = [format_override("name", "table1-quick")] if self.quick else []
        if pick["tasks"] is not None:
            sets.append(format_override("task", listed("--tasks", pick["tasks"])))
        if pick["sizes"] is not None:
            sets.append(format_override("m", listed("--sizes", pick["sizes"])))
        counted = pick["seeds"] is not None
        n = pick["seeds"] if counted else shipped_spec("table1")["seeds"]
        sets += _seeds(self.first_seed, n, counted)
        keys = ("alpha", "lr", "steps", "init", "sampler", "delta", "layout_seed")
        sets += flag_overrides(self, keys)
        return _finish(
            "table1",
            sets,
            "biris table1",
            self.out,
            self,
            "table1.csv",
            lambda data: data.get("table1_rows", []),
        )


@dataclass
class TradeoffCommand(_Run):
    """Reuse bias against true improvement: BIRIS over alpha vs fewer or smaller steps."""

    # the shipped sweep it runs (also its report section and CSV) and the flags it applies
    SWEEP: ClassVar[str] = "tradeoff"
    KEYS: ClassVar[tuple[str, ...]] = (
        "m",
        "alphas",
        "step_counts",
        "lrs",
        "lr",
        "steps",
        "init",
        "layout_seed",
    )

    tasks: tuple[str, ...] | None = None
    """MiniGrid task ids (default: the paper's six Empty tasks)."""
    m: int = 30
    """Replay buffer size."""
    seeds: int = 200
    """Runs per point (paired: every point of a task shares the seeds' networks and buffers);
    run in groups of 50, the jobs of the shipped sweep."""
    first_seed: int = 0
    """Seeds are first_seed ... first_seed + seeds - 1."""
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
    layout_seed: int | None = None
    """Use the one layout and start of reset(seed=layout_seed), as in biris table1."""
    out: Path = Path("out/tradeoff")
    """Output folder: report.md, report.html, summary.json, tradeoff.csv, figures/."""

    def run(self) -> str:
        sets = []
        if self.tasks is not None:
            sets.append(format_override("task", listed("--tasks", self.tasks)))
        sets += _seeds(self.first_seed, self.seeds, self.seeds != TradeoffCommand.seeds, minimum=2)
        sets += flag_overrides(self, self.KEYS)
        return _finish(
            self.SWEEP,
            sets,
            f"biris {self.SWEEP}",
            self.out,
            self,
            f"{self.SWEEP}.csv",
            lambda data: data.get(self.SWEEP, {}).get("verdicts", []),
        )


@dataclass
class RemediesCommand(TradeoffCommand):
    """Remedies for the reuse bias beside BIRIS at matched true improvement (exact J)."""

    SWEEP: ClassVar[str] = "remedies"
    KEYS: ClassVar[tuple[str, ...]] = ("m", "remedies", *TradeoffCommand.KEYS[1:])
    remedies: tuple[str, ...] = (
        "ppo-clip:0.1",
        "ppo-clip:0.2",
        "ppo-clip:0.3",
        "kl:0.01",
        "kl:0.1",
        "kl:1",
        "kl:10",
        "truncated:1",
        "truncated:2",
        "truncated:5",
        "split",
        "cross-fit",
    )
    """The remedies as method specs family[:coef] of the registered families (PPO's clip
    at eps, a KL penalty at beta, truncated weights at c, sample splitting, cross-fitting)."""
    out: Path = Path("out/remedies")
    """Output folder: report.md, report.html, summary.json, remedies.csv, figures/."""


@dataclass
class GradStepsCommand(_Run):
    """Beyond the paper: reuse bias as the policy leaves pi_hat, over 20 ... 2000 steps."""

    tasks: tuple[str, ...] | None = None
    """MiniGrid task ids (default: Empty-5x5 and Empty-8x8)."""
    m: int = 30
    """Replay buffer size."""
    seeds: int = 20
    """Runs per point."""
    first_seed: int = 0
    """Seeds are first_seed ... first_seed + seeds - 1."""
    checkpoints: tuple[int, ...] = (20, 50, 100, 200, 500, 1000, 2000)
    """Gradient-step counts at which the same training runs are evaluated."""
    alpha: float = 0.1
    """BIRIS weight of the +BIRIS curves."""
    lr: float = 1e-4
    """Adam learning rate."""
    init: Literal["torch", "flax"] = "torch"
    """CNN initialisation."""
    layout_seed: int | None = None
    """Use the one layout and start of reset(seed=layout_seed), as in biris table1."""
    out: Path = Path("out/grad_steps")
    """Output folder: report.md, report.html, summary.json, grad_steps.csv, figures/."""

    def run(self) -> str:
        sets = []
        if self.tasks is not None:
            sets.append(format_override("task", listed("--tasks", self.tasks)))
        sets += _seeds(self.first_seed, self.seeds, self.seeds != GradStepsCommand.seeds, minimum=2)
        checkpoints = sorted(set(listed("--checkpoints", self.checkpoints)))
        if checkpoints != sorted(set(GradStepsCommand.checkpoints)):
            sets.append(format_override("checkpoints", checkpoints))
        sets += flag_overrides(self, ("m", "alpha", "lr", "init", "layout_seed"))
        return _finish(
            "grad_steps",
            sets,
            "biris grad-steps",
            self.out,
            self,
            "grad_steps.csv",
            lambda data: data.get("grad_steps", []),
        )
