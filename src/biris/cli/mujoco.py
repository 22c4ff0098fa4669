"""``biris train``, ``biris evaluate``, ``biris table2`` and ``biris ablate ...``.

``train`` runs one config through the run driver (``biris.agents.driver``), the same one
a sweep's ``mujoco`` jobs use; ``--store`` records the run so that ``biris report`` shows
it. ``table2`` and ``ablate`` run their shipped sweeps (``sweeps/table2.toml``,
``ablate_clip.toml``, ``ablate_alpha.toml``) with the flags applied and write the report.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import tyro

from biris._checks import check_int
from biris._format import Output, markdown_table
from biris._format import format_mean_std as _pm
from biris.agents.config import DEFAULT_BIRIS_ALPHA, BirisSpace, ExperimentConfig, ExperimentFields
from biris.agents.result import diverged_text
from biris.cli._pipeline import (
    flag_overrides,
    listed,
    run_and_report,
    shipped_spec,
    sweep_of,
    write_rows_csv,
)
from biris.cli._preflight import OutputPath, preflight
from biris.experiments.overrides import format_override
from biris.experiments.sweep import expand
from biris.published import PAPER_TABLE2_TASKS

if TYPE_CHECKING:
    from biris.agents.result import RunResult
# training (JAX) is imported where it runs: parsing arguments needs none


def _diverged_lines(result: RunResult) -> list[str]:
    """One line per seed of ``result`` that stopped on a NaN or infinite loss."""
    c = result.config
    return [f"{c.name} on {c.env} diverged: {diverged_text(d)}" for d in result.diverged]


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


def record_run(store: Path, result: RunResult) -> str:
    """Record a finished run in ``store`` as a sweep of one job (layout ``curves``), as
    ``biris sweep`` would have; returns the sweep's name."""
    from biris._provenance import git_revision
    from biris.agents.kind import MujocoKind, mujoco_job_result
    from biris.experiments.store import Store

    cfg = result.config
    params = MujocoKind().params_of(cfg)
    name = f"train-{cfg.name.replace('+', '-')}-{cfg.env}"
    spec = {
        "name": name,
        "kind": "mujoco",
        "layout": "curves",
        "seeds": list(result.seeds),
        "seed_group": len(result.seeds),
        "fixed": params,
        "description": f"`biris train` of {cfg.name} on {cfg.env}.",
    }
    sweep = expand(spec, source="biris train")
    with Store(store) as st:
        st.add_sweep(sweep)
        st.record(sweep.jobs[0], mujoco_job_result(result), git_revision())
    return name


