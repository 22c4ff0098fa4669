"""Networks and action distributions of SAC and TD3 (Tianshou's MuJoCo architecture).

All actions live in the normalised box ``[-1, 1]^d``; the training loop maps them to a
task's bounds. Layers use PyTorch's default initialisation (weights and biases uniform in
``+-1/sqrt(fan_in)``), as in Tianshou, which the paper built on. Twin critics are one
ensemble: parameters stacked on a leading axis and evaluated with ``jax.vmap``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
ACTION_CLIP = 1.0 - 1e-6
"""Stored actions are clipped to ``+-ACTION_CLIP`` before ``atanh`` (tanh saturates in f32)."""


class TorchDense(nn.Module):
    """``nn.Dense`` with PyTorch's default initialisation."""

    features: int

    @nn.compact
    def __call__(self, x):
        fan_in = x.shape[-1]
        bound = 1.0 / math.sqrt(fan_in)
        init = lambda key, shape, dtype=jnp.float32: jax.random.uniform(  # noqa: E731
            key, shape, dtype, -bound, bound
        )
        kernel = self.param("kernel", init, (fan_in, self.features))
        bias = self.param("bias", init, (self.features,))
        return x @ kernel + bias


class MLP(nn.Module):
    """ReLU layers of the given widths, PyTorch's default initialisation (``TorchDense``)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(TorchDense(width)(x))
        return x


class GaussianActor(nn.Module):
    """SAC actor: state -> (mean, log_std) of the pre-tanh Gaussian, log_std clipped to [-20, 2]."""

    hidden: Sequence[int]
    act_dim: int

    @nn.compact
    def __call__(self, obs):
        h = MLP(self.hidden)(obs)
        mean = TorchDense(self.act_dim)(h)
        log_std = jnp.clip(TorchDense(self.act_dim)(h), LOG_STD_MIN, LOG_STD_MAX)
        return mean, log_std


class DeterministicActor(nn.Module):
    """TD3 actor: state -> tanh(...) in [-1, 1]^d."""

    hidden: Sequence[int]
    act_dim: int

    @nn.compact
    def __call__(self, obs):
        return jnp.tanh(TorchDense(self.act_dim)(MLP(self.hidden)(obs)))


class Critic(nn.Module):
    """Q(s, a) from the concatenated state and action; returns shape (batch,)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        return TorchDense(1)(MLP(self.hidden)(x))[..., 0]


def init_ensemble(module: nn.Module, key, n: int, *example):
    """Parameters of ``n`` independent copies of ``module``, stacked on a leading axis.

    Args:
      module: the flax module.
      key: a JAX PRNG key.
      n: the number of copies.
      *example: example inputs for ``module.init``.

    Returns:
      The stacked parameters.
    """
    return jax.vmap(lambda k: module.init(k, *example))(jax.random.split(key, n))


def polyak(target, online, tau: float):
    """``target <- (1 - tau) target + tau online``, leaf by leaf.

    Args:
      target: the target parameters.
      online: the online parameters, same structure.
      tau: the Polyak rate, in (0, 1].

    Returns:
      The new target parameters.
    """
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


# ---- densities -----------------------------------------------------------------------


def _log_one_minus_tanh_sq(u):
    """``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))``, stable for large |u|."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def _normal_logp(x, mean, log_std):
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def tanh_gaussian_sample(mean, log_std, key):
    """``a = tanh(u)``, ``u ~ N(mean, exp(log_std)^2)``, and ``log pi(a|s)`` in action space.

    ``log pi(a) = log N(u) - sum log(1 - tanh(u)^2)`` (change of variables).

    Args:
      mean: the Gaussian's mean, shape ``(..., d)``.
      log_std: its log standard deviation, same shape.
      key: a JAX PRNG key.

    Returns:
      ``(action, log_prob)``: shapes ``(..., d)`` and ``(...)``.
    """
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)
    logp = _normal_logp(u, mean, log_std) - jnp.sum(_log_one_minus_tanh_sq(u), axis=-1)
    return jnp.tanh(u), logp


def _stored_u(action):
    """``u = atanh(a)`` of a stored action, ``|a|`` clipped to ``ACTION_CLIP`` first."""
    return jnp.arctanh(jnp.clip(action, -ACTION_CLIP, ACTION_CLIP))


def tanh_gaussian_log_prob(mean, log_std, action):
    """``log pi(a|s)`` of a given (stored) action ``a`` in (-1, 1)^d under the tanh-Gaussian.

    Inverts the tanh (``u = atanh(a)``, with ``|a|`` clipped to ``ACTION_CLIP``); the same
    action space as ``tanh_gaussian_sample``, so the two agree on an unsaturated action.

    Args:
      mean: the Gaussian's mean, shape ``(..., d)``.
      log_std: its log standard deviation, same shape.
      action: the stored action.

    Returns:
      The log-density on the box, shape ``(...)``.
    """
    u = _stored_u(action)
    return _normal_logp(u, mean, log_std) - jnp.sum(_log_one_minus_tanh_sq(u), axis=-1)


def pre_tanh_log_prob(mean, log_std, action):
    """``log N(u; mean, std^2)`` of ``u = atanh(a)``: the tanh-Gaussian without its Jacobian.

    That is ``tanh_gaussian_log_prob(...) + tanh_log_det(action)``.

    Args:
      mean: the Gaussian's mean, shape ``(..., d)``.
      log_std: its log standard deviation, same shape.
      action: the stored action in (-1, 1)^d.

    Returns:
      The log-density of ``u``, shape ``(...)``.
    """
    u = _stored_u(action)
    return _normal_logp(u, mean, log_std)


def tanh_log_det(action):
    """``sum_i log(1 - a_i^2)``: ``log |da/du|`` of ``a = tanh(u)`` at a stored action.

    ``|a|`` is clipped to ``ACTION_CLIP``. A density on the box plus this is the density of
    ``u``.

    Args:
      action: the stored action, shape ``(..., d)``.

    Returns:
      The log-determinant, shape ``(...)``.
    """
    u = _stored_u(action)
    return jnp.sum(_log_one_minus_tanh_sq(u), axis=-1)


def gaussian_log_density(action, mean, sigma: float):
    """``log N(a; mean, sigma^2 I)``, summed over the action axis (TD3's behaviour policy).

    Args:
      action: the actions, shape ``(..., d)``.
      mean: the means, same shape.
      sigma: the standard deviation, > 0.

    Returns:
      The log-density, shape ``(...)``.
    """
    return _normal_logp(action, mean, jnp.full_like(mean, math.log(sigma)))


def uniform_log_density(act_dim: int) -> float:
    """``log`` of the uniform density on ``[-1, 1]^d``: the random warm-up's behaviour policy.

    Args:
      act_dim: d.

    Returns:
      ``-d log 2``.
    """
    return -act_dim * math.log(2.0)
