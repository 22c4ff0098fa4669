"""Test episodes of a batched policy in several environments, all stepped together.

``rollout`` runs one episode in each environment (Gymnasium API) and returns each
episode's discounted and undiscounted return, initial observation and length: the
Monte-Carlo side of the actor-critic reuse error (``biris.diagnostics``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from biris._checks import check_callable, check_int, check_real, check_seed_list
from biris.errors import InputError


def _check_envs(envs) -> list:
    """``envs``: a non-empty sequence of environments (objects with reset and step)."""
    if isinstance(envs, str | bytes) or not isinstance(envs, Sequence):
        raise InputError(
            f"envs must be a list of environments (Gymnasium API), got {type(envs).__name__}"
        )
    if len(envs) == 0:
        raise InputError("envs must hold at least one environment")
    for j, env in enumerate(envs):
        if not (callable(getattr(env, "reset", None)) and callable(getattr(env, "step", None))):
            raise InputError(
                f"envs[{j}] must be an environment with reset() and step(), got "
                f"{type(env).__name__}"
            )
    return list(envs)


@dataclass(frozen=True)
class Rollouts:
    """Test episodes, one per environment: shapes ``(k,)`` and ``(k, *obs_shape)``."""

    returns: np.ndarray
    """Undiscounted return of each episode."""
    discounted_returns: np.ndarray
    """``sum_t gamma^t r_t`` of each episode."""
    initial_obs: np.ndarray
    """The observation each episode started from."""
    lengths: np.ndarray
    """Steps of each episode."""


def rollout(
    policy: Callable,
    envs: Sequence,
    *,
    gamma: float,
    seeds: Sequence[int] | None = None,
    to_env: Callable | None = None,
    active=None,
    dtype=np.float32,
    max_steps: int | None = None,
) -> Rollouts:
    """One episode in each of ``envs`` (Gymnasium API), all stepped together.

    An episode ends at termination, truncation or after ``max_steps`` steps.

    Args:
      policy: ``policy(obs) -> actions`` on the observations of every env stacked, shape
        ``(k, *obs_shape)`` in ``dtype``; one action per env (finished envs' rows are
        computed and ignored).
      envs: the k environments.
      gamma: the discount of the returns.
      seeds: the reset seeds, one per env.
      to_env: maps a policy action to the env's (for a policy acting in a normalised box).
      active: boolean ``(k,)``: the envs where it is False are reset but not stepped
        (return 0).
      dtype: the dtype of the observations given to ``policy``.
      max_steps: caps an episode's length.

    Returns:
      A ``Rollouts``: each episode's discounted and undiscounted return, initial
      observation and length.
    """
    check_callable("policy", policy, "obs -> actions")
    gamma = check_real("gamma", gamma, low=0.0, high=1.0)
    envs = _check_envs(envs)
    k = len(envs)
    if seeds is not None:
        seeds = check_seed_list("seeds", seeds, k, "env")
    if to_env is not None:
        check_callable("to_env", to_env, "action -> env action")
    if max_steps is not None:
        check_int("max_steps", max_steps, minimum=1)
    alive = np.ones(k, bool) if active is None else np.array(active, bool).reshape(-1)
    if alive.shape != (k,):
        raise InputError(f"active must have shape ({k},), got {np.shape(active)}")
    first = [
        env.reset(seed=None if seeds is None else int(s))[0]
        for env, s in zip(envs, seeds if seeds is not None else [None] * k)
    ]
    obs = np.zeros((k, *np.shape(first[0])), dtype)
    for j, o in enumerate(first):
        obs[j] = o
    initial_obs = obs.copy()
    ret, disc, discount = np.zeros(k), np.zeros(k), np.ones(k)
    lengths = np.zeros(k, np.int64)
    to_env = to_env or (lambda a: a)
    while alive.any():
        actions = np.asarray(policy(obs))
        if actions.shape[:1] != (k,):
            raise InputError(
                f"policy must return one action per observation ({k}), got shape "
                f"{tuple(actions.shape)}"
            )
        for j in np.flatnonzero(alive):
            o2, r, term, trunc, _ = envs[j].step(to_env(actions[j]))
            ret[j] += r
            disc[j] += discount[j] * r
            discount[j] *= gamma
            obs[j] = o2
            lengths[j] += 1
            alive[j] = not (term or trunc or (max_steps is not None and lengths[j] >= max_steps))
    return Rollouts(ret, disc, initial_obs, lengths)


__all__ = ["Rollouts", "rollout"]