@dataclass
class Train:
    """Train one algorithm x replay x BIRIS config on one task, N seeds in one process."""

    config: tyro.conf.OmitArgPrefixes[ExperimentFields]
    store: Path | None = None
    """Record the run in this results store (created if missing): `biris report STORE`
    then shows its curves, best return and reuse error."""
    save_policy: Path | None = None
    """Save the trained actors (one per seed) to this file (msgpack; `biris evaluate`)."""
    checkpoint_dir: Path | None = None
    """Write checkpoints here (every --checkpoint-every steps, else at each evaluation)."""
    resume: bool = False
    """Continue the run saved in --checkpoint-dir (its config is used; other options ignored)."""
    progress: bool = True
    """Show the progress on stderr (steps, steps/s, ETA, last evaluation): a bar on a
    terminal, one plain line per evaluation in a log file or pipe."""
    tensorboard: Path | None = None
    """Write TensorBoard scalars here (seed_<s>/ per seed; needs the tensorboard extra): the
    evaluations, and every --log-every steps the losses, the BIRIS penalty and the returns
    of the training episodes."""
    log_every: int = 1000
    """With --tensorboard: write the training scalars every this many steps."""

    def outputs(self) -> list[OutputPath]:
        """What the run writes (with --resume, --checkpoint-dir is read, then written)."""
        return [
            OutputPath("--save-policy", self.save_policy),
            OutputPath("--store", self.store, "store"),
            OutputPath("--checkpoint-dir", self.checkpoint_dir, "folder"),
            OutputPath("--tensorboard", self.tensorboard, "folder"),
        ]

    def run(self) -> str | Output:
        check_int("log_every", self.log_every, minimum=1)
        # resuming trains the checkpoint's config: the one given is not read, nor checked
        cfg = ExperimentConfig() if self.resume else ExperimentConfig.of(self.config)
        preflight(self.outputs())  # every output checked before hours of training
        if not self.resume and cfg.steps <= cfg.warmup:
            print(
                f"biris: warning: --steps {cfg.steps} does not exceed the warm-up of "
                f"{cfg.warmup} uniform random steps: the actor never learns (lower --warmup "
                "or raise --steps)",
                file=sys.stderr,
            )
        from biris.agents.driver import make_trainer, train_to_end  # JAX: after the checks

        trainer = make_trainer(
            cfg,
            checkpoint_dir=self.checkpoint_dir,
            resume=self.resume,
            progress=self.progress,
            tensorboard_dir=self.tensorboard,
        )
        trainer.log_every = self.log_every
        result = train_to_end(trainer)
        lines = _diverged_lines(result)
        for line in lines:  # a seed stopped: the evaluations before it count
            print(f"biris: {line}", file=sys.stderr)
        c = result.config
        tail = []
        if self.save_policy is not None:
            from biris.agents.saved_policy import save_policy

            save_policy(self.save_policy, c, result.seeds, trainer.state.actor)
            tail.append(f"saved the policy to {self.save_policy}")
        if self.store is not None:
            tail.append(f"recorded as sweep {record_run(self.store, result)} in {self.store}")
        stops = ", ".join(f"seed {d['seed']} stopped at step {d['step']}" for d in result.diverged)
        head = (
            f"{c.name} on {c.env}, seeds {result.seeds[0]}..{result.seeds[-1]}, {c.steps} "
            f"steps{f' ({stops})' if stops else ''} "
            f"({result.steps_per_s:.0f} steps/s per seed), {c.eval_episodes} test episodes "
            "per evaluation. Reuse error = mean Q(s, pi(s)) over buffer states - discounted "
            "MC return of the test episodes (Sec. 4.3); (s0): Q at the test start states."
        )
        mark = " (diverged)" if result.diverged else ""
        figures = (
            f"Best return (max over the evaluations after the warm-up of the across-seed "
            f"mean, std at that point): {_pm(result.table2_figure())}{mark}; mean of each "
            f"seed's best: {_pm(result.best_per_seed())}{mark}"
        )
        text = "\n\n".join([head, curve_table(result), figures, *tail])
        if not lines:
            return text
        rule = (
            "Stopped on a NaN or infinite loss (the figures above are of the evaluations "
            "before it; '(diverged)' marks them):"
        )
        return Output("\n".join([text, "", rule, *(f"- {line}" for line in lines)]), 1)


@dataclass
class Evaluate:
    """Test a saved policy (`biris train --save-policy`, `Policy.save`): deterministic episodes."""

    file: tyro.conf.Positional[Path]
    """The saved policy."""
    env: str | None = None
    """Task to test on: a registered id, or a dotted path module:factory to a function or
    env class of one's own (installed or on PYTHONPATH). Default: the env the file records
    (its task id, or the factory it was trained with)."""
    episodes: int = 10
    """Test episodes per saved seed."""
    seed: int = 0
    """Seed of the episodes' starts."""

    def outputs(self) -> list[OutputPath]:
        return []  # it only reads

    def run(self) -> str:
        check_int("episodes", self.episodes, minimum=1)
        check_int("seed", self.seed, minimum=0)
        from biris.agents.policy import Policy, evaluate_policy

        policy = Policy.load(self.file)
        rewards, _ = evaluate_policy(
            policy, self.env, self.episodes, return_episode_rewards=True, seed=self.seed
        )
        returns = np.asarray(rewards).reshape(len(policy.seeds), self.episodes)
        rows = [
            {"seed": s, "return mean": float(r.mean()), "return std": float(r.std())}
            for s, r in zip(policy.seeds, returns)
        ]
        env = self.env or policy.env.name
        tested = returns[np.isfinite(returns).all(axis=1)]  # a diverged actor's row is NaN
        skipped = len(returns) - len(tested)
        note = f" (the {skipped} seed(s) with NaN weights are not tested)" if skipped else ""
        return (
            f"{policy.config.name} on {env}, {self.episodes} episodes per seed: return "
            f"{_pm((float(tested.mean()), float(tested.std())))} over all "
            f"{tested.size} episodes{note}\n\n{markdown_table(rows, digits=2)}"
        )


