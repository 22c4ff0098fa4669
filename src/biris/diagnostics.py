"""The actor-critic reuse error of Sec. 4.3 for any agent, from plain callables.

An actor-critic agent trained on a replay buffer judges its own policy with its critic on
the buffer's states. The *actor-critic reuse error* compares that judgement with the truth:

    reuse_error = mean_{s in B} Q(s, pi(s)) - mean_k sum_t gamma^t r_{k,t},

the mean critic value over buffer states against the discounted Monte-Carlo return of
test episodes of the same (deterministic) policy. ``reuse_error_init`` takes Q at the
test episodes' own initial states instead of the buffer's, which compares like with like
where the buffer's state distribution differs from the start distribution.

- ``actor_critic_reuse_error(policy, q_fn, states, env_fn, ...)``: the whole figure with a
  bootstrap CI, for any agent (numpy, JAX or torch behind the callables).
- ``rollout`` (``biris.rollouts``): test episodes of a batched policy in several
  environments stepped together.
- ``mean_q``: ``mean Q(s, pi(s))``, traceable under ``jax.jit``/``jax.vmap``.
- ``reuse_error_parts``: the aggregation of those parts into the reuse error.
- ``evenly_spaced``: the buffer indices the figure reads (``max_states`` of them).
- ``reuse_error_ci``: its bootstrap CI; ``SCALARS``: the names it is logged under;
  ``warn_if_signs_differ``: the warning when the two figures disagree in sign.

Which figure to read: ``reuse_error_init`` compares the critic with the returns of the
same states, so it is the critic's own over- or under-estimate. ``reuse_error`` adds the
difference in value between the buffer's states and the start states (on a swing-up
task the buffer holds upright states worth far more than the hanging start), which is
no error of the critic. ``reuse_error`` is the figure ``biris train`` stores and the
report's tables show: comparable between runs of one task, not a critic's error by itself.

``biris.agents.Trainer`` computes its ``reuse_error`` with these same functions.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from biris._checks import check_array, check_callable, check_int, check_real, check_seed_list
from biris.errors import InputError
from biris.rollouts import rollout


def _env_factory(env_fn):
    """A callable making the test env: ``env_fn`` itself, or ``gymnasium.make`` of a task
    id, checked to be registered (InputError listing the way to see the ids otherwise)."""
    if callable(env_fn):
        return env_fn
    if not isinstance(env_fn, str):
        raise InputError(
            f"env_fn must be a callable returning a test env, or a Gymnasium task id (a str), "
            f"got {env_fn!r}"
        )
    import gymnasium as gym

    try:
        if ":" not in env_fn:  # "module:Id" registers on import, in gymnasium.make
            gym.spec(env_fn)
    except gym.error.Error as err:
        raise InputError(
            f"env_fn {env_fn!r} is not a registered Gymnasium task id ({err}); "
            "gymnasium.pprint_registry() lists them"
        ) from None
    return lambda: gym.make(env_fn)


def mean_q(policy: Callable, q_fn: Callable, states):
    """``mean_s Q(s, pi(s))`` over ``states`` (a batch).

    Pure JAX, so usable under ``jax.jit`` and ``jax.vmap`` with JAX callables.

    Args:
      policy: ``policy(obs) -> actions``.
      q_fn: ``q_fn(obs, actions) -> (B,)``.
      states: a batch of observations, shape ``(B, *obs_shape)``.

    Returns:
      The mean value, a scalar.
    """
    import jax.numpy as jnp

    check_callable("policy", policy, "states -> actions")
    check_callable("q_fn", q_fn, "(states, actions) -> values")
    states = check_array("states", states)

    return jnp.mean(jnp.reshape(q_fn(states, policy(states)), (-1,)))


def reuse_error_parts(q_buffer, q_init, discounted_returns) -> dict[str, np.ndarray]:
    """The reuse error of Sec. 4.3 from its parts.

    Args:
      q_buffer: mean Q(s, pi(s)) over buffer states (any leading axes, e.g. seeds).
      q_init: the same over the test episodes' initial states.
      discounted_returns: the test episodes' discounted returns, episodes on the last axis
        and the leading axes of the Q values.

    Returns:
      ``q_buffer``, ``q_init``, ``mc_return`` (the mean of the returns),
      ``reuse_error = q_buffer - mc_return`` and ``reuse_error_init = q_init - mc_return``.
    """
    q_buffer = check_array("q_buffer", q_buffer)
    q_init = check_array("q_init", q_init)
    discounted_returns = check_array("discounted_returns", discounted_returns)
    if discounted_returns.ndim == 0 or discounted_returns.shape[-1] == 0:
        raise InputError(
            "discounted_returns must hold one or more episodes on its last axis, got shape "
            f"{tuple(discounted_returns.shape)}"
        )
    mc = np.mean(np.asarray(discounted_returns), axis=-1)
    return {
        "q_buffer": q_buffer,
        "q_init": q_init,
        "mc_return": mc,
        "reuse_error": q_buffer - mc,
        "reuse_error_init": q_init - mc,
    }


def evenly_spaced(size: int, count: int) -> np.ndarray:
    """``min(count, size)`` distinct indices spread evenly over ``range(size)``, both ends included.

    Args:
      size: the number of stored states.
      count: how many to read (>= 1).

    Returns:
      The indices, sorted, as an integer array: the buffer states the reuse error reads.
    """
    check_int("size", size, minimum=1)
    check_int("count", count, minimum=1)
    return np.unique(np.linspace(0, size - 1, min(count, size)).astype(np.int64))


@dataclass(frozen=True)
class ReuseErrorEstimate:
    """The actor-critic reuse error and its parts (see ``actor_critic_reuse_error``)."""

    reuse_error: float
    """``q_buffer - mc_return``."""
    ci_low: float
    """Bootstrap CI of ``reuse_error`` (NaN when ``confidence`` is None)."""
    ci_high: float
    q_buffer: float
    """Mean Q(s, pi(s)) over the buffer states."""
    mc_return: float
    """Mean discounted Monte-Carlo return of the test episodes."""
    q_init: float
    """Mean Q(s, pi(s)) over the test episodes' initial states."""
    reuse_error_init: float
    """``q_init - mc_return``."""
    return_mean: float
    """Mean undiscounted return of the test episodes."""
    n_states: int
    n_episodes: int
    confidence: float | None

    def as_dict(self) -> dict:
        """The estimate as a plain dict (for JSON, a table row or a logger).

        Returns:
          ``{field: value}`` of every field.
        """
        return dataclasses.asdict(self)


