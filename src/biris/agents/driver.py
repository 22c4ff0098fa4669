"""The one driver of a training run: ``biris train``, the ``mujoco`` job kind of a sweep
and a user's own script all go through ``run_training``.

It builds the ``Trainer`` (or resumes it from its checkpoint folder), trains in chunks
so that a caller sees progress, and treats a run whose every seed stopped on a NaN or
infinite loss as a result rather than a failure: the evaluations before the stop are
what it achieved, and ``RunResult.diverged`` says where each seed stopped.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np

from biris.agents.checkpoint import CheckpointDir
from biris.agents.config import ExperimentConfig, check_config
from biris.agents.divergence import NonFiniteLossError
from biris.agents.result import RunResult
from biris.agents.training import Trainer
from biris.errors import InputError

Progress = Callable[[float, str], None]  # (fraction done, message)
"""A progress callback: ``progress(fraction done, message)``."""


def has_checkpoint(checkpoint_dir: str | os.PathLike | None) -> bool:
    """Whether ``checkpoint_dir`` holds a checkpoint to resume from.

    Args:
      checkpoint_dir: a folder or URI, or None.

    Returns:
      False for None or a folder without one.
    """
    return checkpoint_dir is not None and CheckpointDir(checkpoint_dir).exists()


def make_trainer(
    cfg: ExperimentConfig,
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    resume: bool | None = None,
    **trainer_kwargs,
) -> Trainer:
    """The trainer of ``cfg``, or the one saved in ``checkpoint_dir``.

    Args:
      cfg: the run's config.
      checkpoint_dir: where checkpoints are written and read (a folder or a URI), or None.
      resume: True continues the run saved in ``checkpoint_dir`` (its config is used, not
        ``cfg``); False starts afresh; None resumes where a checkpoint exists.
      **trainer_kwargs: passed to ``Trainer`` (``progress`` for its own progress line,
        ``tensorboard_dir``).

    Returns:
      The ``Trainer``, at step 0 or at the checkpoint's step.
    """
    check_config("cfg", cfg)
    if resume is not None and not isinstance(resume, bool):
        raise InputError(f"resume must be True, False or None, got {resume!r}")
    if resume and checkpoint_dir is None:
        raise InputError("resuming needs a checkpoint folder (--checkpoint-dir)")
    if resume or (resume is None and has_checkpoint(checkpoint_dir)):
        return Trainer.resume(checkpoint_dir, **trainer_kwargs)
    return Trainer(cfg, checkpoint_dir=checkpoint_dir, **trainer_kwargs)


def train_to_end(trainer: Trainer, progress: Progress | None = None) -> RunResult:
    """Train to the config's last step.

    Args:
      trainer: the trainer.
      progress: called as ``progress(fraction, message)`` after each chunk of steps (1/200
        of the run, at least 1000 steps).

    Returns:
      The ``RunResult``.
    """
    cfg = trainer.cfg
    chunk = max(1000, cfg.steps // 200)
    start, start_step = time.perf_counter(), trainer.step
    try:
        if progress is None:  # one run: the trainer's own progress bar spans all of it
            trainer.run()
        while trainer.step < cfg.steps:
            trainer.run(until=trainer.step + chunk)
            if progress is not None:
                last = (
                    np.nanmean(trainer.curves["return_mean"][-1])
                    if trainer.eval_steps
                    else math.nan
                )
                rate = (trainer.step - start_step) / max(time.perf_counter() - start, 1e-9)
                progress(
                    trainer.step / cfg.steps,
                    f"{cfg.name} {cfg.env} step {trainer.step}/{cfg.steps} "
                    f"{rate:.0f} steps/s, last eval {last:.1f}",
                )
    except NonFiniteLossError:
        pass  # every seed stopped: the result holds the evaluations before, and why
    return trainer.result()


def run_training(
    cfg: ExperimentConfig,
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    resume: bool | None = None,
    progress: Progress | None = None,
    **trainer_kwargs,
) -> RunResult:
    """``make_trainer`` then ``train_to_end``: ``cfg`` from start (or its checkpoint) to end.

    The one driver of a run: ``biris train`` and a sweep's mujoco jobs both go through it.

    Args:
      cfg: the run's config.
      checkpoint_dir: as in ``make_trainer``.
      resume: as in ``make_trainer``.
      progress: as in ``train_to_end``.
      **trainer_kwargs: passed to ``Trainer``.

    Returns:
      The ``RunResult``.
    """
    if progress is not None and not callable(progress):
        raise InputError(
            f"progress must be a callable (fraction, message) or None, got {progress!r}"
        )
    trainer = make_trainer(cfg, checkpoint_dir=checkpoint_dir, resume=resume, **trainer_kwargs)
    return train_to_end(trainer, progress)