@dataclass
class Budget:
    """Budget and size of every run of a grid (the rest are the shipped sweep's)."""

    steps: int = 1_000_000
    """Environment steps per seed."""
    seeds: int = 10
    """Seeds per config."""
    seed_group: int = 1
    """Seeds per job, trained together in one process (CPU: 1; GPU: all of a config's)."""
    warmup: int | None = None
    """Random warm-up steps (None: the shipped sweep's, Tianshou's 10k for SAC and 25k for
    TD3)."""
    batch_size: int = 256
    buffer_size: int = 1_000_000
    hidden: tuple[int, ...] = (256, 256)
    eval_every: int = 5_000
    eval_episodes: int = 10
    store: Path | None = None
    """Results store: finished runs there are skipped, so the command resumes (default: a
    temporary store, gone when the command ends)."""
    workers: int | None = None
    """Runs at once (default: the number of cores)."""
    progress: bool = True
    """Show the progress line on stderr."""

    def overrides(self, shipped: str) -> list[str]:
        """The budget's flags as overrides of the shipped sweep ``shipped``: each not at its
        default, the warm-up also over a [[variant]]'s own."""
        sizes = ("steps", "batch_size", "buffer_size", "hidden", "eval_every", "eval_episodes")
        sets = flag_overrides(self, ("seeds", "seed_group", *sizes))
        if self.warmup is not None:
            sets.append(format_override("warmup", self.warmup))
            for i, v in enumerate(shipped_spec(shipped).get("variant", []), 1):
                if "warmup" in v:
                    sets.append(format_override(f"variant{i}.warmup", self.warmup))
        return sets

    def outputs(self, out: Path) -> list[OutputPath]:
        """What a grid command writes: its report folder ``out`` and the store."""
        return [OutputPath("--out", out, "folder"), OutputPath("--store", self.store, "store")]

    def finish(self, shipped: str, overrides: list[str], source: str, out: Path, csv_rows) -> str:
        sweep = sweep_of(shipped, overrides, source)  # every job checked first
        text, data, written = run_and_report(
            sweep,
            outputs=self.outputs(out),
            store=self.store,
            out=out,
            workers=self.workers,
            progress=self.progress,
            command=source,
        )
        rows = csv_rows(data)
        if rows:
            written.append(write_rows_csv(rows, out / f"{sweep.name}.csv"))
        return text + "\nwrote " + ", ".join(str(p) for p in written)


def _csv_rows(table: dict) -> list[dict]:
    """A section's {label: {field: value}} figures as CSV rows (lists joined by spaces)."""

    def cell(v):
        return " ".join(map(str, v)) if isinstance(v, list | tuple) else v

    rows = [
        {"row": k, **{f: cell(v) for f, v in d.items() if not isinstance(v, dict)}}
        for k, d in table.items()
    ]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return [{k: r.get(k, "") for k in keys} for r in rows]