def _q_values(policy, q_fn, states, what: str) -> np.ndarray:
    q = np.asarray(q_fn(states, policy(states)), np.float64).reshape(-1)
    if q.shape != (len(states),):
        raise InputError(
            f"q_fn must return one value per state ({len(states)} {what}), got {q.size} values"
        )
    if not np.isfinite(q).all():
        raise InputError(f"q_fn returned non-finite values on the {what}")
    return q


def _check_confidence(confidence, episodes: int) -> None:
    """``confidence``: None, or a level in (0, 1) with at least 2 test episodes."""
    if confidence is not None:
        check_real("confidence", confidence, low=0.0, high=1.0, low_open=True, high_open=True)
        if episodes < 2:
            raise InputError(
                f"a CI needs at least 2 test episodes, got episodes={episodes}; "
                "pass confidence=None for the figure alone"
            )


def _test_episodes(policy, env_fn, episodes, gamma, seeds, to_env, dtype, max_steps):
    """``rollout`` of ``policy`` on ``episodes`` fresh envs of ``env_fn``, closed after."""
    envs = [env_fn() for _ in range(episodes)]
    try:
        return rollout(
            policy,
            envs,
            gamma=gamma,
            seeds=seeds,
            to_env=to_env,
            dtype=dtype,
            max_steps=max_steps,
        )
    finally:
        for env in envs:
            env.close()


