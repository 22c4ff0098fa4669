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
import difflib
import importlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biris._checks import check_fits, check_int, check_real
from biris.agents.result import EVAL_FIELDS, diverged_text
from biris.errors import InputError
from biris.gridworld.cell import check_cell, paper_methods, sweep_methods, task_mdp

Progress = Callable[[float, str], None]  # (fraction done, message)
"""A progress callback: ``progress(fraction done, message)``."""


@dataclass
class JobResult:
    """What a job hands back to the runner, which writes it to the store in one go.

    - ``metrics``: per-run rows ``(variant, seed, name, value)``;
    - ``curves``: per-run rows ``(variant, seed, name, step, value)``;
    - ``info``: JSON-able facts of the job (``wall_s``, ...), stored with it;
    - ``events``: what happened in the job that its line in the progress display names
      when it ends, each a dict ``{"event": name, "text": one line}`` (more keys may hold
      data), e.g. ``{"event": "diverged", "text": "seed 3: actor loss became nan ..."}``.
      The line reads ``done, diverged (TEXT; TEXT)``, events of one name together.
      Events are shown, not stored: what is to be kept goes into ``info`` as well.
    """

    metrics: list[tuple[str, int, str, float]] = field(default_factory=list)
    curves: list[tuple[str, int, str, int, float]] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)


