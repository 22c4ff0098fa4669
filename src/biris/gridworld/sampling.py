"""Sampling behaviour trajectories as visit counts, from the tables (fast) or the real env.

A trajectory enters trajectory-level importance sampling only through its visit counts
``N[s, a]`` (and its return), so that is what the samplers return.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from biris.errors import InputError
from biris.gridworld.mdp import GridMDP, build_mdp

__all__ = ["VisitCounts", "sample_visit_counts", "sample_visit_counts_env"]


class VisitCounts(NamedTuple):
    """m sampled trajectories (a pytree; leading batch axes under ``vmap``).

    ``counts[i, s, a]`` is how many times trajectory ``i`` took action ``a`` in state ``s``
    (float32, exact integers); ``returns[i]`` its undiscounted return; ``lengths[i]`` its
    number of steps; ``reached_goal[i]`` whether it ended in the goal.
    """

    counts: jax.Array | np.ndarray  # (m, S, A) float32
    returns: jax.Array | np.ndarray  # (m,) float32
    lengths: jax.Array | np.ndarray  # (m,) int32
    reached_goal: jax.Array | np.ndarray  # (m,) bool


def _inverse_cdf(cdf, u):
    """Index of the first entry of each cdf row that exceeds ``u`` (rows end at 1)."""
    return jnp.sum(cdf <= u[..., None], axis=-1).astype(jnp.int32)


def _normalised_cdf(p):
    cdf = jnp.cumsum(p, axis=-1)
    # Divide by the total so that the last entry is exactly 1 (u < 1 never overshoots);
    # entries of zero-probability actions equal their predecessor's and are never chosen.
    return cdf / cdf[..., -1:]


@functools.partial(jax.jit, static_argnames=("mdp", "m", "unroll"))
def sample_visit_counts(mdp: GridMDP, pi_hat, m: int, key, *, unroll: int = 4) -> VisitCounts:
    """Sample ``m`` episodes of the tabular policy ``pi_hat`` (S, A) from the tables.

    Each episode starts from ``mdp.init_dist``, takes actions from ``pi_hat``, and ends on
    entering the goal (reward ``1 - 0.9 (t + 1) / max_steps`` for step index ``t``) or
    after ``max_steps`` steps. ``jax.vmap`` over keys and/or policies samples many
    buffers at once. The same key gives the same sample. One ``lax.scan`` over the steps
    emits the flat (state, action) index of every trajectory (a sentinel once it has
    ended); counts are built once at the end with a single scatter-add.

    Args:
      mdp: the enumerated task.
      pi_hat: the behaviour policy, shape ``(S, A)``.
      m: the number of episodes.
      key: a JAX PRNG key.
      unroll: ``lax.scan``'s unroll.

    Returns:
      ``VisitCounts``: per-episode visit counts ``N_i[s, a]``, returns and lengths.
    """
    pi_hat = jnp.asarray(pi_hat, jnp.float32)
    if pi_hat.shape != (mdp.n_states, mdp.n_actions):
        raise InputError(
            f"pi_hat must have shape ({mdp.n_states}, {mdp.n_actions}) for {mdp.task_id}, "
            f"got {pi_hat.shape}; use jax.vmap for batches"
        )
    n_s, n_a, horizon = mdp.n_states, mdp.n_actions, mdp.max_steps
    sentinel = n_s * n_a
    cdf = _normalised_cdf(pi_hat)
    init_cdf = _normalised_cdf(jnp.asarray(mdp.init_dist, jnp.float32))
    next_state = jnp.asarray(mdp.next_state)
    enters_goal = jnp.asarray(mdp.enters_goal)

    u = jax.random.uniform(key, (horizon + 1, m))  # row 0: start states, then actions
    s0 = jnp.minimum(_inverse_cdf(init_cdf, u[0]), n_s - 1)
    u_act = u[1:]

    def step(carry, u):
        s, alive = carry
        s_safe = jnp.where(alive, s, 0)
        a = _inverse_cdf(cdf[s_safe], u)
        flat = s_safe * n_a + a
        goal = alive & enters_goal.reshape(-1)[flat]
        s_next = next_state.reshape(-1)[flat]
        alive_next = alive & (s_next < n_s)
        return (s_next, alive_next), (jnp.where(alive, flat, sentinel), goal)

    alive0 = jnp.ones((m,), bool)
    _, (idx, goal) = jax.lax.scan(step, (s0, alive0), u_act, unroll=unroll)  # (T, m)
    flat_idx = (jnp.arange(m)[None, :] * (sentinel + 1) + idx).reshape(-1)
    counts = jnp.zeros((m * (sentinel + 1),), jnp.float32).at[flat_idx].add(1.0)
    counts = counts.reshape(m, sentinel + 1)[:, :sentinel].reshape(m, n_s, n_a)
    reached = jnp.any(goal, axis=0)
    t_goal = jnp.argmax(goal, axis=0)
    returns = jnp.where(reached, mdp.goal_reward(t_goal.astype(jnp.float32)), 0.0)
    lengths = jnp.sum(idx != sentinel, axis=0).astype(jnp.int32)
    return VisitCounts(counts, returns.astype(jnp.float32), lengths, reached)


PolicyLike = np.ndarray | Callable[[np.ndarray], np.ndarray]


def sample_visit_counts_env(
    task_id: str,
    pi_hat: PolicyLike,
    m: int,
    seed: int = 0,
    *,
    mdp: GridMDP | None = None,
) -> VisitCounts:
    """Sample ``m`` episodes from the real gymnasium env (slow path, numpy).

    The env is reset with ``seed`` once and then unseeded (every episode with ``mdp.seed``
    if ``mdp.fixed_seed``); actions are drawn from ``numpy.random.default_rng(seed)``.

    Args:
      task_id: the MiniGrid task id.
      pi_hat: an (S, A) table indexed by the states of ``mdp``, or a callable mapping the
        ``image`` observation (7, 7, 3) uint8 to the (A,) action probabilities.
      m: the number of episodes.
      seed: the seed of the first reset and of the action draws.
      mdp: the MDP whose states index the counts (default ``build_mdp(task_id)``; pass it
        for a ``fixed_seed`` one).

    Returns:
      ``VisitCounts``, as ``sample_visit_counts`` gives them.
    """
    import gymnasium as gym
    import minigrid  # noqa: F401

    if mdp is None:
        mdp = build_mdp(task_id)
    if mdp.task_id != task_id:
        raise InputError(f"mdp is for {mdp.task_id}, not {task_id}")
    n_s, n_a = mdp.n_states, mdp.n_actions
    table = None
    if not callable(pi_hat):
        table = np.asarray(pi_hat, dtype=np.float64)
        if table.shape != (n_s, n_a):
            raise InputError(f"pi_hat must have shape ({n_s}, {n_a}), got {table.shape}")

    rng = np.random.default_rng(seed)
    env = gym.make(task_id)
    u = env.unwrapped
    counts = np.zeros((m, n_s, n_a), dtype=np.float32)
    returns = np.zeros(m, dtype=np.float32)
    lengths = np.zeros(m, dtype=np.int32)
    reached = np.zeros(m, dtype=bool)
    try:
        for i in range(m):
            if mdp.fixed_seed:
                reset_seed = mdp.seed  # the layout the tables were built from
            else:
                reset_seed = seed if i == 0 else None
            obs, _ = env.reset(seed=reset_seed)
            total = 0.0
            t = 0
            while True:
                s = mdp.state_of(u.agent_pos[0], u.agent_pos[1], u.agent_dir)
                p = pi_hat(obs["image"]) if table is None else table[s]
                cdf = np.cumsum(p)
                a = int(min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), n_a - 1))
                counts[i, s, a] += 1
                obs, r, term, trunc, _ = env.step(a)
                total += float(r)
                t += 1
                if term or trunc:
                    reached[i] = bool(term and r > 0)
                    break
            returns[i] = total
            lengths[i] = t
    finally:
        env.close()
    return VisitCounts(counts, returns, lengths, reached)
