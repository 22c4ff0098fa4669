"""Importance-sampling estimators of J(pi) from a replay buffer (paper Sec. 3, eq. (2)).

All estimators take per-step arrays of shape ``(n_trajectories, horizon)``:

- ``target_logp[i, t]``   = log pi(a_t | s_t) of the policy being evaluated,
- ``behavior_logp[i, t]`` = log pi_hat_i(a_t | s_t) of the policy that collected trajectory i
  (one behaviour policy per trajectory is the paper's multi-behaviour form: it falls out
  of storing the behaviour log-probability of every step),
- ``rewards[i, t]``,

and either a boolean ``mask`` of the same shape or integer ``lengths`` of shape
``(n_trajectories,)`` for padded batches of unequal lengths. Padded entries are ignored,
whatever they hold.

Everything is computed in log space: a trajectory's weight
``w_i = prod_t pi/pi_hat`` is kept as ``log w_i = sum_t (log pi - log pi_hat)`` and combined
with log-sum-exp, so that ratios of hundreds of nats give finite self-normalised
estimates and effective sample sizes. The ordinary (unnormalised) estimates can exceed
the float range; ``log_ordinary_is`` and ``log_per_decision_is`` return them as
``(log |J_hat|, sign)``, and the plain versions then return +-inf, never NaN.

The functions are pure JAX: differentiable with ``jax.grad`` (they are training
objectives), usable under ``jit``/``vmap``, and callable on numpy arrays.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from biris._checks import (
    check_array,
    check_finite_array,
    check_no_nan,
    check_real,
    check_same_shape,
    is_concrete,
)
from biris.errors import InputError


class OffPolicyBatch(NamedTuple):
    """Validated, masked per-step arrays (padded entries zeroed)."""

    log_ratio: jax.Array  # (n, T) log pi - log pi_hat, 0 where padded
    rewards: jax.Array  # (n, T) discounted rewards gamma^t r_t, 0 where padded
    mask: jax.Array  # (n, T) bool


def step_mask(shape: tuple[int, int], mask=None, lengths=None) -> jax.Array:
    """Boolean validity mask of shape ``(n, T)`` from ``mask`` or ``lengths`` (not both).

    Args:
      shape: ``(n, T)``, the shape of the per-step arrays.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).

    Returns:
      A boolean array of ``shape``: ``mask`` itself, ``t < lengths[i]``, or all True.
    """
    if (
        not isinstance(shape, tuple | list)
        or len(shape) != 2
        or not all(isinstance(d, int | np.integer) and not isinstance(d, bool) for d in shape)
        or min(shape) < 0
    ):
        raise InputError(f"shape must be a pair (n, horizon) of integers >= 0, got {shape!r}")
    n, horizon = (int(d) for d in shape)
    if mask is not None and lengths is not None:
        raise InputError("give either mask or lengths, not both")
    # numpy for concrete inputs (no device dispatch), jnp for tracers
    xp = np
    if mask is not None:
        mask = check_array("mask", mask, kinds="biuf", what="an array of booleans")
        xp = np if is_concrete(mask) else jnp
        mask = xp.asarray(mask)
        if mask.shape != (n, horizon):
            raise InputError(f"mask must have shape {(n, horizon)}, got {tuple(mask.shape)}")
        return mask.astype(bool)
    if lengths is not None:
        lengths = check_array("lengths", lengths, kinds="iu", what="an array of integers")
        xp = np if is_concrete(lengths) else jnp
        lengths = xp.asarray(lengths)
        if lengths.shape != (n,):
            raise InputError(f"lengths must have shape ({n},), got {tuple(lengths.shape)}")
        if xp is np:
            lo, hi = int(lengths.min()), int(lengths.max())
            if lo < 0 or hi > horizon:
                raise InputError(
                    f"lengths must lie in [0, {horizon}] (the horizon), got values in [{lo}, {hi}]"
                )
        return xp.arange(horizon)[None, :] < lengths[:, None]
    return np.ones((n, horizon), dtype=bool)


def prepare_log_ratio(target_logp, behavior_logp, mask=None, lengths=None):
    """Check shapes and values; return ``(log_ratio, mask)`` with padded log-ratios set to 0.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).

    Returns:
      ``(log_ratio, mask)``: ``log pi - log pi_hat`` of shape ``(n, T)`` with 0 at padded
      steps, and the boolean validity mask.

    Raises:
      InputError: on mismatched shapes, NaN, or a +inf log-probability at a valid step.
    """
    target_logp = jnp.asarray(check_array("target_logp", target_logp))
    behavior_logp = jnp.asarray(check_array("behavior_logp", behavior_logp))
    _check_pair(target_logp, behavior_logp)
    valid = step_mask(target_logp.shape, mask, lengths)
    _check_logp(target_logp, behavior_logp, valid)
    return _masked_log_ratio(target_logp, behavior_logp, valid), valid


def _check_pair(target_logp, behavior_logp) -> None:
    if target_logp.ndim != 2:
        raise InputError(
            "target_logp must have shape (n_trajectories, horizon), "
            f"got shape {tuple(target_logp.shape)}"
        )
    check_same_shape("behavior_logp", behavior_logp, "target_logp", target_logp)
    if target_logp.shape[0] == 0:
        raise InputError("empty batch: at least one trajectory is needed")
    if target_logp.shape[1] == 0:
        raise InputError("empty batch: the horizon is 0")


def _check_logp(target_logp, behavior_logp, valid) -> None:
    # log pi = -inf (an action the target never takes) is a legitimate zero ratio;
    # log pi_hat = -inf would mean the behaviour policy took an impossible action.
    check_no_nan("target_logp", target_logp, valid)
    check_no_nan("behavior_logp", behavior_logp, valid)
    if is_concrete(behavior_logp) and is_concrete(valid):
        if np.any(np.asarray(behavior_logp)[np.asarray(valid)] == -np.inf):
            raise InputError(
                "behavior_logp contains -inf: the behaviour policy cannot have taken an "
                "action of probability 0"
            )


@jax.jit
def _masked_log_ratio(target_logp, behavior_logp, valid):
    return jnp.where(valid, target_logp - behavior_logp, 0.0)


@jax.jit
def _discounted_rewards(rewards, valid, discount):
    gammas = discount ** jnp.arange(rewards.shape[1], dtype=rewards.dtype)
    return jnp.where(valid, rewards, 0.0) * gammas[None, :]


def _prepare(target_logp, behavior_logp, rewards, mask, lengths, discount) -> OffPolicyBatch:
    log_ratio, valid = prepare_log_ratio(target_logp, behavior_logp, mask, lengths)
    rewards = jnp.asarray(check_array("rewards", rewards))
    check_same_shape("rewards", rewards, "target_logp", log_ratio)
    check_finite_array("rewards", rewards, valid)
    discount = check_real("discount", discount, low=0.0, high=1.0, low_open=True)
    return OffPolicyBatch(log_ratio, _discounted_rewards(rewards, valid, discount), valid)


def trajectory_log_weights(target_logp, behavior_logp, *, mask=None, lengths=None) -> jax.Array:
    """``log w_i = sum_t log pi(a_t|s_t) - log pi_hat_i(a_t|s_t)``, shape ``(n,)``.

    The log of the trajectory ratio ``p^pi(tau_i) / p^pi_hat(tau_i)`` (eq. (3) of the paper
    defines ``p^pi``): the transitions cancel, leaving ``prod_t pi / pi_hat``, eq. (16).

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).

    Returns:
      The trajectory log-weights, shape ``(n,)``.
    """
    log_ratio, _ = prepare_log_ratio(target_logp, behavior_logp, mask, lengths)
    return log_ratio.sum(axis=1)


@jax.jit
def _signed_log_mean(log_terms: jax.Array, coeffs: jax.Array, count):
    """``log |mean(exp(log_terms) * coeffs)|`` and its sign, over all entries."""
    log_abs, sign = logsumexp(log_terms, b=coeffs, return_sign=True)
    return log_abs - jnp.log(count), sign


def _signed_exp(log_abs, sign):
    # sign is 0 exactly when the sum is 0 (log_abs = -inf): exp gives 0, never NaN.
    return sign * jnp.exp(log_abs)


@partial(jax.jit, static_argnames="axis")
def _self_normalised(log_w: jax.Array, values: jax.Array, axis: int) -> jax.Array:
    """``sum w * v / sum w`` along ``axis``; 0 where every weight is 0."""
    peak = jnp.max(log_w, axis=axis, keepdims=True)
    peak = jax.lax.stop_gradient(jnp.where(jnp.isfinite(peak), peak, 0.0))
    w = jnp.exp(log_w - peak)  # the largest finite weight becomes 1: no under/overflow
    total = jnp.sum(w, axis=axis)
    safe = jnp.where(total > 0, total, 1.0)
    return jnp.sum(w * values, axis=axis) / safe


def _check_weights(log_weights, returns=None, mask=None):
    log_weights = jnp.asarray(check_array("log_weights", log_weights))
    if log_weights.ndim != 1:
        raise InputError(f"log_weights must have shape (n,), got {tuple(log_weights.shape)}")
    if log_weights.shape[0] == 0:
        raise InputError("empty batch: log_weights has no entries")
    if mask is not None:
        mask = jnp.asarray(check_array("mask", mask, kinds="biuf", what="an array of booleans"))
        check_same_shape("mask", mask, "log_weights", log_weights)
        mask = mask.astype(bool)
        if is_concrete(mask) and not bool(np.any(np.asarray(mask))):
            raise InputError("empty batch: mask selects no trajectory")
    check_no_nan("log_weights", log_weights, mask)
    if returns is None:
        return log_weights, mask
    returns = jnp.asarray(check_array("returns", returns))
    check_same_shape("returns", returns, "log_weights", log_weights)
    check_finite_array("returns", returns, mask)
    if mask is None:
        return log_weights, returns, None
    # masked-out trajectories: weight 0 and return 0, so padding can hold anything
    return jnp.where(mask, log_weights, -jnp.inf), jnp.where(mask, returns, 0.0), mask


def log_ordinary_is_from_weights(log_weights, returns, *, mask=None):
    """Trajectory-wise IS from log-weights ``log w_i`` and returns ``R_i``: ``(log |J_hat|, sign)``.

    For callers that hold sufficient statistics (e.g. visit counts) instead of per-step
    arrays; ``log_ordinary_is`` is this applied to ``trajectory_log_weights``.

    Args:
      log_weights: ``log w_i``, shape ``(n,)``.
      returns: ``R_i``, shape ``(n,)``.
      mask: optional boolean ``(n,)``: the mean is over the trajectories where it is True
        (padded batches of different buffer sizes).

    Returns:
      ``(log |J_hat|, sign)`` of ``J_hat = (1/n) sum_i w_i R_i`` (eq. (2) of the paper);
      ``log |J_hat|`` is -inf when ``J_hat`` is 0.
    """
    log_weights, returns, mask = _check_weights(log_weights, returns, mask)
    count = log_weights.shape[0] if mask is None else jnp.sum(mask)
    return _signed_log_mean(log_weights, returns, count)


def ordinary_is_from_weights(log_weights, returns, *, mask=None) -> jax.Array:
    """``(1/n) sum_i w_i R_i`` from log-weights; +-inf (never NaN) beyond the float range.

    Args:
      log_weights: ``log w_i``, shape ``(n,)``.
      returns: ``R_i``, shape ``(n,)``.
      mask: optional boolean ``(n,)``: the mean is over the trajectories where it is True.

    Returns:
      The IS estimate of eq. (2), a scalar.
    """
    return _signed_exp(*log_ordinary_is_from_weights(log_weights, returns, mask=mask))


def weighted_is_from_weights(log_weights, returns, *, mask=None) -> jax.Array:
    """``sum_i w_i R_i / sum_i w_i`` from log-weights; 0 when every weight is 0.

    Args:
      log_weights: ``log w_i``, shape ``(n,)``.
      returns: ``R_i``, shape ``(n,)``.
      mask: optional boolean ``(n,)``: only the trajectories where it is True count.

    Returns:
      The weighted (self-normalised) IS estimate, a scalar.
    """
    log_weights, returns, _ = _check_weights(log_weights, returns, mask)
    return _self_normalised(log_weights, returns, axis=0)


def log_ordinary_is(
    target_logp, behavior_logp, rewards, *, mask=None, lengths=None, discount: float = 1.0
):
    """Trajectory-wise IS in the log domain: ``(log |J_hat|, sign)``.

    ``J_hat = (1/n) sum_i w_i R_i`` with ``R_i = sum_t gamma^t r_{i,t}``: eq. (2) of the
    paper, the IS estimate of ``J(pi)`` from a buffer collected by ``pi_hat_1..pi_hat_n``.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      rewards: ``r_{i,t}``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).
      discount: ``gamma`` in [0, 1] of ``R_i = sum_t gamma^t r_{i,t}`` (1: the
        undiscounted return of the paper's MiniGrid runs).

    Returns:
      ``(log |J_hat|, sign)``, two scalars; finite where ``J_hat`` itself overflows.
    """
    b = _prepare(target_logp, behavior_logp, rewards, mask, lengths, discount)
    return log_ordinary_is_from_weights(b.log_ratio.sum(axis=1), b.rewards.sum(axis=1))


def ordinary_is(
    target_logp, behavior_logp, rewards, *, mask=None, lengths=None, discount: float = 1.0
) -> jax.Array:
    """Trajectory-wise importance sampling, eq. (2) of the paper: ``(1/n) sum_i w_i R_i``.

    Unbiased for a policy chosen independently of the buffer; the reuse bias
    (Definition 1) is what it becomes when the policy was trained on the same buffer.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      rewards: ``r_{i,t}``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).
      discount: ``gamma`` in [0, 1] of ``R_i = sum_t gamma^t r_{i,t}`` (1: the
        undiscounted return of the paper's MiniGrid runs).

    Returns:
      ``J_hat``, a scalar; +-inf (never NaN) when it exceeds the float range (use
      ``log_ordinary_is`` there).
    """
    return _signed_exp(
        *log_ordinary_is(
            target_logp, behavior_logp, rewards, mask=mask, lengths=lengths, discount=discount
        )
    )


def weighted_is(
    target_logp, behavior_logp, rewards, *, mask=None, lengths=None, discount: float = 1.0
) -> jax.Array:
    """Weighted (self-normalised) IS: ``sum_i w_i R_i / sum_i w_i``.

    The gradient flows through the denominator, as in the paper's public MiniGrid script.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      rewards: ``r_{i,t}``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).
      discount: ``gamma`` in [0, 1] of ``R_i = sum_t gamma^t r_{i,t}`` (1: the
        undiscounted return of the paper's MiniGrid runs).

    Returns:
      ``J_hat``, a scalar; 0 when every weight is 0.
    """
    b = _prepare(target_logp, behavior_logp, rewards, mask, lengths, discount)
    return weighted_is_from_weights(b.log_ratio.sum(axis=1), b.rewards.sum(axis=1))


def log_per_decision_is(
    target_logp, behavior_logp, rewards, *, mask=None, lengths=None, discount: float = 1.0
):
    """Per-decision IS in the log domain: ``(log |J_hat|, sign)``.

    ``J_hat = (1/n) sum_i sum_t gamma^t rho_{i,0:t} r_{i,t}`` with
    ``rho_{i,0:t} = prod_{k<=t} pi/pi_hat`` (Precup et al., 2000): each reward is weighted
    by the ratio of the steps before it only.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      rewards: ``r_{i,t}``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).
      discount: ``gamma`` in [0, 1] of ``R_i = sum_t gamma^t r_{i,t}`` (1: the
        undiscounted return of the paper's MiniGrid runs).

    Returns:
      ``(log |J_hat|, sign)``, two scalars.
    """
    b = _prepare(target_logp, behavior_logp, rewards, mask, lengths, discount)
    cumulative = jnp.cumsum(b.log_ratio, axis=1)
    return _signed_log_mean(cumulative, b.rewards, b.log_ratio.shape[0])


def per_decision_is(
    target_logp, behavior_logp, rewards, *, mask=None, lengths=None, discount: float = 1.0
) -> jax.Array:
    """Per-decision IS (see ``log_per_decision_is``); +-inf beyond the float range.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      rewards: ``r_{i,t}``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).
      discount: ``gamma`` in [0, 1] of ``R_i = sum_t gamma^t r_{i,t}`` (1: the
        undiscounted return of the paper's MiniGrid runs).

    Returns:
      ``J_hat``, a scalar.
    """
    return _signed_exp(
        *log_per_decision_is(
            target_logp, behavior_logp, rewards, mask=mask, lengths=lengths, discount=discount
        )
    )


def weighted_per_decision_is(
    target_logp, behavior_logp, rewards, *, mask=None, lengths=None, discount: float = 1.0
) -> jax.Array:
    """Weighted per-decision IS: ``sum_t gamma^t sum_i rho_{i,0:t} r_{i,t} / sum_i rho_{i,0:t}``.

    A trajectory that has ended keeps its final cumulative weight in later normalisers
    (its padding acts as an absorbing state where pi = pi_hat and the reward is 0), so
    with all ratios 1 the estimate is the on-policy mean return.

    Args:
      target_logp: ``log pi(a_t|s_t)`` of the evaluated policy, shape ``(n, T)``.
      behavior_logp: ``log pi_hat_i(a_t|s_t)`` of the policy that collected trajectory
        ``i``, shape ``(n, T)``.
      rewards: ``r_{i,t}``, shape ``(n, T)``.
      mask: optional boolean ``(n, T)``: the valid steps (padding ignored).
      lengths: optional integer ``(n,)``: the number of valid steps of each trajectory
        (give ``mask`` or ``lengths``, not both).
      discount: ``gamma`` in [0, 1] of ``R_i = sum_t gamma^t r_{i,t}`` (1: the
        undiscounted return of the paper's MiniGrid runs).

    Returns:
      ``J_hat``, a scalar.
    """
    b = _prepare(target_logp, behavior_logp, rewards, mask, lengths, discount)
    cumulative = jnp.cumsum(b.log_ratio, axis=1)  # padded log-ratios are 0: carried forward
    return jnp.sum(_self_normalised(cumulative, b.rewards, axis=0))


def effective_sample_size(log_weights) -> jax.Array:
    """Kish's effective sample size ``(sum w)^2 / sum w^2`` from log-weights, in log space.

    Args:
      log_weights: trajectory log-weights, shape ``(n,)`` (see ``trajectory_log_weights``).

    Returns:
      A scalar between 1 and n; 0 when every weight is 0.
    """
    log_weights, _ = _check_weights(log_weights)
    log_ess = 2.0 * logsumexp(log_weights) - logsumexp(2.0 * log_weights)
    return jnp.where(jnp.isfinite(log_ess), jnp.exp(log_ess), 0.0)
