"""Exact evaluation of tabular policies on an enumerated MiniGrid MDP (JAX).

Everything is one forward dynamic program over the steps ``t = 0 .. max_steps - 1``:
``d_t`` is the probability of being alive in each state before step ``t``; the mass that
enters the goal with the action of step ``t`` is paid ``1 - 0.9 (t + 1) / max_steps``.
The next distribution is propagated with a gather over each state's incoming
transitions (``GridMDP.inflow``): the dynamics are deterministic, so no dense
S x S matrix is needed.

A policy is an ``(S, A)`` array of action probabilities (rows sum to 1). All functions
take the ``GridMDP`` as a static argument, accept a policy or a batch ``(..., S, A)``
of policies, work under ``jax.jit`` / ``jax.vmap``, and are differentiable with respect
to the policies.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from biris.errors import InputError
from biris.gridworld.mdp import GridMDP

__all__ = [
    "ExactEvaluation",
    "exact_evaluation",
    "exact_return",
    "goal_probability",
    "trajectory_kl",
    "state_kl",
]


class ExactEvaluation(NamedTuple):
    """Result of :func:`exact_evaluation` (scalars, or arrays under ``vmap``)."""

    expected_return: jax.Array  # J(pi), discounted by ``discount ** t`` if given
    goal_probability: jax.Array  # P_pi(reach the goal within max_steps)
    trajectory_kl: jax.Array  # KL[p^pi || p^pi_hat] (0 if pi_hat is None)
    expected_length: jax.Array  # E_pi[number of steps taken]
    state_visits: jax.Array  # (..., S): E_pi[number of steps taken in state s]


def _xlogy_ratio(p, q):
    """Elementwise ``p * log(p / q)`` with ``0 log 0 = 0``; safe gradients at p = 0."""
    pos = p > 0
    p_safe = jnp.where(pos, p, 1.0)
    q_safe = jnp.where(pos, q, 1.0)
    return jnp.where(pos, p_safe * (jnp.log(p_safe) - jnp.log(q_safe)), 0.0)


def state_kl(pi, pi_hat):
    """Per-state ``KL(pi(.|s) || pi_hat(.|s))``, shape (S,). ``inf`` where pi_hat misses pi.

    Args:
      pi: the policy, shape ``(..., S, A)``.
      pi_hat: the behaviour policy, broadcasting against it.

    Returns:
      The KL of each state, shape ``(..., S)``.
    """
    return jnp.sum(_xlogy_ratio(pi, pi_hat), axis=-1)


def _forward(mdp: GridMDP, pi, kl_s, discount, unroll):
    """Forward DP. ``pi`` (S, A) and ``kl_s`` (S,) give scalars; ``pi`` (B, S, A) and
    ``kl_s`` (B, S) give fields of shape (B,).

    A batch is kept as (S, B) so that each gather reads contiguous rows; a single policy
    uses 1-D state vectors (which is also what ``jax.vmap`` batches best).
    """
    n_s, n_a = mdp.n_states, mdp.n_actions
    src, members, mask = (jnp.asarray(x) for x in mdp.inflow)
    goal = jnp.asarray(mdp.enters_goal, dtype=pi.dtype)
    p_goal = jnp.sum(pi * goal, axis=-1)  # ([B,] S)
    d0 = jnp.asarray(mdp.init_dist, pi.dtype)
    if pi.ndim == 3:
        batch = pi.shape[0]
        pi_flat = pi.reshape(batch, n_s * n_a).T  # (S*A, B)
        mask = mask[..., None]
        p_goal, kl_s = p_goal.T, kl_s.T  # (S, B)
        d0 = jnp.broadcast_to(d0[:, None], (n_s, batch))
    else:
        pi_flat = pi.reshape(n_s * n_a)
    # W[s', k(, b)]: probability of moving from src[s', k] to s' in one step.
    w = jnp.sum(jnp.where(mask, pi_flat[members], 0.0), axis=2)
    ts = jnp.arange(mdp.max_steps, dtype=pi.dtype)
    rewards = mdp.goal_reward(ts)
    if discount is not None:
        rewards = rewards * jnp.asarray(discount, pi.dtype) ** ts

    # An infinite per-state KL (pi_hat misses an action of pi) is tracked as the mass
    # that visits such states, so that 0 * inf never turns into nan (values or grads).
    finite = jnp.isfinite(kl_s)
    kl_fin = jnp.where(finite, kl_s, 0.0)
    kl_inf = jnp.where(finite, 0.0, 1.0).astype(pi.dtype)

    def step(carry, r_t):
        d, acc, visits = carry
        g = jnp.sum(d * p_goal, axis=0)
        out = jnp.stack(
            [
                g * r_t,
                g,
                jnp.sum(d * kl_fin, axis=0),
                jnp.sum(d, axis=0),
                jnp.sum(d * kl_inf, axis=0),
            ]
        )
        d_next = jnp.sum(w * d[src], axis=1)
        return (d_next, acc + out, visits + d), None

    acc0 = jnp.zeros((5, *pi.shape[:-2]), pi.dtype)
    (_, acc, visits), _ = jax.lax.scan(step, (d0, acc0, jnp.zeros_like(d0)), rewards, unroll=unroll)
    if pi.ndim == 3:
        visits = visits.T  # (B, S)
    ret, goal_p, kl, length, miss = acc
    kl = jnp.where(miss > 0, jnp.inf, kl)
    return ExactEvaluation(ret, goal_p, kl, length, visits)


@functools.partial(jax.jit, static_argnames=("mdp", "discount", "unroll"))
def exact_evaluation(
    mdp: GridMDP, pi, pi_hat=None, *, discount: float | None = None, unroll: int = 1
) -> ExactEvaluation:
    """J(pi), goal probability, trajectory KL to ``pi_hat`` and expected length.

    One forward pass over t = 0..max_steps-1. ``trajectory_kl`` is
    ``E_{tau~pi} sum_t KL(pi(.|s_t) || pi_hat(.|s_t))`` over the steps actually taken (up to
    and including the step that enters the goal, at most ``max_steps``), i.e.
    ``KL[p^pi || p^pi_hat]`` over trajectories, Theorem 4's ``eps_1``; it is ``inf`` if
    pi_hat gives probability 0 to an action pi takes in a reachable state.
    ``state_visits[s]`` is the expected number of steps taken in ``s`` (so the expected
    visit counts are ``state_visits[:, None] * pi``).

    Args:
      mdp: the enumerated task.
      pi: the policy, shape ``(S, A)`` or ``(..., S, A)``: a batch passed directly is about
        3x faster than ``jax.vmap`` over single ones (which also works).
      pi_hat: the behaviour policy, broadcasting against ``pi``, or None (no KL).
      discount: multiplies the reward of step ``t`` by ``discount ** t`` (the other fields
        are undiscounted); None: undiscounted.
      unroll: ``lax.scan``'s unroll.

    Returns:
      An ``ExactEvaluation`` with the batch shape of ``pi``.
    """
    pi = jnp.asarray(pi)
    if not jnp.issubdtype(pi.dtype, jnp.floating):
        pi = pi.astype(jnp.float32)
    _check_shape(mdp, pi, "pi")
    batch_shape = pi.shape[:-2]
    if pi_hat is None:
        kl_s = jnp.zeros(pi.shape[:-1], pi.dtype)
    else:
        pi_hat = jnp.asarray(pi_hat, pi.dtype)
        _check_shape(mdp, pi_hat, "pi_hat")
        pi_hat = jnp.broadcast_to(pi_hat, jnp.broadcast_shapes(pi.shape, pi_hat.shape))
        pi = jnp.broadcast_to(pi, pi_hat.shape)
        batch_shape = pi.shape[:-2]
        kl_s = state_kl(pi, pi_hat)
    if pi.ndim == 2:
        return _forward(mdp, pi, kl_s, discount, unroll)
    flat_pi = pi.reshape(-1, mdp.n_states, mdp.n_actions)
    flat_kl = kl_s.reshape(-1, mdp.n_states)
    res = _forward(mdp, flat_pi, flat_kl, discount, unroll)
    *scalars, visits = res
    return ExactEvaluation(
        *(x.reshape(batch_shape) for x in scalars), visits.reshape(*batch_shape, mdp.n_states)
    )


def _check_shape(mdp: GridMDP, x, name: str) -> None:
    if x.ndim < 2 or x.shape[-2:] != (mdp.n_states, mdp.n_actions):
        raise InputError(
            f"{name} must have shape (..., n_states, n_actions) = (..., {mdp.n_states}, "
            f"{mdp.n_actions}) for {mdp.task_id}, got {x.shape}"
        )


def exact_return(mdp: GridMDP, pi, *, discount: float | None = None):
    """Exact expected (undiscounted unless ``discount``) return J(pi), eq. (1) of the paper.

    Args:
      mdp: the enumerated task.
      pi: the policy, shape ``(..., S, A)``.
      discount: optional discount of the reward of step ``t``.

    Returns:
      ``J(pi)``, with the batch shape of ``pi``.
    """
    return exact_evaluation(mdp, pi, discount=discount).expected_return


def goal_probability(mdp: GridMDP, pi):
    """Probability that pi reaches the goal within ``max_steps`` steps.

    Args:
      mdp: the enumerated task.
      pi: the policy, shape ``(..., S, A)``.

    Returns:
      The probability, with the batch shape of ``pi``.
    """
    return exact_evaluation(mdp, pi).goal_probability


def trajectory_kl(mdp: GridMDP, pi, pi_hat):
    """Exact ``KL[p^pi || p^pi_hat]`` between the trajectory distributions (Theorem 4's ``eps_1``).

    Args:
      mdp: the enumerated task.
      pi: the policy, shape ``(..., S, A)``.
      pi_hat: the behaviour policy, broadcasting against it.

    Returns:
      The KL, with the batch shape of ``pi``.
    """
    return exact_evaluation(mdp, pi, pi_hat).trajectory_kl
