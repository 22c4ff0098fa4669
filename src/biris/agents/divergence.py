"""A seed whose loss became NaN or infinite: the error that names it, and its record.

A trainer of several seeds stops such a seed where its loss went bad (its env, buffer and
evaluations stay put), records it (``NonFiniteLossError.record``, an entry of
``RunResult.diverged``) and trains the others on; once every seed has stopped it raises the
last seed's ``NonFiniteLossError``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or infinite; the message names the seed and the step, and so do
    the attributes ``seed``, ``loss`` (its name), ``value``, ``step`` and ``update``. A
    trainer of several seeds stops that seed there and trains the others on; it raises
    this once no seed is left, with the evaluations done before in ``Trainer.result()``."""

    def __init__(self, message: str, *, seed=None, loss=None, value=None, step=None, update=None):
        super().__init__(message)
        self.seed, self.loss, self.value, self.step, self.update = seed, loss, value, step, update

    def record(self, eval_steps: Sequence[int]) -> dict:
        """What a seed that stopped here records.

        An entry of ``RunResult.diverged`` and of a sweep job's ``info["diverged"]``.

        Args:
          eval_steps: the steps of the evaluations it made before.

        Returns:
          ``{"seed", "seeds", "loss", "value", "step", "update", "last_eval"}``.
        """
        return {
            "seed": self.seed,
            "seeds": [self.seed],
            "loss": self.loss,
            "value": str(self.value),
            "step": self.step,
            "update": self.update,
            "last_eval": eval_steps[-1] if len(eval_steps) else None,
        }


def stop_non_finite(
    losses: dict[str, np.ndarray],
    stopped: np.ndarray,
    diverged: list[dict],
    *,
    seeds: Sequence[int],
    step: int,
    updates: int,
    eval_steps: Sequence[int],
    checkpoint=None,
) -> None:
    """Stop each seed not stopped yet whose loss is NaN or infinite, and record it.

    The losses are gone through in their order; a seed stopped by one is not recorded
    again for the next.

    Args:
      losses: ``{loss name: one value per seed}``, on the host.
      stopped: whether each seed has stopped; set here for the seeds it stops.
      diverged: the records so far; each stopped seed's is appended.
      seeds: the seeds.
      step: the current step.
      updates: the updates so far.
      eval_steps: the steps of the evaluations so far.
      checkpoint: the run's ``CheckpointDir``, named in the message, or None.

    Raises:
      NonFiniteLossError: once every seed has stopped (the last one's).
    """
    for name, values in losses.items():
        for i in np.flatnonzero(~np.isfinite(values) & ~stopped):
            if checkpoint is not None and checkpoint.exists():
                where = f"last good checkpoint: {checkpoint}"
            else:
                where = "no checkpoint"
            err = NonFiniteLossError(
                f"seed {seeds[i]}: {name} became {values[i]} at step {step} "
                f"(update {updates}); {where}",
                seed=int(seeds[i]),
                loss=name,
                value=float(values[i]),
                step=int(step),
                update=int(updates),
            )
            stopped[i] = True
            diverged.append(err.record(eval_steps))
            if stopped.all():
                raise err
