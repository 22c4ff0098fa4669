"""The job kind of the MuJoCo experiments: one ``ExperimentConfig`` (SAC/TD3 x replay x
BIRIS) for a seed group, and what the store keeps of a training run.

Training (JAX, MuJoCo) is imported inside ``run``, so that a sweep that only reads its file
does not pay for it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from biris.agents.config import ExperimentConfig
from biris.agents.result import EVAL_FIELDS, diverged_text
from biris.errors import InputError
from biris.experiments.kinds import JobResult, Kind, RateBasis


class MujocoKind(Kind):
    """The kind ``mujoco``: one ``ExperimentConfig`` (SAC/TD3 x replay x BIRIS) for a seed group."""

    name = "mujoco"
    version = "1"
    params = ExperimentConfig
    exclude = ("seeds", "seed")
    # Config fields added after version 1, with the default that computes what version 1
    # did: left out of the parameters (and so of the job id) at that default, so that jobs
    # finished before the field existed keep their ids.
    added = {"biris_space": "action"}

    def config(self, params: dict, seeds: Sequence[int] = (0,)):
        """The ``ExperimentConfig`` of a job.

        Args:
          params: the job's parameters.
          seeds: its seed group (consecutive).

        Returns:
          The config, training ``len(seeds)`` seeds from ``seeds[0]``.
        """
        p = dict(params)
        if "hidden" in p:
            p["hidden"] = tuple(p["hidden"])
        return ExperimentConfig(**p, seed=seeds[0], seeds=len(seeds))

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

        cfg = self.config(params)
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

    def rate_basis(self, params: dict) -> RateBasis:
        """A run's time is its steps over the steps/s of done runs with the same widths and
        batch size (of the same task, where any is done).

        Args:
          params: the job's normalised parameters.

        Returns:
          The ``RateBasis``.
        """
        like = (tuple(params.get("hidden") or ()), params.get("batch_size"))
        return RateBasis(params.get("steps", 0), like, params.get("env"))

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
