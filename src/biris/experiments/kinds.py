"""The experiments a sweep can run: one ``Kind`` each, with typed parameters.

A kind turns a parameter dict and a seed group into a ``JobResult``: per-run metrics
(``variant``, ``seed``, ``name``, ``value``) and curves (the same plus ``step``). Its
``version`` enters every job id: bump it when a change alters the numbers a job gives,
and the store re-runs those jobs instead of mixing old and new results.

- ``table1``: one (task, m) cell of Table 1 for a seed group (the MiniGrid harness);
  variants are the methods PG+IS, PG+WIS, PG+IS+BIRIS, PG+WIS+BIRIS.
- ``mujoco``: one ``ExperimentConfig`` (SAC/TD3 x replay x BIRIS) for a seed group.
- ``synthetic``: deterministic numbers with an optional sleep, no JAX: checks a backend
  or a cluster (and the store's kill safety) in seconds.

Heavy modules (JAX, MuJoCo) are imported inside ``run`` so that a worker, or a sweep
that only reads its file, does not pay for them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biris._checks import F32_MAX, MAX_LR, check_int, check_real
from biris.errors import InputError

Progress = Callable[[float, str], None]  # (fraction done, message)


@dataclass
class JobResult:
    """What a job hands back to the runner, which writes it to the store in one go."""

    metrics: list[tuple[str, int, str, float]] = field(default_factory=list)
    curves: list[tuple[str, int, str, int, float]] = field(default_factory=list)
    info: dict = field(default_factory=dict)


class Kind:
    name: str = ""
    version: str = "1"
    params: type  # a dataclass whose fields are the parameters, with their defaults
    exclude: tuple[str, ...] = ()

    def param_names(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self.params) if f.name not in self.exclude]

    def normalise(self, params: dict) -> dict:
        """Defaults filled in and every value checked (ValueError naming the field)."""
        raise NotImplementedError

    def label(self, params: dict) -> str:
        return self.name

    def check_seeds(self, seeds: Sequence[int]) -> None:
        for s in seeds:
            check_int("seed", s, minimum=0)

    def run(self, params: dict, seeds: tuple[int, ...], context: JobContext) -> JobResult:
        raise NotImplementedError


@dataclass
class JobContext:
    """Where a job may keep a checkpoint, and how it reports progress."""

    checkpoint_dir: str | None = None
    progress: Progress | None = None

    def report(self, fraction: float, message: str = "") -> None:
        if self.progress is not None:
            self.progress(fraction, message)


# ---- table1 ------------------------------------------------------------------------


@dataclass(frozen=True)
class Table1Params:
    task: str = "MiniGrid-Empty-5x5-v0"
    m: int = 30
    recipe: str = "paper"
    """paper: the methods named in ``methods``; tradeoff: BIRIS over ``alphas`` and the
    remedies without it (``step_counts`` fewer steps, ``lrs`` smaller lr), both estimators."""
    methods: tuple[str, ...] = ("PG+IS", "PG+WIS", "PG+IS+BIRIS", "PG+WIS+BIRIS")
    alpha: float = 0.1
    lr: float = 1e-4
    steps: int = 20
    alphas: tuple[float, ...] = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
    step_counts: tuple[int, ...] = (1, 2, 5, 10)
    lrs: tuple[float, ...] = (1e-5, 2e-5, 5e-5)
    init: str = "torch"
    sampler: str = "tables"
    delta: float = 0.05
    layout_seed: int | None = None
    checkpoints: tuple[int, ...] | None = None
    """paper recipe only: evaluate the same training runs after each of these step counts
    (the methods' ``steps`` are then ignored); variants are named ``method@steps``."""


RECIPES = ("paper", "tradeoff")
# parameters a recipe does not read: left out of its jobs (and so of their ids)
_UNUSED = {"paper": ("alphas", "step_counts", "lrs"), "tradeoff": ("methods", "alpha")}


TABLE1_METRICS = ("j", "j_hat", "j_hat_is", "j_hat_wis", "p_goal", "eps1", "eps2", "ess",
                  "bound", "bound_held", "j_behavior", "buffer_return")  # fmt: skip


class Table1Kind(Kind):
    name = "table1"
    version = "1"
    params = Table1Params

    def normalise(self, params: dict) -> dict:
        from biris.gridworld.commands import check_tasks
        from biris.gridworld.harness import INITS, SAMPLERS, paper_methods

        listed = ("methods", "alphas", "step_counts", "lrs", "checkpoints")
        tuples = {k: tuple(params[k]) for k in listed if params.get(k) is not None}
        p = Table1Params(**{**params, **tuples})
        if p.recipe not in RECIPES:
            raise InputError(f"recipe must be one of {RECIPES}, got {p.recipe!r}")
        if p.recipe == "tradeoff":
            for a in p.alphas:
                check_real("alphas", a, low=0.0, high=F32_MAX)
            for n in p.step_counts:
                check_int("step_counts", n, minimum=0)
            for lr in p.lrs:
                check_real("lrs", lr, low=0.0, high=MAX_LR)
        check_int("m", p.m, minimum=2)
        check_int("steps", p.steps, minimum=0)
        check_real("alpha", p.alpha, low=0.0, high=F32_MAX)
        check_real("lr", p.lr, low=0.0, high=MAX_LR)
        check_real("delta", p.delta, low=0.0, high=1.0, low_open=True, high_open=True)
        if p.init not in INITS:
            raise InputError(f"init must be one of {INITS}, got {p.init!r}")
        if p.sampler not in SAMPLERS:
            raise InputError(f"sampler must be one of {SAMPLERS}, got {p.sampler!r}")
        known = [mt.name for mt in paper_methods()]
        if p.recipe == "paper" and (not p.methods or any(m not in known for m in p.methods)):
            raise InputError(f"methods must be a non-empty subset of {known}, got {p.methods}")
        check_tasks([p.task], p.layout_seed)
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(p).items()}
        if p.checkpoints is not None:
            if p.recipe != "paper":
                raise InputError("checkpoints go with recipe = 'paper'")
            cks = [check_int("checkpoint", c, minimum=1) for c in p.checkpoints]
            if not cks or cks != sorted(set(cks)):
                raise InputError(f"checkpoints must be increasing step counts, got {cks}")
        for k in _UNUSED[p.recipe] + (("checkpoints",) if p.checkpoints is None else ()):
            d.pop(k)
        return d

    def label(self, params: dict) -> str:
        return f"{params['task']} m={params['m']}"

    def methods(self, params: dict):
        from biris.gridworld.commands import sweep_methods
        from biris.gridworld.harness import paper_methods

        if params.get("recipe", "paper") == "tradeoff":
            alphas = tuple(params["alphas"])
            alphas = alphas if 0.0 in alphas else (0.0, *alphas)  # the base recipe anchors both
            return tuple(sweep_methods(("is", "wis"), alphas, params["step_counts"],
                                       params["lrs"], params["lr"], params["steps"]))  # fmt: skip
        all_ = paper_methods(alpha=params["alpha"], lr=params["lr"], steps=params["steps"])
        return tuple(mt for mt in all_ if mt.name in params["methods"])

    def run(self, params, seeds, context) -> JobResult:
        from biris.gridworld.harness import run_cell

        context.report(0.0, f"{self.label(params)}, seeds {seeds[0]}..{seeds[-1]}")
        cks = params.get("checkpoints")
        cells = run_cell(params["task"], params["m"], seeds, self.methods(params),
                         init=params["init"], sampler=params["sampler"], delta=params["delta"],
                         layout_seed=params["layout_seed"], checkpoints=cks)  # fmt: skip
        out = JobResult()
        for n, cell in zip([None] if cks is None else cks, [cells] if cks is None else cells):
            for i, mt in enumerate(cell.methods):
                variant = mt.name if n is None else f"{mt.name}@{n}"
                for k, seed in enumerate(cell.seeds):
                    for name in TABLE1_METRICS:
                        arr = getattr(cell, name)
                        v = arr[k] if arr.ndim == 1 else arr[i, k]
                        out.metrics.append((variant, seed, name, float(v)))
        return out


