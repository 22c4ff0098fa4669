"""``biris train``, ``biris table2`` and ``biris ablate ...``: typed commands (tyro)."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import tyro

from biris._checks import check_output_dir, check_output_file, check_png_path
from biris._format import Output, markdown_table
from biris._format import format_mean_std as _pm
from biris.agents.config import (
    DEFAULT_BIRIS_ALPHA,
    BirisSpace,
    ExperimentConfig,
    make_config,
    table2_configs,
)
from biris.errors import InputError

if TYPE_CHECKING:
    from biris.agents.training import RunResult
# training (JAX) and plotting are imported where they run: parsing arguments needs neither

TABLE2_TASKS = ("Ant-v5", "HalfCheetah-v5", "Humanoid-v5", "Walker2d-v5", "InvertedPendulum-v5")


def _checked(cfg: ExperimentConfig) -> ExperimentConfig:
    """Every field of ``cfg``, its task and the memory of its replay buffers, checked
    before any training (the task's dimensions size the buffers)."""
    cfg = cfg.validate()
    from biris.agents.envs import task_spec  # after the checks that need no gymnasium

    spec = task_spec(cfg.env)
    cfg.check_memory(spec.obs_dim, spec.act_dim)
    return cfg


def _run(cfg: ExperimentConfig, *, checkpoint_dir=None, resume=False, progress=True,
         tensorboard_dir=None):  # fmt: skip
    from biris.agents.training import NonFiniteLossError, Trainer

    if resume:
        if checkpoint_dir is None:
            raise InputError("--resume needs --checkpoint-dir")
        trainer = Trainer.resume(checkpoint_dir, progress=progress,
                                 tensorboard_dir=tensorboard_dir)  # fmt: skip
    else:
        trainer = Trainer(cfg, checkpoint_dir=checkpoint_dir, progress=progress,
                          tensorboard_dir=tensorboard_dir)  # fmt: skip
    try:
        result = trainer.run()
    except NonFiniteLossError:  # every seed stopped: a result, as in a sweep
        result = trainer.result()
    for line in _diverged_lines([result]):  # a seed stopped: the evaluations before it count
        print(f"biris: {line}", file=sys.stderr)
    return result


def _diverged_lines(results: list[RunResult]) -> list[str]:
    """One line per run of ``results`` that stopped on a NaN or infinite loss."""
    from biris.experiments.kinds import diverged_text

    return [f"{r.config.name} on {r.config.env} diverged: {diverged_text(d)}"
            for r in results for d in r.diverged]  # fmt: skip


def _with_diverged(text: str, results: list[RunResult]) -> str | Output:
    """``text``, and if a run diverged, what stopped it, with exit status 1."""
    lines = _diverged_lines(results)
    if not lines:
        return text
    rule = ("Stopped on a NaN or infinite loss (the figures above are of the evaluations "
            "before it; '(diverged)' marks them):")  # fmt: skip
    return Output("\n".join([text, "", rule, *(f"- {line}" for line in lines)]), 1)


def _mark(r: RunResult) -> str:
    return " (diverged)" if r.diverged else ""


def curve_table(result: RunResult) -> str:
    """One row per evaluation, means over the seeds evaluated there (a seed stopped on a
    NaN loss has no evaluation after it)."""
    c = result.curves
    rows = [
        {
            "step": step,
            "return (mean over seeds)": float(np.nanmean(c["return_mean"][:, k])),
            "std over seeds": float(np.nanstd(c["return_mean"][:, k])),
            "mean Q(s,pi(s)) buffer": float(np.nanmean(c["q_buffer"][:, k])),
            "MC return (disc.)": float(np.nanmean(c["mc_return"][:, k])),
            "reuse error": float(np.nanmean(c["reuse_error"][:, k])),
            "reuse error (s0)": float(np.nanmean(c["reuse_error_init"][:, k])),
        }
        for k, step in enumerate(result.eval_steps)
    ]
    return markdown_table(rows, digits=2)


@dataclass
class Train:
    """Train one algorithm x replay x BIRIS config on one task, N seeds in one process."""

    config: tyro.conf.OmitArgPrefixes[ExperimentConfig]
    out: Path | None = None
    """Write the result (config, git revision, curves) as JSON to this file."""
    checkpoint_dir: Path | None = None
    """Write checkpoint.pkl here (every --checkpoint-every steps, else at each evaluation)."""
    resume: bool = False
    """Continue the run saved in --checkpoint-dir (its config is used; other options ignored)."""
    progress: bool = True
    """Print a progress line (steps/s, ETA, last evaluation) to stderr."""
    tensorboard: Path | None = None
    """Write TensorBoard scalars here (seed_<s>/ per seed; needs the tensorboard extra)."""

    def run(self) -> str:
        if self.out is not None:  # every output checked before hours of training
            check_output_file("--out", self.out)
        if self.checkpoint_dir is not None:
            check_output_dir("--checkpoint-dir", self.checkpoint_dir)
        if self.tensorboard is not None:
            check_output_dir("--tensorboard", self.tensorboard)
        cfg = _checked(self.config) if not self.resume else self.config
        result = _run(cfg, checkpoint_dir=self.checkpoint_dir, resume=self.resume,
                      progress=self.progress, tensorboard_dir=self.tensorboard)  # fmt: skip
        if self.out is not None:
            result.save(self.out)
        c = result.config
        stops = ", ".join(f"seed {d['seed']} stopped at step {d['step']}" for d in result.diverged)
        stop = f" ({stops})" if stops else ""
        head = (
            f"{c.name} on {c.env}, seeds {result.seeds[0]}..{result.seeds[-1]}, {c.steps} "
            f"steps{stop} "
            f"({result.steps_per_s:.0f} steps/s per seed), {c.eval_episodes} test episodes "
            "per evaluation. Reuse error = mean Q(s, pi(s)) over buffer states - discounted "
            "MC return of the test episodes (Sec. 4.3); (s0): Q at the test start states."
        )
        t2, best = result.table2_figure(), result.best_per_seed()
        tail = (
            f"Table 2 figure (max over the evaluations after the warm-up of the across-seed "
            f"mean, std at that point): {_pm(t2)}{_mark(result)}; mean of each seed's best: "
            f"{_pm(best)}{_mark(result)}"
        )
        return _with_diverged(f"{head}\n\n{curve_table(result)}\n\n{tail}", [result])


@dataclass
class Budget:
    """Budget and size of every run of a grid (the rest are the paper's defaults)."""

    steps: int = 1_000_000
    """Environment steps per seed."""
    seeds: int = 10
    """Seeds per config (trained together in one process)."""
    warmup: int | None = None
    """Random warm-up steps (None: 10k for SAC, 25k for TD3)."""
    batch_size: int = 256
    buffer_size: int = 1_000_000
    hidden: tuple[int, ...] = (256, 256)
    eval_every: int = 5_000
    eval_episodes: int = 10
    out_dir: Path | None = None
    """Write each run's result JSON into this folder."""
    progress: bool = True
    """Print a progress line per run to stderr."""

    def fields(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("out_dir")
        d.pop("progress")
        return d


def _run_grid(cfgs: list[ExperimentConfig], budget: Budget,
              plot: Path | None = None) -> list[RunResult]:  # fmt: skip
    cfgs = [_checked(c) for c in cfgs]  # every config checked before any training
    if budget.out_dir is not None:
        check_output_dir("--out-dir", budget.out_dir)
    if plot is not None:
        check_png_path(plot, option="--plot")
    results = []
    for c in cfgs:
        r = _run(c, progress=budget.progress)
        if budget.out_dir is not None:
            budget.out_dir.mkdir(parents=True, exist_ok=True)
            r.save(budget.out_dir / f"{c.name}_{c.env}_{c.biris_beta:g}_{c.biris_alpha:g}.json")
        results.append(r)
    return results


@dataclass
class Table2:
    """Table 2: SAC, SAC+PER, SAC+BIRIS, TD3, TD3+PER, TD3+BIRIS on the MuJoCo tasks."""

    budget: tyro.conf.OmitArgPrefixes[Budget]
    envs: tuple[str, ...] = TABLE2_TASKS
    """Tasks (columns)."""
    biris_alpha: float = DEFAULT_BIRIS_ALPHA
    """alpha of the +BIRIS rows."""
    biris_space: BirisSpace = "action"
    """SAC+BIRIS: clip the densities of the action (the paper's formula) or of u = atanh(a)."""
    plot: Path | None = None
    """Write Figure 2 (return curves, mean +- std over seeds, one panel per task) as a PNG."""

    def run(self) -> str:
        cfgs = [
            dataclasses.replace(c, env=env)
            for env in self.envs
            for c in table2_configs(
                self.biris_alpha, biris_space=self.biris_space, **self.budget.fields()
            )
        ]
        results = _run_grid(cfgs, self.budget, self.plot)
        if self.plot is not None:
            from biris.agents.plots import plot_curves

            plot_curves(results, self.plot)
        rows, best_rows = {}, {}
        for r in results:
            name, env = r.config.name, r.config.env
            rows.setdefault(name, {"method": name})[env] = _pm(r.table2_figure()) + _mark(r)
            best = _pm(r.best_per_seed()) + _mark(r)
            best_rows.setdefault(name, {"method": name})[env] = best
        head = (
            f"Table 2 at {self.budget.steps} steps, {self.budget.seeds} seeds, "
            f"BIRIS alpha {self.biris_alpha:g} (SAC's clip in {self.biris_space} space): "
            "max over the evaluations after the warm-up of the across-seed mean "
            "return (std over seeds at that evaluation), as Tianshou computes it."
        )
        return _with_diverged(
            f"{head}\n\n{markdown_table(list(rows.values()))}\n\n"
            f"Alternative: mean ± std over seeds of each seed's best evaluation.\n\n"
            f"{markdown_table(list(best_rows.values()))}",
            results,
        )


def _ablation(label: str, key: str, cfgs: list[ExperimentConfig], budget: Budget) -> str:
    results = _run_grid(cfgs, budget)
    rows = []
    for r in results:
        last = -1 if r.eval_steps else slice(0)  # a run that diverged before any: none
        final = r.curves["return_mean"][:, last]
        rows.append(
            {
                key: getattr(r.config, key),
                "Table 2 figure": _pm(r.table2_figure()) + _mark(r),
                "best per seed": _pm(r.best_per_seed()) + _mark(r),
                "final return": _pm((float(np.mean(final)), float(np.std(final)))) + _mark(r),
                "final reuse error": float(np.mean(r.curves["reuse_error"][:, last])),
            }
        )
    head = f"{label}, {budget.steps} steps, {budget.seeds} seeds."
    return _with_diverged(f"{head}\n\n{markdown_table(rows, digits=3)}", results)


@dataclass
class AblateClip:
    """Appendix D: SAC+BIRIS with log pi_hat clipped to [beta, 0], beta in {-0.5, -1, -2, -10}."""

    budget: tyro.conf.OmitArgPrefixes[Budget]
    betas: tuple[float, ...] = (-0.5, -1.0, -2.0, -10.0)
    """Clip lower ends beta (each <= 0)."""
    env: str = "Ant-v5"
    biris_alpha: float = DEFAULT_BIRIS_ALPHA
    biris_space: BirisSpace = "action"
    """Clip the densities of the action (the paper's formula) or of u = atanh(a)."""

    def run(self) -> str:
        cfgs = [
            make_config("sac", "uniform", self.biris_alpha, env=self.env, biris_beta=b,
                        biris_space=self.biris_space, **self.budget.fields())
            for b in self.betas
        ]  # fmt: skip
        label = (
            f"SAC+BIRIS (alpha {self.biris_alpha:g}, clip in {self.biris_space} space) on "
            f"{self.env}, clip ablation"
        )
        return _ablation(label, "biris_beta", cfgs, self.budget)


@dataclass
class AblateAlpha:
    """Appendix D: TD3+BIRIS with alpha in {0.01, 0.05, 0.1}."""

    budget: tyro.conf.OmitArgPrefixes[Budget]
    alphas: tuple[float, ...] = (0.01, 0.05, 0.1)
    """BIRIS weights alpha (each >= 0)."""
    env: str = "HalfCheetah-v5"
    biris_sigma: float = 1.0
    """Sigma of the Gaussian ratio (1 = the paper's formula)."""

    def run(self) -> str:
        cfgs = [
            make_config("td3", "uniform", a, env=self.env, biris_sigma=self.biris_sigma,
                        **self.budget.fields())
            for a in self.alphas
        ]  # fmt: skip
        label = f"TD3+BIRIS (sigma {self.biris_sigma:g}) on {self.env}, alpha ablation"
        return _ablation(label, "biris_alpha", cfgs, self.budget)


AblateCommand = (
    Annotated[AblateClip, tyro.conf.subcommand("clip")]
    | Annotated[AblateAlpha, tyro.conf.subcommand("alpha")]
)


@dataclass
class Ablate:
    """The MuJoCo ablations of Appendix D (clip of SAC+BIRIS, alpha of TD3+BIRIS)."""

    which: tyro.conf.OmitArgPrefixes[AblateCommand]

    def run(self) -> str:
        return self.which.run()
