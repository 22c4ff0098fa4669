"""An off-policy estimate with its confidence interval in one call.

``estimate(target_logp, behavior_logp, rewards, lengths)`` returns the value of one of
the importance-sampling estimators of ``biris.ope.estimators`` (IS, WIS, PDIS, WPDIS),
a percentile-bootstrap CI that resamples *episodes*, Kish's effective sample size of the
trajectory weights and the number of episodes.

Each resample is ``n`` episodes drawn with replacement from the ``n`` given, and its
value is the same estimator's (``biris.ope.estimators``, in log space) on them; all the
resamples are one batched, compiled call.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import numpy as np

from biris._checks import check_int, check_real
from biris.errors import InputError
from biris.ope.estimators import (
    _discounted_rewards,
    effective_sample_size,
    ordinary_is,
    ordinary_is_from_weights,
    per_decision_is,
    trajectory_log_weights,
    weighted_is,
    weighted_is_from_weights,
    weighted_per_decision_is,
)

ESTIMATORS: tuple[str, ...] = ("is", "wis", "pdis", "wpdis")
"""The names ``estimate`` takes: trajectory IS (eq. 1), weighted IS, per-decision IS and
weighted per-decision IS."""

_PER_STEP = {
    "is": ordinary_is,
    "wis": weighted_is,
    "pdis": per_decision_is,
    "wpdis": weighted_per_decision_is,
}
_STEPS_PER_BATCH = 1 << 22  # resampled (episode, step) entries per compiled batch


@dataclass(frozen=True)
class Estimate:
    """An off-policy estimate of ``J(pi)`` and its bootstrap CI (NaN when not asked)."""

    value: float
    """The estimator's value on the data."""
    ci_low: float
    ci_high: float
    ess: float
    """Kish's effective sample size of the trajectory weights, between 1 and n."""
    n_episodes: int
    estimator: str
    """One of ``ESTIMATORS``."""
    confidence: float | None
    """The CI's level (None: no CI)."""

    @property
    def ci(self) -> tuple[float, float]:
        """``(ci_low, ci_high)``."""
        return self.ci_low, self.ci_high


def _is_ragged(x) -> bool:
    return isinstance(x, (list, tuple))


def _episodes(name: str, x) -> tuple[list[np.ndarray] | None, np.ndarray | None]:
    """A list of 1-D episodes, or a ``(n, T)`` array; exactly one of the two is not None."""
    if _is_ragged(x):
        rows = []
        for i, ep in enumerate(x):
            row = np.asarray(ep, np.float64)
            if row.ndim != 1:
                raise InputError(
                    f"{name} as a list must hold one 1-D sequence per episode, got episode "
                    f"{i} of shape {row.shape}"
                )
            rows.append(row)
        if not rows:
            raise InputError(f"{name} must hold at least one episode, got an empty list")
        return rows, None
    arr = np.asarray(x)
    if arr.ndim != 2:
        raise InputError(
            f"{name} must be an (n_episodes, horizon) array or a list of episodes, got shape "
            f"{arr.shape} (one-step data: shape (n, 1))"
        )
    return None, arr


def _padded(target_logp, behavior_logp, rewards, lengths):
    """Three float32 ``(n, T)`` arrays and the ``(n,)`` lengths, from arrays or lists."""
    named = {"target_logp": target_logp, "behavior_logp": behavior_logp, "rewards": rewards}
    parts = {name: _episodes(name, x) for name, x in named.items()}
    counts = {
        name: len(rows) if rows is not None else arr.shape[0] for name, (rows, arr) in parts.items()
    }
    if len(set(counts.values())) > 1:
        raise InputError(
            f"target_logp, behavior_logp and rewards must hold as many episodes, got {counts}"
        )
    n = counts["target_logp"]
    if n == 0:
        raise InputError("target_logp, behavior_logp and rewards hold no episode")
    ragged = {
        name: np.array([len(r) for r in rows])
        for name, (rows, _) in parts.items()
        if rows is not None
    }
    horizons = {name: arr.shape[1] for name, (_, arr) in parts.items() if arr is not None}
    if len(set(horizons.values())) > 1:
        raise InputError(f"the (n, T) arrays must have one horizon T, got {horizons}")
    inferred = None
    for name, lens in ragged.items():
        if inferred is None:
            inferred = (name, lens)
        elif not np.array_equal(lens, inferred[1]):
            i = int(np.flatnonzero(lens != inferred[1])[0])
            raise InputError(
                f"episode {i} has {inferred[1][i]} steps in {inferred[0]} but {lens[i]} in {name}"
            )
    if lengths is not None:
        lengths = np.asarray(lengths)
        if lengths.shape != (n,) or not np.issubdtype(lengths.dtype, np.integer):
            raise InputError(
                f"lengths must be {n} integers (one per episode), got {lengths.dtype} of shape "
                f"{lengths.shape}"
            )
        if inferred is not None and not np.array_equal(lengths, inferred[1]):
            i = int(np.flatnonzero(lengths != inferred[1])[0])
            raise InputError(
                f"lengths[{i}] = {lengths[i]} but episode {i} of {inferred[0]} has "
                f"{inferred[1][i]} steps"
            )
    elif inferred is not None:
        lengths = inferred[1]
    horizon = next(iter(horizons.values())) if horizons else int(lengths.max())
    if lengths is None:
        lengths = np.full(n, horizon)
    lengths = lengths.astype(np.int64)
    if lengths.min() < 1 or lengths.max() > horizon:
        raise InputError(
            f"lengths must lie in [1, {horizon}] (every episode has a step; {horizon} is the "
            f"horizon), got values in [{lengths.min()}, {lengths.max()}]"
        )
    out = []
    for rows, arr in parts.values():
        if arr is None:
            arr = np.zeros((n, horizon), np.float32)
            for i, row in enumerate(rows):
                arr[i, : len(row)] = row
        out.append(np.asarray(arr, np.float32))
    return (*out, lengths)