class Kind:
    """What a job runs. A kind of one's own subclasses this and sets:

    - ``name`` and ``version`` (bump the version when a change alters the numbers a job
      gives: it enters every job id, so the store re-runs those jobs);
    - ``params``: a dataclass whose fields are the parameters, with their defaults;
    - ``normalise(params) -> dict``: the defaults filled in and every value checked
      (raise ``ValueError`` naming the field): called for every job before any runs;
    - ``run(params, seeds, context) -> JobResult``: the job's metrics and curves;
      ``context.report(fraction, message)`` shows progress, ``context.checkpoint_dir``
      (or None) is where it may keep a checkpoint;
    - optionally ``default_workers`` (jobs a local sweep runs at once unless told: None
      for one per core, 1 for jobs that use every core already) and
      ``keeps_checkpoint(params)`` (whether a job is given a checkpoint folder).

    A sweep names it by its dotted path, ``kind = "mypkg.kinds:MyKind"``.
    """

    name: str = ""
    version: str = "1"
    params: type  # a dataclass whose fields are the parameters, with their defaults
    exclude: tuple[str, ...] = ()
    default_workers: int | None = None

    def param_names(self) -> list[str]:
        """The parameters a job of this kind holds: the fields of ``params``, less ``exclude``.

        Returns:
          Their names.
        """
        return [f.name for f in dataclasses.fields(self.params) if f.name not in self.exclude]

    def normalise(self, params: dict) -> dict:
        """Defaults filled in and every value checked (ValueError naming the field).

        Called for every job of a sweep before any runs.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
        raise NotImplementedError

    def label(self, params: dict) -> str:
        """A job's label in the store, the progress line and the report (default: the kind's name).

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        return self.name

    def check_seeds(self, seeds: Sequence[int]) -> None:
        """Check a job's seed group (default: each an int >= 0).

        Args:
          seeds: the seed group.
        """
        for s in seeds:
            check_int("seed", s, minimum=0)

    def keeps_checkpoint(self, params: dict) -> bool:
        """Whether a job keeps a checkpoint (default: no).

        The runner then gives it a folder of its own, ROOT/<job_id>, as
        ``context.checkpoint_dir``, and clears the folder once the job is recorded.

        Args:
          params: the job's normalised parameters.

        Returns:
          True to be given the folder.
        """
        return False

    def run(self, params: dict, seeds: tuple[int, ...], context: JobContext) -> JobResult:
        """Run one job: its metrics and curves.

        ``context.report(fraction, message)`` shows progress; ``context.checkpoint_dir`` (or
        None) is where it may keep a checkpoint.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
        raise NotImplementedError


@dataclass
class JobContext:
    """Where a job may keep a checkpoint, and how it reports progress."""

    checkpoint_dir: str | None = None
    progress: Progress | None = None

    def report(self, fraction: float, message: str = "") -> None:
        """Report progress, if a callback was given.

        Args:
          fraction: the share of the job done, in [0, 1].
          message: a short status.
        """
        if self.progress is not None:
            self.progress(fraction, message)


# ---- table1 ------------------------------------------------------------------------


@dataclass(frozen=True)
class Table1Params:
    """The parameters of a ``table1`` job: one (task, m) MiniGrid cell.

    ``recipe`` picks the methods: ``paper`` (the methods named in ``methods``, at ``alpha``,
    ``lr``, ``steps``) or ``tradeoff`` (``biris.gridworld.cell.sweep_methods``).
    """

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
    remedies: tuple[str, ...] = ()
    """tradeoff recipe only: further recipes as method specs ``"family[:coef]"`` of the
    families registered in ``biris.gridworld.methods`` (e.g. ``"ppo-clip:0.2"``)."""
    init: str = "torch"
    sampler: str = "tables"
    delta: float = 0.05
    layout_seed: int | None = None
    checkpoints: tuple[int, ...] | None = None
    """paper recipe only: evaluate the same training runs after each of these step counts
    (the methods' ``steps`` are then ignored); variants are named ``method@steps``."""


RECIPES = ("paper", "tradeoff")
"""The values of ``Table1Params.recipe``."""
# parameters a recipe does not read: left out of its jobs (and so of their ids)
_UNUSED = {
    "paper": ("alphas", "step_counts", "lrs", "remedies"),
    "tradeoff": ("methods", "alpha"),
}


TABLE1_METRICS = (
    "j",
    "j_hat",
    "j_hat_is",
    "j_hat_wis",
    "p_goal",
    "eps1",
    "eps2",
    "ess",
    "bound",
    "bound_held",
    "j_behavior",
    "buffer_return",
)
"""The per-run metrics a ``table1`` job stores: J, J_hat (own estimator, IS, WIS), Theorem 4's
terms, the behaviour policy's return, and more.
"""


class Table1Kind(Kind):
    """The kind ``table1``: one (task, m) cell of the MiniGrid harness for a seed group.

    Its variants are the methods (``PG+IS``, ..., or the trade-off's recipes).
    """

    name = "table1"
    # 2: the BIRIS penalty acts on every log-weight (no snap of small ones to 0), with
    # the gradient 0 at w = 1
    version = "2"
    params = Table1Params
    default_workers = 1  # a job uses every core through XLA already

    def normalise(self, params: dict) -> dict:
        """The ``Table1Params`` of a job, checked with ``check_cell``; unused fields left out.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
        listed = ("methods", "alphas", "step_counts", "lrs", "remedies", "checkpoints")
        tuples = {k: tuple(params[k]) for k in listed if params.get(k) is not None}
        p = Table1Params(**{**params, **tuples})
        if p.recipe not in RECIPES:
            raise InputError(f"recipe must be one of {RECIPES}, got {p.recipe!r}")
        known = [mt.name for mt in paper_methods()]
        if p.recipe == "paper" and (not p.methods or any(m not in known for m in p.methods)):
            raise InputError(f"methods must be a non-empty subset of {known}, got {p.methods}")
        if p.checkpoints is not None:
            if p.recipe != "paper":
                raise InputError("checkpoints go with recipe = 'paper'")
            for c in p.checkpoints:
                check_int("checkpoint", c, minimum=1)
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(p).items()}
        unused = _UNUSED[p.recipe] + (("checkpoints",) if p.checkpoints is None else ())
        for k in unused + (("remedies",) if not p.remedies and "remedies" in d else ()):
            d.pop(k, None)
        # the one check of a cell's arguments, as run_cell makes it (the methods check
        # their alpha, lr and steps)
        check_cell(
            p.task,
            p.m,
            (0,),
            self.methods(d),
            init=p.init,
            sampler=p.sampler,
            delta=p.delta,
            checkpoints=p.checkpoints,
            layout_seed=p.layout_seed,
        )
        _check_buffer_memory(p)
        return d

    def label(self, params: dict) -> str:
        """``"<task> m=<m>"``.

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        return f"{params['task']} m={params['m']}"

    def methods(self, params: dict):
        """The ``Method`` objects of a job's recipe.

        Args:
          params: the job's normalised parameters.

        Returns:
          The methods, in the order of their variants.
        """
        if params.get("recipe", "paper") == "tradeoff":
            alphas = tuple(params["alphas"])
            alphas = alphas if 0.0 in alphas else (0.0, *alphas)  # the base recipe anchors both
            return tuple(
                sweep_methods(
                    ("is", "wis"),
                    alphas,
                    params["step_counts"],
                    params["lrs"],
                    params["lr"],
                    params["steps"],
                    params.get("remedies", ()),
                )
            )
        all_ = paper_methods(alpha=params["alpha"], lr=params["lr"], steps=params["steps"])
        return tuple(mt for mt in all_ if mt.name in params["methods"])

    def run(self, params, seeds, context) -> JobResult:
        """Run the cell (``biris.gridworld.harness.run_cell``) and store each run's metrics.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
        from biris.gridworld.harness import run_cell

        context.report(0.0, f"{self.label(params)}, seeds {seeds[0]}..{seeds[-1]}")
        cks = params.get("checkpoints")
        cells = run_cell(
            params["task"],
            params["m"],
            seeds,
            self.methods(params),
            init=params["init"],
            sampler=params["sampler"],
            delta=params["delta"],
            layout_seed=params["layout_seed"],
            checkpoints=cks,
        )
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


def _check_buffer_memory(p: Table1Params) -> None:
    """A buffer of ``m`` trajectories of one seed must fit in memory: sampled, each is the
    uniform draws of its steps (float32) and its state-action visit counts (float32, one
    per state-action pair), with room for the copies the gradient steps make."""
    mdp = task_mdp(p.task, p.layout_seed)
    per_trajectory = 2 * (12 * (mdp.max_steps + 1) + 8 * (mdp.n_states * mdp.n_actions + 1))
    check_fits("m", p.m, per_trajectory, f"the buffer of one seed on {p.task}")


# ---- mujoco ------------------------------------------------------------------------


def _experiment_config_type():
    from biris.agents.config import ExperimentConfig

    return ExperimentConfig


class MujocoKind(Kind):
    """The kind ``mujoco``: one ``ExperimentConfig`` (SAC/TD3 x replay x BIRIS) for a seed group."""

    name = "mujoco"
    version = "1"
    exclude = ("seeds", "seed")
    # Config fields added after version 1, with the default that computes what version 1
    # did: left out of the parameters (and so of the job id) at that default, so that jobs
    # finished before the field existed keep their ids.
    added = {"biris_space": "action"}

    @property
    def params(self):  # the ExperimentConfig dataclass (imported lazily)
        """``ExperimentConfig``, imported on first use."""
        return _experiment_config_type()

    def config(self, params: dict, seeds: Sequence[int] = (0,)):
        """The ``ExperimentConfig`` of a job.

        Args:
          params: the job's parameters.
          seeds: its seed group (consecutive).

        Returns:
          The config, training ``len(seeds)`` seeds from ``seeds[0]``.
        """
        cls = _experiment_config_type()
        p = dict(params)
        if "hidden" in p:
            p["hidden"] = tuple(p["hidden"])
        return cls(**p, seed=seeds[0], seeds=len(seeds))

    def normalise(self, params: dict) -> dict:
        """The config's fields, validated, with the task's spaces and the replay memory checked.

        Fields added later at the default that computes what version 1 did are left out, so
        that the ids of jobs finished before them stay the same.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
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
        """The config's name (``sac+biris``), with a note where SAC's ratio is not the paper's.

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        cfg = self.config(params)
        if cfg.biris_alpha > 0 and cfg.algo == "sac":  # how SAC's ratio is clipped, if not
            notes = [cfg.biris_space] * (cfg.biris_space != "action")  # the paper's way
            notes += ["no clip"] * (not cfg.biris_clip)
            if notes:
                return f"{cfg.name} ({', '.join(notes)})"
        return cfg.name

    def check_seeds(self, seeds):
        """A mujoco job trains consecutive seeds in one process.

        Args:
          seeds: the seed group.
        """
        super().check_seeds(seeds)
        if list(seeds) != list(range(seeds[0], seeds[0] + len(seeds))):
            raise InputError(f"a mujoco job trains consecutive seeds, got the group {seeds}")

    def keeps_checkpoint(self, params: dict) -> bool:
        """A job checkpoints every ``checkpoint_every`` steps, if that is set.

        Args:
          params: the job's normalised parameters.

        Returns:
          Whether ``checkpoint_every`` is set.
        """
        return bool(params.get("checkpoint_every"))

    def params_of(self, cfg) -> dict:
        """A config's parameters as a job holds them (normalised; seeds apart).

        Args:
          cfg: an ``ExperimentConfig``.

        Returns:
          The normalised parameters.
        """
        d = dataclasses.asdict(cfg)
        d.pop("seed")
        d.pop("seeds")
        return self.normalise(d)

    def run(self, params, seeds, context) -> JobResult:
        """Train the config (``biris.agents.driver.run_training``), resuming from a checkpoint.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
        from biris.agents.driver import has_checkpoint, make_trainer, train_to_end
        from biris.agents.envs import make_env, supports_snapshot

        cfg = self.config(params, seeds)
        ck = context.checkpoint_dir
        if ck is not None and not supports_snapshot(make_env(cfg.env)):
            ck = None  # a task without exact snapshots runs without checkpoints
        resumed = has_checkpoint(ck)
        trainer = make_trainer(cfg, checkpoint_dir=ck)
        resumed_from = trainer.step if resumed else None
        out = mujoco_job_result(train_to_end(trainer, context.report))
        if resumed_from is not None:  # the step of the checkpoint this run went on from
            out.info["resumed_from"] = resumed_from
        return out


def mujoco_job_result(result) -> JobResult:
    """What the store keeps of a training run.

    Its evaluation curves, each seed's up to where it stopped, and in ``info`` the wall
    time, the speed and the seeds that diverged (each also a ``diverged`` event).

    Args:
      result: the ``RunResult``.

    Returns:
      The ``JobResult``.
    """
    out = JobResult(info={"wall_s": result.wall_s, "steps_per_s": result.steps_per_s})
    if result.diverged:
        out.info["diverged"] = result.diverged
        out.events = [{"event": "diverged", "text": diverged_text(d)} for d in result.diverged]
    name = result.config.name
    ret = np.asarray(result.curves["return_mean"])
    reached = ~np.isnan(ret)  # a stopped seed has no evaluation after its stop
    for field_name in EVAL_FIELDS:
        curve = np.asarray(result.curves[field_name])
        for k, seed in enumerate(result.seeds):
            for j, step in enumerate(result.eval_steps):
                if reached[k, j]:
                    out.curves.append((name, seed, field_name, int(step), float(curve[k, j])))
    return out


# ---- synthetic ---------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticParams:
    """The parameters of a ``synthetic`` job."""

    mean: float = 0.0
    """Centre of the numbers drawn."""
    n_metrics: int = 3
    curve_points: int = 20
    sleep_s: float = 0.0
    """Seconds each job sleeps (spread over its curve points)."""
    fail: bool = False
    """Raise an error instead of returning (to see a failed job recorded)."""


ROW_BYTES = 300
"""Memory of one metric or curve row of a job's result, about: its tuple in the worker, the
pickled copy the runner receives and the store's insert."""


class SyntheticKind(Kind):
    """The kind ``synthetic``: deterministic numbers with an optional sleep, no JAX.

    It checks a backend or a cluster (and the store's kill safety) in seconds.
    """

    name = "synthetic"
    version = "1"
    params = SyntheticParams

    def normalise(self, params: dict) -> dict:
        """The ``SyntheticParams`` of a job, checked.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
        p = SyntheticParams(**params)
        check_real("mean", p.mean)
        for name in ("n_metrics", "curve_points"):  # rows of a seed, held until the job ends
            check_fits(
                name,
                check_int(name, getattr(p, name), minimum=0),
                ROW_BYTES,
                "the rows of one seed",
            )
        check_real("sleep_s", p.sleep_s, low=0.0)
        if not isinstance(p.fail, bool):
            raise InputError(f"fail must be true or false, got {p.fail!r}")
        return dataclasses.asdict(p)

    def label(self, params: dict) -> str:
        """``"synthetic mean=<mean>"``.

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        return f"synthetic mean={params['mean']:g}"

    def run(self, params, seeds, context) -> JobResult:
        """Sleep, then draw the numbers from the seeds.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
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
"""The built-in kinds by name."""


def get_kind(name: str) -> Kind:
    """A built-in kind by name, or a user's own by its dotted path ``"module:Class"``.

    A user's kind is a subclass of ``Kind`` in a module that this process (and every
    worker: installed, or on ``PYTHONPATH``) can import. See ``examples/bandit_kind.py``.

    Args:
      name: ``table1``, ``mujoco``, ``synthetic`` or ``"module:Class"``.

    Returns:
      An instance of the kind.

    Raises:
      InputError: for an unknown name (with the nearest one) or a path that does not import.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"kind must be a name or 'module:Class', got {name!r}")
    if name in KINDS:
        return KINDS[name]()
    module, sep, attr = name.partition(":")
    if not sep:
        close = difflib.get_close_matches(name, list(KINDS), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(
            f"kind must be one of {sorted(KINDS)} or a dotted path "
            f"'module:Class' to a Kind of your own, got {name!r}{hint}"
        )
    try:
        cls = getattr(importlib.import_module(module), attr, None)
    except ImportError as err:
        raise InputError(
            f"kind {name!r}: cannot import module {module!r} ({err}); it must be "
            "installed or on PYTHONPATH"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, Kind)):
        raise InputError(
            f"kind {name!r}: {module}.{attr} must be a subclass of biris.experiments.kinds.Kind"
        )
    return cls()


def execute(job: dict, checkpoint_dir: str | None = None, progress: Progress | None = None):
    """Run one job in this process.

    A top-level function, so process pools and Ray can ship it to a worker.

    Args:
      job: the job in ``Job.to_json()`` form.
      checkpoint_dir: where it may keep a checkpoint, or None.
      progress: its progress callback, or None.

    Returns:
      The ``JobResult``.
    """
    kind = get_kind(job["kind"])
    start = time.perf_counter()
    result = kind.run(job["params"], tuple(job["seeds"]), JobContext(checkpoint_dir, progress))
    result.info.setdefault("wall_s", time.perf_counter() - start)
    return result