# ---- mujoco ------------------------------------------------------------------------


def _experiment_config_type():
    from biris.agents.config import ExperimentConfig

    return ExperimentConfig


def diverged_records(info: dict, seeds) -> list[dict]:
    """The seeds of a mujoco job that stopped on a NaN or infinite loss: one entry per
    stop, its ``seeds`` those it stopped. Jobs recorded before seeds could stop singly hold
    one entry (a dict, not a list), which stopped every seed of the job (``seeds``)."""
    d = info.get("diverged")
    if not d:
        return []
    if isinstance(d, dict):
        return [d | {"seeds": list(seeds)}]
    return list(d)


def diverged_text(d: dict) -> str:
    """One line for a seed recorded as diverged (an entry of ``diverged_records``)."""
    kept = (f"evaluations to step {d['last_eval']} kept" if d.get("last_eval") is not None
            else "no evaluation before it")  # fmt: skip
    return (
        f"seed {d['seed']}: {d['loss']} became {d['value']} at step "
        f"{d['step']} (update {d['update']}); {kept}"
    )


class MujocoKind(Kind):
    name = "mujoco"
    version = "1"
    exclude = ("seeds", "seed")
    # Config fields added after version 1, with the default that computes what version 1
    # did: left out of the parameters (and so of the job id) at that default, so that jobs
    # finished before the field existed keep their ids.
    added = {"biris_space": "action"}

    @property
    def params(self):  # the ExperimentConfig dataclass (imported lazily)
        return _experiment_config_type()

    def config(self, params: dict, seeds: Sequence[int] = (0,)):
        cls = _experiment_config_type()
        p = dict(params)
        if "hidden" in p:
            p["hidden"] = tuple(p["hidden"])
        return cls(**p, seed=seeds[0], seeds=len(seeds))

    def normalise(self, params: dict) -> dict:
        from biris.agents.envs import task_spec

        cfg = self.config(params).validate()
        spec = task_spec(cfg.env)  # unknown task, or one without Box spaces: fail now
        cfg.check_memory(spec.obs_dim, spec.act_dim)
        d = dataclasses.asdict(cfg)
        d.pop("seed")
        d.pop("seeds")
        d["hidden"] = list(cfg.hidden)
        for name, default in self.added.items():
            if d[name] == default:
                del d[name]
        return d

    def label(self, params: dict) -> str:
        cfg = self.config(params)
        if cfg.biris_alpha > 0 and cfg.algo == "sac":  # how SAC's ratio is clipped, if not
            notes = [cfg.biris_space] * (cfg.biris_space != "action")  # the paper's way
            notes += ["no clip"] * (not cfg.biris_clip)
            if notes:
                return f"{cfg.name} ({', '.join(notes)})"
        return cfg.name

    def check_seeds(self, seeds):
        super().check_seeds(seeds)
        if list(seeds) != list(range(seeds[0], seeds[0] + len(seeds))):
            raise InputError(f"a mujoco job trains consecutive seeds, got the group {seeds}")

    def run(self, params, seeds, context) -> JobResult:
        from pathlib import Path

        from biris.agents.training import (
            CHECKPOINT_FILE,
            EVAL_FIELDS,
            NonFiniteLossError,
            Trainer,
        )

        cfg = self.config(params, seeds)
        ck = context.checkpoint_dir
        if ck is not None and (Path(ck) / CHECKPOINT_FILE).exists():
            trainer = Trainer.resume(ck)
        else:
            try:
                trainer = Trainer(cfg, checkpoint_dir=ck)
            except ValueError:  # a task without MuJoCo snapshots: run without checkpoints
                if ck is None:
                    raise
                trainer = Trainer(cfg)
        chunk = max(1000, cfg.steps // 200)
        start = time.perf_counter()
        try:
            while trainer.step < cfg.steps:
                trainer.run(until=trainer.step + chunk)
                last = (np.nanmean(trainer.curves["return_mean"][-1]) if trainer.eval_steps
                        else math.nan)  # fmt: skip
                rate = trainer.step / max(time.perf_counter() - start, 1e-9)
                context.report(trainer.step / cfg.steps,
                               f"{cfg.name} {cfg.env} step {trainer.step}/{cfg.steps} "
                               f"{rate:.0f} steps/s, last eval {last:.1f}")  # fmt: skip
        except NonFiniteLossError:
            # every seed stopped: a result, not a failure, like a seed that stopped alone;
            # the evaluations up to there are what it achieved (its best return stands),
            # and the report marks it and the steps it lacks
            pass
        result = trainer.result()
        out = JobResult(info={"wall_s": result.wall_s, "steps_per_s": result.steps_per_s})
        if result.diverged:
            out.info["diverged"] = result.diverged
        ret = np.asarray(result.curves["return_mean"])
        reached = ~np.isnan(ret)  # a stopped seed has no evaluation after its stop
        for name in EVAL_FIELDS:
            curve = np.asarray(result.curves[name])
            for k, seed in enumerate(result.seeds):
                for j, step in enumerate(result.eval_steps):
                    if reached[k, j]:
                        out.curves.append((cfg.name, seed, name, int(step),
                                           float(curve[k, j])))  # fmt: skip
        for k, seed in enumerate(result.seeds):
            if reached[k].any():
                out.metrics.append((cfg.name, seed, "best_return", float(ret[k, reached[k]].max())))
            if not trainer.stopped[k]:  # a seed stopped early has no final return
                out.metrics.append((cfg.name, seed, "final_return", float(ret[k, -1])))
                err = float(np.asarray(result.curves["reuse_error"])[k, -1])
                out.metrics.append((cfg.name, seed, "final_reuse_error", err))
        return out


# ---- synthetic ---------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticParams:
    mean: float = 0.0
    """Centre of the numbers drawn."""
    n_metrics: int = 3
    curve_points: int = 20
    sleep_s: float = 0.0
    """Seconds each job sleeps (spread over its curve points)."""
    fail: bool = False
    """Raise an error instead of returning (to see a failed job recorded)."""


class SyntheticKind(Kind):
    name = "synthetic"
    version = "1"
    params = SyntheticParams

    def normalise(self, params: dict) -> dict:
        p = SyntheticParams(**params)
        check_real("mean", p.mean)
        check_int("n_metrics", p.n_metrics, minimum=0)
        check_int("curve_points", p.curve_points, minimum=0)
        check_real("sleep_s", p.sleep_s, low=0.0)
        if not isinstance(p.fail, bool):
            raise InputError(f"fail must be true or false, got {p.fail!r}")
        return dataclasses.asdict(p)

    def label(self, params: dict) -> str:
        return f"synthetic mean={params['mean']:g}"

    def run(self, params, seeds, context) -> JobResult:
        if params["fail"]:
            raise RuntimeError(f"synthetic failure (fail = true), seeds {list(seeds)}")
        out = JobResult()
        n = params["curve_points"]
        for seed in seeds:
            rng = np.random.default_rng([seed, int(abs(params["mean"]) * 1000) % 2**31])
            for i in range(params["n_metrics"]):
                out.metrics.append(("x", seed, f"m{i}", float(params["mean"] + rng.normal())))
            for step in range(n):
                out.curves.append(("x", seed, "y", step, float(rng.normal())))
        steps = max(n, 1)
        for i in range(steps):
            time.sleep(params["sleep_s"] / steps)
            context.report((i + 1) / steps, "synthetic")
        return out


KINDS: dict[str, Any] = {"table1": Table1Kind, "mujoco": MujocoKind, "synthetic": SyntheticKind}


def get_kind(name: str) -> Kind:
    if name not in KINDS:
        raise InputError(f"kind must be one of {sorted(KINDS)}, got {name!r}")
    return KINDS[name]()


def execute(job: dict, checkpoint_dir: str | None = None, progress: Progress | None = None):
    """Run one job (``Job.to_json()`` form) in this process; returns a ``JobResult``.

    A top-level function, so process pools and Ray can ship it to a worker.
    """
    kind = get_kind(job["kind"])
    start = time.perf_counter()
    result = kind.run(job["params"], tuple(job["seeds"]), JobContext(checkpoint_dir, progress))
    result.info.setdefault("wall_s", time.perf_counter() - start)
    return result