@partial(jax.jit, static_argnames=("estimator", "discount", "batch"))
def _resampled(draws, target_logp, behavior_logp, rewards, mask, *, estimator, discount, batch):
    """The estimator on each resample: row b of ``draws`` holds the episodes it drew."""
    if estimator in ("is", "wis"):  # through the trajectory weights: (n,) per resample
        log_w = trajectory_log_weights(target_logp, behavior_logp, mask=mask)
        returns = _discounted_rewards(rewards, mask, discount).sum(axis=1)
        fn = ordinary_is_from_weights if estimator == "is" else weighted_is_from_weights
        return jax.vmap(lambda d: fn(log_w[d], returns[d]))(draws)
    fn = _PER_STEP[estimator]

    def one(d):
        return fn(target_logp[d], behavior_logp[d], rewards[d], mask=mask[d], discount=discount)

    return jax.lax.map(one, draws, batch_size=batch)  # batches bound the (n, T) copies


def estimate(
    target_logp,
    behavior_logp,
    rewards,
    lengths=None,
    *,
    estimator: str = "wis",
    gamma: float = 1.0,
    ci: float | None = 0.95,
    n_boot: int = 2000,
    seed: int = 0,
) -> Estimate:
    """An importance-sampling estimate of ``J(pi)`` with a bootstrap CI over episodes.

    ``"is"`` is eq. (1), ``J_hat = (1/n) sum_i w_i R_i`` with ``w_i = prod_t pi/pi_hat`` and
    ``R_i = sum_t gamma^t r_{i,t}``; ``"wis"`` is ``sum_i w_i R_i / sum_i w_i``; ``"pdis"``
    and ``"wpdis"`` weight each reward by its cumulative ratio ``rho_{i,0:t}`` (see
    ``biris.ope.estimators``). The CI is a percentile bootstrap: ``n_boot`` data sets of
    ``n`` episodes drawn with replacement from the ``n`` given, the estimator computed on
    each; the ``(1 - ci) / 2`` and ``(1 + ci) / 2`` quantiles of those are the CI.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy at every stored step: an
        ``(n, T)`` array (numpy, JAX) padded past each episode's end, or a list of ``n``
        episodes of unequal length (1-D sequences).
      behavior_logp: ``log pi_hat(a_t|s_t)`` of the action taken, in the same form.
      rewards: ``r_t``, in the same form.
      lengths: the steps of each episode, shape ``(n,)``; default: the lists' lengths, or
        ``T`` for arrays. ``biris.data``'s episodes fit as they are:
        ``estimate(eps.log_prob(fn), eps.behavior_logp, eps.rewards, eps.lengths)``.
      estimator: one of ``"is"``, ``"wis"``, ``"pdis"``, ``"wpdis"``.
      gamma: the discount, in (0, 1].
      ci: the CI's level, in (0, 1); None for the value alone (the CI is then NaN).
      n_boot: bootstrap resamples.
      seed: the resampling's seed (the same seed gives the same CI).

    Returns:
      An ``Estimate``: ``value``, ``ci_low``, ``ci_high``, ``ess`` (Kish's effective sample
      size of the trajectory weights), ``n_episodes``, ``estimator``, ``confidence``.
    """
    if estimator not in ESTIMATORS:
        raise InputError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {estimator!r}")
    gamma = check_real("gamma", gamma, low=0.0, high=1.0, low_open=True)
    if ci is not None:
        ci = check_real("ci", ci, low=0.0, high=1.0, low_open=True, high_open=True)
    n_boot = check_int("n_boot", n_boot, minimum=1)
    seed = check_int("seed", seed, minimum=0)
    target, behavior, rew, lengths = _padded(target_logp, behavior_logp, rewards, lengths)
    n = len(lengths)
    if ci is not None and n < 2:
        raise InputError(f"a bootstrap CI needs at least 2 episodes, got {n}; pass ci=None")
    # the estimators check the values (NaN, -inf behaviour log-densities) before any work
    value = float(_PER_STEP[estimator](target, behavior, rew, lengths=lengths, discount=gamma))
    ess = float(effective_sample_size(trajectory_log_weights(target, behavior, lengths=lengths)))
    lo = hi = float("nan")
    if ci is not None:
        mask = np.arange(target.shape[1])[None, :] < lengths[:, None]
        batch = max(1, min(n_boot, _STEPS_PER_BATCH // target.size))
        draws = np.random.default_rng(seed).integers(0, n, (n_boot, n), dtype=np.int32)
        values = _resampled(
            draws,
            target,
            behavior,
            rew,
            mask,
            estimator=estimator,
            discount=gamma,
            batch=batch,
        )
        values = np.asarray(values, np.float64)
        lo, hi = (float(q) for q in np.quantile(values, [(1.0 - ci) / 2.0, (1.0 + ci) / 2.0]))
    return Estimate(value, lo, hi, ess, n, estimator, ci)


__all__ = ["ESTIMATORS", "Estimate", "estimate"]