def actor_critic_reuse_error(
    policy: Callable,
    q_fn: Callable,
    states,
    env_fn: Callable | str,
    episodes: int = 10,
    gamma: float = 0.99,
    *,
    seed: int = 0,
    reset_seeds: Sequence[int] | None = None,
    to_env: Callable | None = None,
    max_states: int | None = None,
    max_steps: int | None = None,
    confidence: float | None = 0.95,
    n_resamples: int = 2000,
) -> ReuseErrorEstimate:
    """The actor-critic reuse error of Sec. 4.3 of any agent, with a bootstrap CI.

    The reuse error of Definition 1 with the critic as the estimate: ``mean_s Q(s, pi(s))``
    over buffer states, minus the discounted Monte-Carlo return of test episodes of the
    same policy. Values are computed in float64 from whatever the callables return (numpy,
    JAX or torch-to-numpy arrays).

    Args:
      policy: ``policy(obs) -> actions``, the deterministic test-time policy on a batch of
        observations (e.g. ``lambda o: model.predict(o, deterministic=True)[0]``).
      q_fn: ``q_fn(obs, actions) -> (B,)``, the critic's value of those actions (for twin
        critics, whichever value the agent reports: their mean or their minimum).
      states: buffer states, shape ``(N, *obs_shape)``.
      env_fn: ``env_fn()`` makes a fresh test env (Gymnasium API), or a task id for
        ``gymnasium.make``; ``episodes`` envs are made and run together, one episode each.
      episodes: test episodes (>= 1; >= 2 for a CI).
      gamma: the discount of the Monte-Carlo return, in [0, 1].
      seed: the first reset seed (episodes use ``seed, seed+1, ...``).
      reset_seeds: one reset seed per episode, instead of ``seed``.
      to_env: maps a policy action to the env's action (default: unchanged).
      max_states: keep that many of ``states``, evenly spaced (``evenly_spaced``), as the
        trainer's ``reuse_states`` does (default: all).
      max_steps: caps an episode's length.
      confidence: the CI's level: a percentile bootstrap that resamples the states and the
        episodes independently. None: no CI (NaN).
      n_resamples: bootstrap resamples.

    Returns:
      A ``ReuseErrorEstimate``.
    """
    check_callable("policy", policy, "obs -> actions")
    check_callable("q_fn", q_fn, "(obs, actions) -> values")
    episodes = check_int("episodes", episodes, minimum=1)
    gamma = check_real("gamma", gamma, low=0.0, high=1.0)
    check_int("seed", seed, minimum=0)
    if to_env is not None:
        check_callable("to_env", to_env, "action -> env action")
    if max_steps is not None:
        check_int("max_steps", max_steps, minimum=1)
    env_fn = _env_factory(env_fn)
    check_int("n_resamples", n_resamples, minimum=1)
    _check_confidence(confidence, episodes)
    states = check_array("states", states, kinds="biuf")
    if states.ndim < 1 or len(states) == 0:
        raise InputError(f"states must be a non-empty batch (N, *obs_shape), got {states.shape}")
    if max_states is not None:
        states = states[evenly_spaced(len(states), check_int("max_states", max_states, minimum=1))]
    if reset_seeds is None:
        reset_seeds = [seed + j for j in range(episodes)]
    else:
        reset_seeds = check_seed_list("reset_seeds", reset_seeds, episodes, "episode")
    q_buf = _q_values(policy, q_fn, states, "buffer states")
    runs = _test_episodes(
        policy, env_fn, episodes, gamma, reset_seeds, to_env, states.dtype, max_steps
    )
    q_init = _q_values(policy, q_fn, runs.initial_obs, "test episodes' initial states")
    parts = reuse_error_parts(q_buf.mean(), q_init.mean(), runs.discounted_returns)
    lo = hi = float("nan")
    if confidence is not None:
        lo, hi = reuse_error_ci(
            q_buf,
            runs.discounted_returns,
            confidence=confidence,
            n_resamples=n_resamples,
            seed=seed,
        )
    return ReuseErrorEstimate(
        reuse_error=float(parts["reuse_error"]),
        ci_low=lo,
        ci_high=hi,
        q_buffer=float(parts["q_buffer"]),
        mc_return=float(parts["mc_return"]),
        q_init=float(parts["q_init"]),
        reuse_error_init=float(parts["reuse_error_init"]),
        return_mean=float(np.mean(runs.returns)),
        n_states=len(states),
        n_episodes=episodes,
        confidence=confidence,
    )


