"""The BIRIS regularizers (paper Sec. 4.2-4.3 and Appendix F).

- ``biris_penalty``: the trajectory-level term ``L(pi, B) = mean_i |1 - prod_t pi/pi_hat|``
  (Sec. 4.2); on the buffer that trained pi it is Theorem 4's ``eps_2``.
- ``state_biris_penalty``: the state-level surrogate ``L_BR = mean_{(s,a)} |pi/pi_hat - 1|``
  (Sec. 4.3) used by the actor-critic variants.
- ``sac_log_ratio``: ``log pi(a|s) - clip(log pi_hat(a|s), beta, 0)`` of SAC+BIRIS.
  The clip's upper end is 0: wherever ``log pi_hat > 0`` (common for continuous actions
  once the policy narrows) the ratio becomes ``pi(a|s)`` itself, far from 1 even when
  pi == pi_hat. That is the paper's formula; ``clip=False`` gives the plain ratio.
- ``gaussian_log_ratio``: TD3+BIRIS, for a deterministic policy explored with
  ``N(mu(s), sigma^2 I)`` noise. The paper's formula is the case sigma = 1.
- ``biris_loss``: ``L_BIRIS = L_RL + alpha * L`` (Sec. 4.2).

``|1 - exp(x)|`` is evaluated as ``|expm1(x)|``: exact near x = 0, +inf (not NaN) for
ratios beyond the float range.

The gradient at a ratio of exactly 1 (x = 0) is a convention. The trajectory-level forms
(``biris_penalty``, ``biris_penalty_from_weights``) take the subgradient 0 there, as the
paper's PyTorch code does: the first step from pi = pi_hat is then the estimator's step
alone. ``state_biris_penalty`` keeps ``jax.numpy.abs``'s gradient 1 at x = 0, with which
the MuJoCo results of ``docs/results/`` were obtained; exact ratios of 1 occur there on
the first updates after the warm-up, whose stored ``log pi_hat`` came from the same,
not yet updated actor.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from biris._checks import check_no_nan, check_real, check_same_shape, is_concrete
from biris.errors import InputError
from biris.ope.estimators import prepare_log_ratio


def biris_penalty(target_logp, behavior_logp, *, mask=None, lengths=None) -> jax.Array:
    """``L(pi, B) = (1/m) sum_i |1 - prod_t pi(a_t|s_t) / pi_hat(a_t|s_t)|`` (Sec. 4.2).

    The term of eq. (17) of the paper; on the buffer that trained pi it is Theorem 4's
    ``eps_2``. Zero exactly when pi == pi_hat on every stored step, with the subgradient 0
    there.

    Args:
      target_logp: ``log pi(a_t|s_t)``, shape ``(m, horizon)``.
      behavior_logp: ``log pi_hat(a_t|s_t)`` of the stored steps, shape ``(m, horizon)``.
      mask: optional boolean ``(m, horizon)`` of the valid steps, as in ``biris.ope``.
      lengths: optional integer ``(m,)``: valid steps per trajectory (not with ``mask``).

    Returns:
      ``L(pi, B)``, a scalar (+inf, not NaN, beyond the float range).
    """
    log_ratio, _ = prepare_log_ratio(target_logp, behavior_logp, mask, lengths)
    return _mean_abs_expm1(log_ratio.sum(axis=1))


def biris_penalty_from_weights(log_weights, *, mask=None) -> jax.Array:
    """``L(pi, B) = mean_i |1 - w_i|`` from trajectory log-weights ``log w_i``, shape (m,).

    The same term as ``biris_penalty`` (eq. (17)) for callers that hold the log-weights.

    Args:
      log_weights: ``log w_i``, shape ``(m,)`` with m >= 1.
      mask: optional boolean ``(m,)``: the mean is over the trajectories where it is True.

    Returns:
      ``L(pi, B)``, a scalar, with the subgradient 0 at ``w_i = 1``.
    """
    log_weights = jnp.asarray(log_weights)
    if log_weights.ndim != 1 or log_weights.shape[0] == 0:
        raise InputError(
            f"log_weights must have shape (m,) with m >= 1, got {tuple(log_weights.shape)}"
        )
    if mask is None:
        check_no_nan("log_weights", log_weights)
        return _mean_abs_expm1(log_weights)
    return _masked_mean("log_weights", _abs_expm1, log_weights, mask)


def _abs_expm1(x):
    """``|expm1(x)|`` with the gradient 0 at x = 0 (``sign`` has gradient 0 everywhere)."""
    e = jnp.expm1(x)
    return e * jnp.sign(e)


@jax.jit
def _mean_abs_expm1(x):
    return jnp.mean(_abs_expm1(x))


def state_biris_penalty(log_ratio, *, mask=None) -> jax.Array:
    """``L_BR = mean_{(s,a) in B} |pi(a|s)/pi_hat(a|s) - 1|`` from per-pair log-ratios (Sec. 4.3).

    The state-level surrogate of eq. (20) of the paper, which the actor-critic variants add
    to the actor loss. Its gradient at a ratio of exactly 1 is ``jax.numpy.abs``'s, 1.

    Args:
      log_ratio: ``log pi(a|s) - log pi_hat(a|s)`` of a batch of transitions, any shape
        (``sac_log_ratio`` or ``gaussian_log_ratio`` give it).
      mask: optional boolean of the same shape: the pairs that count.

    Returns:
      ``L_BR``, a scalar.
    """
    log_ratio = jnp.asarray(log_ratio)
    if log_ratio.size == 0:
        raise InputError("empty batch: log_ratio has no entries")
    abs_expm1 = lambda x: jnp.abs(jnp.expm1(x))  # noqa: E731  (gradient 1 at x = 0)
    if mask is None:
        check_no_nan("log_ratio", log_ratio)
        return jnp.mean(abs_expm1(log_ratio))
    return _masked_mean("log_ratio", abs_expm1, log_ratio, mask)


def _masked_mean(name: str, terms_of, x, mask):
    """Mean of ``terms_of(x)`` over the entries where ``mask`` is True."""
    mask = jnp.asarray(mask, dtype=bool)
    check_same_shape("mask", mask, name, x)
    check_no_nan(name, x, mask)
    if is_concrete(mask) and not bool(mask.any()):
        raise InputError("empty batch: mask selects no entries")
    # mask before expm1: a huge masked-out entry would otherwise give inf * 0 = NaN gradients
    terms = terms_of(jnp.where(mask, x, 0.0))
    return jnp.sum(jnp.where(mask, terms, 0.0)) / jnp.sum(mask)


def sac_log_ratio(log_pi, log_pi_hat, *, beta: float = -1.0, clip: bool = True) -> jax.Array:
    """SAC+BIRIS log-ratio ``log pi(a|s) - clip(log pi_hat(a|s), beta, 0)`` (Appendix F).

    Both log-densities must be taken in the same action space (scaling Jacobians then
    cancel). The clip's upper end is 0: where ``log pi_hat > 0`` the ratio is ``pi(a|s)``
    itself, as the paper's formula has it.

    Args:
      log_pi: ``log pi(a|s)`` of the current actor at the stored actions.
      log_pi_hat: ``log pi_hat(a|s)`` stored with them, same shape.
      beta: the clip's lower end, <= 0 (the paper's default -1).
      clip: False gives the plain ``log pi - log pi_hat``.

    Returns:
      The log-ratio, shaped as ``log_pi``.
    """
    beta = check_real("beta", beta, high=0.0)
    log_pi = jnp.asarray(log_pi)
    log_pi_hat = jnp.asarray(log_pi_hat)
    check_same_shape("log_pi_hat", log_pi_hat, "log_pi", log_pi)
    check_no_nan("log_pi", log_pi)
    check_no_nan("log_pi_hat", log_pi_hat)
    if clip:
        log_pi_hat = jnp.clip(log_pi_hat, beta, 0.0)
    return log_pi - log_pi_hat


def gaussian_log_ratio(action, mean, behavior_mean, *, sigma: float = 1.0) -> jax.Array:
    """``log N(a; mu(s), sigma^2 I) - log N(a; mu_hat(s), sigma^2 I)`` (TD3+BIRIS, Appendix F).

    ``= (||a - mu_hat(s)||^2 - ||a - mu(s)||^2) / (2 sigma^2)``, summed over the last
    (action) axis. sigma = 1 is the paper's formula; the exploration noise's own sigma
    (e.g. 0.1) is the true behaviour density.

    Args:
      action: the stored actions, shape ``(..., act_dim)``.
      mean: ``mu(s)`` of the current deterministic actor, same shape.
      behavior_mean: ``mu_hat(s)`` of the actor that chose the stored action, same shape.
      sigma: the Gaussian's standard deviation, > 0.

    Returns:
      The log-ratio, shape ``action.shape[:-1]``.
    """
    sigma = check_real("sigma", sigma, low=0.0, low_open=True)
    action = jnp.asarray(action)
    mean = jnp.asarray(mean)
    behavior_mean = jnp.asarray(behavior_mean)
    if not (action.shape == mean.shape == behavior_mean.shape):
        raise InputError(
            "action, mean and behavior_mean must have one shape, got "
            f"{tuple(action.shape)}, {tuple(mean.shape)}, {tuple(behavior_mean.shape)}"
        )
    if action.ndim == 0:
        raise InputError("action must have an action axis (last axis), got a scalar")
    sq_hat = jnp.sum((action - behavior_mean) ** 2, axis=-1)
    sq = jnp.sum((action - mean) ** 2, axis=-1)
    return (sq_hat - sq) / (2.0 * sigma**2)


def biris_loss(nominal_loss, penalty, alpha: float) -> jax.Array:
    """``L_BIRIS(pi, B) = L_RL(pi, B) + alpha * L(pi, B)`` with ``alpha >= 0`` (Sec. 4.2).

    The BIRIS objective of eq. (18) of the paper.

    Args:
      nominal_loss: ``L_RL``, the loss of the underlying off-policy algorithm.
      penalty: ``L`` (``biris_penalty``) or its surrogate ``L_BR`` (``state_biris_penalty``).
      alpha: the weight, >= 0 (0: the nominal loss alone).

    Returns:
      ``L_RL + alpha * L``.
    """
    alpha = check_real("alpha", alpha, low=0.0)
    return nominal_loss + alpha * penalty


__all__ = [
    "biris_loss",
    "biris_penalty",
    "biris_penalty_from_weights",
    "gaussian_log_ratio",
    "sac_log_ratio",
    "state_biris_penalty",
]
