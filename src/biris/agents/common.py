"""What SAC and TD3 share: the batch a learner sees, the agent interface and the
gradient step of one loss."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import optax


class Batch(NamedTuple):
    """Sampled transitions plus their importance weights (all ones for uniform replay).

    Shapes: ``obs``/``next_obs`` (B, obs_dim), ``action`` (B, act_dim) in [-1, 1], the rest (B,).
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    behavior_logp: jax.Array
    weight: jax.Array


class Agent(NamedTuple):
    """Pure functions of one agent; the training loop vmaps them over seeds.

    - ``init(key) -> state``: networks and optimiser states, one pytree.
    - ``update(state, batch, key, actor_step) -> (state, metrics)``: one gradient step of
      the critics (and, when the static ``actor_step`` is true, of the actor and the
      target networks). ``metrics["td_error"]`` (B,) feeds the priorities.
    - ``explore(state, obs, key) -> (action, behavior_logp)``: the behaviour action and
      its log-density, stored with the transition.
    - ``greedy(state, obs) -> action``: the deterministic test-time action.
    - ``q_value(state, obs, action) -> (B,)``: the mean of the twin critics.
    - ``is_actor_step(update_index) -> bool``: TD3's delayed actor (always true for SAC).
    """

    init: Callable[[jax.Array], Any]
    update: Callable[..., tuple[Any, dict]]
    explore: Callable[..., tuple[jax.Array, jax.Array]]
    greedy: Callable[..., jax.Array]
    q_value: Callable[..., jax.Array]
    is_actor_step: Callable[[int], bool]


def fast_compile() -> bool:
    """Whether ``BIRIS_FAST_COMPILE=1`` is set: compile at XLA optimisation level 0.

    About 5x faster to compile, slower to run at full size; meant for tests and smoke runs.

    Returns:
      True when the variable is 1.
    """
    return os.environ.get("BIRIS_FAST_COMPILE", "") not in ("", "0")


def jit(fn, **kwargs):
    """``jax.jit`` with the compile options chosen by ``fast_compile()``.

    Args:
      fn: the function.
      **kwargs: passed to ``jax.jit`` (``static_argnames=``, ``donate_argnums=``, ...).

    Returns:
      The compiled function.
    """
    if fast_compile():
        kwargs["compiler_options"] = {"xla_backend_optimization_level": 0}
    return jax.jit(fn, **kwargs)


def gradient_update_fn(loss_fn, optimizer: optax.GradientTransformation, *, has_aux=False):
    """One gradient step of ``loss_fn`` on its first argument, as Brax's.

    The returned ``update(params, *args, optimizer_state)`` computes the loss and its
    gradient at ``params``, turns the gradient into updates with ``optimizer`` and applies
    them.

    Args:
      loss_fn: ``loss_fn(params, *args) -> loss`` (``(loss, aux)`` with ``has_aux``).
      optimizer: the optax optimiser of ``params``.
      has_aux: whether ``loss_fn`` returns ``(loss, aux)``.

    Returns:
      ``update(params, *args, optimizer_state) -> (value, params, optimizer_state)``,
      ``value`` what ``loss_fn`` returned at the old ``params``.
    """
    loss_and_grad = jax.value_and_grad(loss_fn, has_aux=has_aux)

    def update(params, *args, optimizer_state):
        value, grads = loss_and_grad(params, *args)
        updates, optimizer_state = optimizer.update(grads, optimizer_state)
        return value, optax.apply_updates(params, updates), optimizer_state

    return update
