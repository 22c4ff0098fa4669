"""The MiniGrid harness's training: full-batch Adam on a buffer's sufficient statistics.

A trajectory enters a method's objective only through its visit counts per distinct
state image, so ``log w_i = sum_{u,a} N_i[u, a] (log pi(a|u) - log pi_hat(a|u))``; each
(method, seed) pair takes its steps in one ``jax.lax.scan``, and the pairs are vmapped.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from biris.gridworld.methods import TrainInputs, get_family


class Buffer(NamedTuple):
    """A seed's buffer as sufficient statistics, padded to the stream length."""

    counts_u: jax.Array  # (m_stream, U, A) visit counts per distinct image
    returns: jax.Array  # (m_stream,)
    mask: jax.Array  # (m_stream,) True for the first m trajectories: the buffer


def log_weights(counts_u, logp_u, logp_hat_u):
    """The log importance weights of a buffer's trajectories from their visit counts.

    ``log w_i = sum_{u,a} N_i[u, a] (log pi(a|u) - log pi_hat(a|u))`` over the distinct
    images u (eq. (2)'s weight, in log space).

    Args:
      counts_u: visit counts per trajectory, distinct image and action, ``(m, U, A)``.
      logp_u: log pi per image, ``(U, A)``.
      logp_hat_u: log pi_hat per image, ``(U, A)``.

    Returns:
      The log-weights, ``(m,)``.
    """
    return jnp.einsum("mua,ua->m", counts_u, logp_u - logp_hat_u)


def _objective(family: str, estimator: str):
    """The loss of a registered family on a buffer, as the training step calls it."""
    loss_fn = get_family(family).loss

    def loss(logp_u, buf: Buffer, logp_ref_u, coef):
        log_w = log_weights(buf.counts_u, logp_u, logp_ref_u)
        x = TrainInputs(log_w, buf.returns, buf.mask, buf.counts_u, logp_u, logp_ref_u)
        return loss_fn(x, estimator, coef)

    return loss


def _train(
    net,
    family,
    estimator,
    n_steps,
    params,
    opt_state,
    logp_ref_u,
    first,
    buf,
    images,
    coef,
    lr,
    limit,
):
    """``n_steps`` full-batch Adam steps for one (method, seed); vmapped by the caller.

    The log-weights are taken against ``logp_ref_u``, log pi_hat as this very program
    computes it: on the ``first`` segment, step 0 (where the parameters are still the
    behaviour network's) sets it from its own forward pass, so that the log-weights are
    exactly 0 there and the first BIRIS gradient is exactly 0, as in the paper's code;
    later segments carry it on. Steps from ``limit`` on leave the parameters unchanged
    (a method that takes fewer steps than others of its batch).
    """
    loss_fn = _objective(family, estimator)
    adam = optax.scale_by_adam()

    def step(carry, t):
        params, opt_state, logp_ref_u = carry

        def total(p):
            logp_u = jax.nn.log_softmax(net.apply(p, images))
            ref = jnp.where(first & (t == 0), jax.lax.stop_gradient(logp_u), logp_ref_u)
            return loss_fn(logp_u, buf, ref, coef), ref

        grads, logp_ref_u = jax.grad(total, has_aux=True)(params)
        updates, opt_state = adam.update(grads, opt_state, params)
        rate = jnp.where(t < limit, lr, 0.0)
        params = jax.tree.map(lambda p, u: p - rate * u, params, updates)
        return (params, opt_state, logp_ref_u), None

    carry = (params, opt_state, logp_ref_u)
    (params, opt_state, logp_ref_u), _ = jax.lax.scan(step, carry, jnp.arange(n_steps))
    return params, opt_state, logp_ref_u


@jax.jit
def adam_init(params):
    """Adam's state for parameters with leading axes (methods, seeds).

    Args:
      params: the networks' parameters, leading axes ``(k, N)``.

    Returns:
      The optimiser state, with the same leading axes.
    """
    return jax.vmap(jax.vmap(optax.scale_by_adam().init))(params)


@partial(jax.jit, static_argnames=("net", "family", "estimator", "n_steps"))
def train_batch(
    net,
    family,
    estimator,
    n_steps,
    params,
    opt_state,
    logp_ref_u,
    first,
    buf,
    images,
    coefs,
    lrs,
    limits,
):
    """Train (method, seed) pairs: params and references have leading axes (k methods, N seeds).

    Args:
      net: the policy network (static).
      family: the registered method family whose loss is minimised (static).
      estimator: ``"is"`` or ``"wis"`` (static).
      n_steps: the full-batch Adam steps of this segment (static).
      params: the parameters, ``(k, N, ...)``.
      opt_state: Adam's state, ``(k, N, ...)``.
      logp_ref_u: log pi_hat per image as the program computed it, ``(k, N, U, A)``.
      first: whether this is the first segment (step 0 sets ``logp_ref_u``).
      buf: each seed's ``Buffer``, leading axis ``N``.
      images: the task's distinct images.
      coefs: each method's coefficient, ``(k,)``.
      lrs: each method's learning rate, ``(k,)``.
      limits: each method's step count, ``(k,)``: steps from it on change nothing.

    Returns:
      ``(params, opt_state, logp_ref_u, logp)``, logp being log pi per image after the
      segment, ``(k, N, U, A)``.
    """
    train = jax.vmap(
        jax.vmap(
            partial(_train, net, family, estimator, n_steps),
            in_axes=(0, 0, 0, None, 0, None, None, None, None),
        ),
        in_axes=(0, 0, 0, None, None, None, 0, 0, 0),
    )
    params, opt_state, logp_ref_u = train(
        params, opt_state, logp_ref_u, first, buf, images, coefs, lrs, limits
    )
    logp = jax.vmap(jax.vmap(lambda p: jax.nn.log_softmax(net.apply(p, images))))(params)
    return params, opt_state, logp_ref_u, logp