@dataclass
class Table2:
    """Table 2: SAC, SAC+PER, SAC+BIRIS, TD3, TD3+PER, TD3+BIRIS on the MuJoCo tasks."""

    budget: tyro.conf.OmitArgPrefixes[Budget]
    envs: tuple[str, ...] = PAPER_TABLE2_TASKS
    """Tasks (columns)."""
    biris_alpha: float = DEFAULT_BIRIS_ALPHA
    """alpha of the +BIRIS rows."""
    biris_space: BirisSpace = "action"
    """SAC+BIRIS: clip the densities of the action (the paper's formula) or of u = atanh(a)."""
    out: Path = Path("out/table2")
    """Output folder: report.md, report.html, summary.json, table2.csv, figures/."""

    def outputs(self) -> list[OutputPath]:
        return self.budget.outputs(self.out)

    def run(self) -> str:
        sets = self.budget.overrides("table2")
        envs = listed("--envs", self.envs)
        if tuple(envs) != Table2.envs:
            sets.append(format_override("env", envs))
        for i, v in enumerate(shipped_spec("table2")["variant"], 1):
            if v.get("biris_alpha", 0) > 0:  # the +BIRIS rows take the alpha and SAC's space
                if self.biris_alpha != Table2.biris_alpha:
                    sets.append(format_override(f"variant{i}.biris_alpha", self.biris_alpha))
                if v["algo"] == "sac" and self.biris_space != "action":
                    sets.append(format_override(f"variant{i}.biris_space", self.biris_space))
        return self.budget.finish(
            "table2", sets, "biris table2", self.out, lambda data: _csv_rows(data.get("table2", {}))
        )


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
    out: Path = Path("out/ablate_clip")
    """Output folder: report.md, report.html, summary.json, ablate-clip.csv, figures/."""

    def outputs(self) -> list[OutputPath]:
        return self.budget.outputs(self.out)

    def run(self) -> str:
        sets = self.budget.overrides("ablate_clip")
        betas = listed("--betas", self.betas)
        if tuple(betas) != AblateClip.betas:
            sets.append(format_override("biris_beta", betas))
        sets += flag_overrides(self, ("env", "biris_alpha", "biris_space"))
        return self.budget.finish(
            "ablate_clip",
            sets,
            "biris ablate clip",
            self.out,
            lambda data: _csv_rows(data.get("ablation", {})),
        )


@dataclass
class AblateAlpha:
    """Appendix D: TD3+BIRIS with alpha in {0.01, 0.05, 0.1}."""

    budget: tyro.conf.OmitArgPrefixes[Budget]
    alphas: tuple[float, ...] = (0.01, 0.05, 0.1)
    """BIRIS weights alpha (each >= 0)."""
    env: str = "HalfCheetah-v5"
    biris_sigma: float = 1.0
    """Sigma of the Gaussian ratio (1 = the paper's formula)."""
    out: Path = Path("out/ablate_alpha")
    """Output folder: report.md, report.html, summary.json, ablate-alpha.csv, figures/."""

    def outputs(self) -> list[OutputPath]:
        return self.budget.outputs(self.out)

    def run(self) -> str:
        sets = self.budget.overrides("ablate_alpha")
        alphas = listed("--alphas", self.alphas)
        if tuple(alphas) != AblateAlpha.alphas:
            sets.append(format_override("biris_alpha", alphas))
        sets += flag_overrides(self, ("env", "biris_sigma"))
        return self.budget.finish(
            "ablate_alpha",
            sets,
            "biris ablate alpha",
            self.out,
            lambda data: _csv_rows(data.get("ablation", {})),
        )


AblateCommand = (
    Annotated[AblateClip, tyro.conf.subcommand("clip")]
    | Annotated[AblateAlpha, tyro.conf.subcommand("alpha")]
)


@dataclass
class Ablate:
    """The MuJoCo ablations of Appendix D (clip of SAC+BIRIS, alpha of TD3+BIRIS)."""

    which: tyro.conf.OmitArgPrefixes[AblateCommand]

    def outputs(self) -> list[OutputPath]:
        return self.which.outputs()

    def run(self) -> str:
        return self.which.run()
