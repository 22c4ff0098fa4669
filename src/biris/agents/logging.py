"""TensorBoard scalars of a training run (``Trainer(tensorboard_dir=...)``), one run
folder ``seed_<s>`` per seed, written with tensorboardX (the ``tensorboard`` extra)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

from biris.diagnostics import SCALARS
from biris.errors import InputError


class TensorBoardScalars:
    """TensorBoard scalars, one writer (run folder ``seed_<s>``) per seed. At each
    evaluation (``write``): the reuse error, its CI and parts under the names of
    ``biris.diagnostics.SCALARS`` (``reuse/error``, ``reuse/ci_low``, ...: those of the SB3
    callback), the test return also as ``eval/return_mean`` and ``eval/return_std``, and
    ``perf/steps_per_s``. Every ``log_every`` steps (``write_train``): ``train/*`` (the
    latest value of each metric given to ``update``: the losses, the BIRIS penalty, ...)
    and ``train/episode_return`` (the mean return of the training episodes finished since
    the last such point)."""

    def __init__(self, root: str | os.PathLike):
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            raise InputError(
                "TensorBoard scalars need tensorboardX: python -m pip install -e '.[tensorboard]'"
            ) from None
        self.root = Path(root)
        self._writer = SummaryWriter
        self.writers: dict[int, object] = {}
        self.metrics: dict = {}  # the latest value of each metric (TD3: actor steps too)
        self.returns_seen: list[int] | None = None  # training episodes already written

    def _w(self, s: int):
        if s not in self.writers:
            self.writers[s] = self._writer(str(self.root / f"seed_{s}"))
        return self.writers[s]

    def begin(self, train_returns: Sequence[list]) -> None:
        """Start writing a run: before its first ``write_train``, the training episodes
        finished so far (a resumed run's) count as written.

        Args:
          train_returns: each seed's returns of its finished training episodes.
        """
        if self.returns_seen is None:
            self.returns_seen = [len(r) for r in train_returns]

    def update(self, metrics: dict) -> None:
        """Keep the latest value of each metric of an update, for ``write_train``.

        Args:
          metrics: the update's metrics, ``(n_seeds, ...)`` each.
        """
        self.metrics.update(metrics)

    def write(self, seeds, step: int, ev: dict, steps_per_s: float) -> None:
        """Write an evaluation's scalars.

        Args:
          seeds: the run's seeds.
          step: the step of the evaluation.
          ev: ``{field: one value per seed}``, as ``Trainer.evaluate`` gives it.
          steps_per_s: the run's speed so far.
        """
        tags = {field: name for name, field in SCALARS.items() if field != "return_mean"}
        for i, s in enumerate(seeds):
            w = self._w(s)
            for name, values in ev.items():
                w.add_scalar(tags.get(name, f"eval/{name}"), float(np.asarray(values)[i]), step)
            w.add_scalar("reuse/test_return", float(np.asarray(ev["return_mean"])[i]), step)
            w.add_scalar("perf/steps_per_s", steps_per_s, step)

    def write_train(self, seeds, step: int, train_returns: Sequence[list]) -> None:
        """Write the training scalars: the latest metrics and the new episodes' return.

        Args:
          seeds: the run's seeds.
          step: the current step.
          train_returns: each seed's returns of its finished training episodes.
        """
        if self.returns_seen is None:
            self.returns_seen = [0] * len(seeds)
        metrics = jax.device_get(self.metrics)
        for i, s in enumerate(seeds):
            w = self._w(s)
            for name, values in metrics.items():
                v = np.asarray(values)
                if v.ndim >= 1 and v.shape[0] == len(seeds):
                    w.add_scalar(f"train/{name}", float(np.mean(v[i])), step)
            new = train_returns[i][self.returns_seen[i] :]
            if new:
                w.add_scalar("train/episode_return", float(np.mean(new)), step)
            self.returns_seen[i] = len(train_returns[i])

    def close(self) -> None:
        """Write every pending event (tensorboardX's ``flush`` does not wait for its queue)
        and close the writers; a later ``write`` opens new event files in the same folders."""
        for w in self.writers.values():
            w.close()
        self.writers = {}


class RunReports:
    """What a run reports as it goes, each part optional: the progress line
    (``biris._progress.RunProgress``) and the TensorBoard scalars (``TensorBoardScalars``,
    the training ones every ``log_every`` steps).

    Args:
      progress: the progress line, or None.
      tensorboard: the TensorBoard writer, or None.
      log_every: steps between two points of the training scalars.
    """

    def __init__(self, progress, tensorboard: TensorBoardScalars | None, log_every: int):
        self.progress, self.tensorboard, self.log_every = progress, tensorboard, log_every

    def begin(self, train_returns: Sequence[list]) -> None:
        """A ``run()`` starts (TensorBoard: the training episodes already written).

        Args:
          train_returns: each seed's training-episode returns so far.
        """
        if self.tensorboard is not None:
            self.tensorboard.begin(train_returns)

    def stepped(self, step: int, last: bool, seeds, train_returns, metrics=None) -> None:
        """After an env step (and the update it made, if any).

        Args:
          step: the step just taken.
          last: whether it is the run's last step.
          seeds: the run's seeds.
          train_returns: each seed's training-episode returns so far.
          metrics: the update's metrics, None when no update was made.
        """
        if self.tensorboard is not None:
            if metrics is not None:
                self.tensorboard.update(metrics)
            if step % self.log_every == 0 or last:
                self.tensorboard.write_train(seeds, step, train_returns)

    def after_step(self, step: int, rate) -> None:
        """The progress line after a step (and its evaluation or checkpoint, if any).

        Args:
          step: the step just taken.
          rate: ``() -> `` the run's steps/s so far (read only where shown).
        """
        if self.progress is not None:
            self.progress(step, rate())

    def evaluated(self, step: int, ev: dict, seeds, rate) -> None:
        """After an evaluation.

        Args:
          step: the step it was made at.
          ev: its fields, one value per seed.
          seeds: the run's seeds.
          rate: ``() -> `` the run's steps/s so far (read only where shown).
        """
        if self.progress is not None:
            self.progress.evaluated(step, rate(), f"{np.nanmean(ev['return_mean']):.1f}")
        if self.tensorboard is not None:
            self.tensorboard.write(seeds, step, ev, rate())

    def close(self, step: int, rate) -> None:
        """A ``run()`` ends (or stops on an error).

        Args:
          step: the step it reached.
          rate: ``() -> `` the run's steps/s (read only where shown).
        """
        if self.progress is not None:
            self.progress.close(step, rate())
        if self.tensorboard is not None:
            self.tensorboard.close()
