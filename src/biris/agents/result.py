"""The result of a training run as plain data (numpy, no JAX): what the trainer returns,
the store records and the report reads.

- ``RunResult``: evaluation curves per seed, with Table 2's statistics (``table2_figure``,
  ``best``, ``best_per_seed``); every figure counts only the evaluations after the random
  warm-up (``learned``). A run's own result also holds its trained ``policy``;
  ``per_seed()`` splits it into one ``SeedResult`` per seed.
- ``diverged_records`` / ``diverged_text``: the seeds that stopped on a NaN or infinite
  loss, as a job's ``info`` records them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from biris.agents.config import ExperimentConfig

if TYPE_CHECKING:
    from biris.agents.policy import Policy

EVAL_FIELDS = (
    "return_mean",
    "return_std",
    "q_buffer",
    "q_init",
    "mc_return",
    "reuse_error",
    "reuse_error_init",
)
"""The figures of every evaluation: returns, the Q values and MC return of the reuse error."""


@dataclass
class RunResult:
    """Evaluation curves of one run: ``curves[name]`` has shape (n_seeds, n_evals), NaN
    where a seed has no evaluation (it stopped on a NaN loss before that step; each such
    stop is one dict of ``diverged``, its ``seeds`` the seeds it stopped).

    ``steps_per_s``: environment steps per second of each seed over the whole run (its
    steps over the wall time of training, warm-up and evaluations included), the figure
    the progress display shows. ``policy``: the trained actors (``Trainer.result()`` and
    ``run_training`` give them; None for a result read from a store)."""

    config: ExperimentConfig
    seeds: list[int]
    eval_steps: list[int]
    curves: dict[str, np.ndarray]
    wall_s: float = 0.0
    steps_per_s: float = 0.0
    git_revision: str | None = None
    diverged: list[dict] = field(default_factory=list)
    policy: Policy | None = field(default=None, compare=False, repr=False)

    def per_seed(self) -> list[SeedResult]:
        """The run seed by seed.

        Returns:
          One ``SeedResult`` per seed, in order: its curves, best return, stop and policy.
        """
        best = self.best()
        stops = {int(s): d for d in self.diverged for s in d.get("seeds", [d.get("seed")])}
        return [
            SeedResult(
                seed=int(seed),
                eval_steps=list(self.eval_steps),
                curves={k: np.asarray(v)[i] for k, v in self.curves.items()},
                best=float(best[i]),
                diverged=stops.get(int(seed)),
                policy=None if self.policy is None else self.policy.for_seed(int(seed)),
            )
            for i, seed in enumerate(self.seeds)
        ]

    def learned(self) -> np.ndarray:
        """Which evaluations come after the random warm-up (step > warmup).

        Those of an actor that has learned. The ones before test the untrained actor, the same
        for every variant of a seed, so the figures leave them out (docs/results.md, "Rules
        declared after seeing results").

        Returns:
          A boolean mask over the evaluations.
        """
        return np.asarray(self.eval_steps, dtype=np.int64) > self.config.warmup

    def complete(self) -> tuple[list[int], np.ndarray]:
        """The evaluations after the warm-up that every seed reached.

        Returns:
          ``(steps, return_mean[:, those])``.
        """
        r = np.asarray(self.curves["return_mean"])
        keep = ~np.isnan(r).any(axis=0) & self.learned()
        return [t for t, k in zip(self.eval_steps, keep) if k], r[:, keep]

    def table2_figure(self) -> tuple[float, float]:
        """Tianshou's figure: the max over evaluations of the across-seed mean return.

        Over the evaluations after the warm-up that every seed reached.

        Returns:
          ``(mean, std)``: that mean, and the across-seed std at that evaluation.
        """
        _, r = self.complete()
        if not r.shape[1]:
            return math.nan, math.nan
        mean = r.mean(axis=0)
        k = int(np.argmax(mean))
        return float(mean[k]), float(r[:, k].std())

    def best_per_seed(self) -> tuple[float, float]:
        """Each seed's best evaluation (of those after the warm-up it reached), over seeds.

        Returns:
          ``(mean, std)`` over seeds.
        """
        best = self.best()
        return float(best.mean()), float(best.std())

    def best(self) -> np.ndarray:
        """Each seed's best evaluation return, over the evaluations after the warm-up it reached.

        Returns:
          One value per seed.
        """
        r = np.asarray(self.curves["return_mean"])[:, self.learned()]
        return np.array(
            [row[~np.isnan(row)].max() if (~np.isnan(row)).any() else math.nan for row in r]
        )


@dataclass(frozen=True)
class SeedResult:
    """One seed of a run (``RunResult.per_seed()``): its evaluation curves,
    ``curves[name]`` of shape (n_evals,) (NaN after a stop), its best return over the
    evaluations after the warm-up, the record of its stop on a NaN or infinite loss (None
    if it trained to the end) and its trained policy (a ``Policy`` of this seed alone)."""

    seed: int
    eval_steps: list[int]
    curves: dict[str, np.ndarray]
    best: float
    diverged: dict | None = None
    policy: Policy | None = field(default=None, compare=False, repr=False)


def diverged_records(info: dict, seeds) -> list[dict]:
    """The seeds of a mujoco job that stopped on a NaN or infinite loss.

    One entry per stop, its ``seeds`` those it stopped. Jobs recorded before seeds could
    stop singly hold one entry (a dict, not a list), which stopped every seed of the job.

    Args:
      info: the job's stored info.
      seeds: the job's seeds.

    Returns:
      The entries, each with ``seeds``, ``step``, the loss and its value.
    """
    d = info.get("diverged")
    if not d:
        return []
    if isinstance(d, dict):
        return [d | {"seeds": list(seeds)}]
    return list(d)


def diverged_text(d: dict) -> str:
    """One line for a seed recorded as diverged (an entry of ``diverged_records``).

    Args:
      d: the entry.

    Returns:
      The line, e.g. ``seed 3 at step 41000 (actor loss nan)``.
    """
    kept = (
        f"evaluations to step {d['last_eval']} kept"
        if d.get("last_eval") is not None
        else "no evaluation before it"
    )
    return (
        f"seed {d['seed']}: {d['loss']} became {d['value']} at step "
        f"{d['step']} (update {d['update']}); {kept}"
    )