def reuse_error_ci(
    q_values, discounted_returns, *, confidence: float = 0.95, n_resamples: int = 2000, seed=0
) -> tuple[float, float]:
    """Percentile-bootstrap CI of ``mean(q_values) - mean(discounted_returns)``.

    Args:
      q_values: ``Q(s, pi(s))`` of each buffer state, shape ``(N,)``.
      discounted_returns: ``sum_t gamma^t r_t`` of each test episode, shape ``(k,)``, k >= 2.
      confidence: the CI's level, in (0, 1).
      n_resamples: bootstrap resamples; the states and the episodes are resampled
        independently.
      seed: the resampling's seed.

    Returns:
      ``(low, high)`` of the reuse error ``q_buffer - mc_return``.
    """
    from biris.ope.reuse import bootstrap_ci

    q_values = np.asarray(q_values, np.float64).reshape(-1)
    # one state: its Q is a constant of the resampling (scipy wants two or more)
    q_sample = q_values if len(q_values) > 1 else np.repeat(q_values, 2)
    return bootstrap_ci(
        lambda q, g, axis: np.mean(q, axis=axis) - np.mean(g, axis=axis),
        q_sample,
        np.asarray(discounted_returns, np.float64).reshape(-1),
        confidence=confidence,
        n_resamples=n_resamples,
        seed=seed,
        paired=False,
    )


SCALARS: dict[str, str] = {
    "reuse/error": "reuse_error",
    "reuse/ci_low": "ci_low",
    "reuse/ci_high": "ci_high",
    "reuse/q_buffer": "q_buffer",
    "reuse/mc_return": "mc_return",
    "reuse/q_init": "q_init",
    "reuse/error_init": "reuse_error_init",
    "reuse/test_return": "return_mean",
}
"""The logged name of each part of the reuse error (a ``ReuseErrorEstimate`` field), the
same in ``biris.integrations.sb3.ReuseErrorCallback`` and ``biris train --tensorboard``."""


class ReuseErrorSignWarning(UserWarning):
    """``reuse_error`` (Q over buffer states) and ``reuse_error_init`` (Q over the test
    episodes' start states) have opposite signs: the buffer's states are worth more or less
    than the start states, and ``reuse_error_init`` is the figure that compares like with
    like."""


def warn_if_signs_differ(reuse_error: float, reuse_error_init: float, where: str) -> bool:
    """Warn (``ReuseErrorSignWarning``) when the two figures have opposite signs.

    Args:
      reuse_error: mean Q over buffer states minus the Monte-Carlo return.
      reuse_error_init: mean Q over the test episodes' start states minus that return.
      where: what the figures are of (a seed, a timestep), for the message.

    Returns:
      True when it warned.
    """
    if not (reuse_error * reuse_error_init < 0):  # NaN (a stopped seed) never warns
        return False
    warnings.warn(
        f"{where}: reuse error {reuse_error:.4g} over buffer states but {reuse_error_init:.4g} "
        "over the test episodes' start states; the two disagree in sign, so the gap "
        "between buffer and start states outweighs the critic's error: read "
        "reuse_error_init (reuse/error_init)",
        ReuseErrorSignWarning,
        stacklevel=3,
    )
    return True


__all__ = [
    "SCALARS",
    "ReuseErrorEstimate",
    "ReuseErrorSignWarning",
    "actor_critic_reuse_error",
    "evenly_spaced",
    "mean_q",
    "reuse_error_parts",
    "reuse_error_ci",
    "warn_if_signs_differ",
]
