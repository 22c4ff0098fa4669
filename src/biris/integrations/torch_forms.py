"""The BIRIS ratios and penalty (``biris.regularizers``) and the densities they read, in torch.

Each function computes what its JAX namesake computes, with the same arguments and the
same checks (a ``ValueError`` naming the argument); tests hold them equal within 1e-5 on
random inputs, the clip's edges included. For torch agents (Stable-Baselines3, Tianshou,
a CleanRL-style torch loop): add ``alpha * state_biris_penalty(log_ratio)`` to the actor
loss.

- ``sac_log_ratio``: ``log pi - clip(log pi_hat, beta, 0)`` (SAC+BIRIS, Appendix F);
- ``gaussian_log_ratio``: ``log N(a; mu, sigma^2) - log N(a; mu_hat, sigma^2)`` (TD3+BIRIS);
- ``state_biris_penalty``: ``L_BR = mean |pi/pi_hat - 1|`` (Sec. 4.3), as ``|expm1|``;
- ``tanh_gaussian_log_prob``, ``pre_tanh_log_prob``, ``tanh_log_det``,
  ``gaussian_log_density``, ``sac_biris_log_densities``: as in ``biris.agents``.
"""

from __future__ import annotations

import math

try:
    import torch
except ImportError:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "biris.integrations needs torch: python -m pip install torch==2.13.0 (the CPU "
        "wheel) first, then python -m pip install -e '.[sb3]'"
    ) from None

from biris._checks import check_real
from biris.errors import InputError

ACTION_CLIP = 1.0 - 1e-6
"""Stored actions are clipped to ``+-ACTION_CLIP`` before ``atanh`` (as ``biris.agents``)."""


def _check_no_nan(name: str, x: torch.Tensor, where: torch.Tensor | None = None) -> None:
    values = x.detach() if where is None else x.detach()[where]
    bad = torch.isnan(values) | (values == math.inf)
    if bool(bad.any()):
        kind = "NaN" if bool(torch.isnan(values).any()) else "+inf"
        raise InputError(f"{name} contains {kind} entries ({int(bad.sum())} of {values.numel()})")


def _same_shape(name: str, x: torch.Tensor, ref_name: str, ref: torch.Tensor) -> None:
    if x.shape != ref.shape:
        raise InputError(
            f"{name} must have the shape of {ref_name} {tuple(ref.shape)}, got {tuple(x.shape)}"
        )


def state_biris_penalty(log_ratio, *, mask=None) -> torch.Tensor:
    """``L_BR = mean_{(s,a) in B} |pi(a|s)/pi_hat(a|s) - 1|`` from per-pair log-ratios.

    The torch form of ``biris.regularizers.state_biris_penalty`` (eq. (20) of the paper).

    Args:
      log_ratio: ``log pi(a|s) - log pi_hat(a|s)``, any shape.
      mask: optional boolean of the same shape: the pairs that count.

    Returns:
      ``L_BR``, a scalar tensor.
    """
    log_ratio = torch.as_tensor(log_ratio)
    if log_ratio.numel() == 0:
        raise InputError("empty batch: log_ratio has no entries")
    if mask is None:
        _check_no_nan("log_ratio", log_ratio)
        return torch.mean(torch.abs(torch.expm1(log_ratio)))
    mask = torch.as_tensor(mask, dtype=torch.bool, device=log_ratio.device)
    _same_shape("mask", mask, "log_ratio", log_ratio)
    _check_no_nan("log_ratio", log_ratio, mask)
    if not bool(mask.any()):
        raise InputError("empty batch: mask selects no entries")
    # mask before expm1: a huge masked-out entry would otherwise give inf * 0 = NaN gradients
    zero = torch.zeros((), dtype=log_ratio.dtype, device=log_ratio.device)
    terms = torch.abs(torch.expm1(torch.where(mask, log_ratio, zero)))
    return torch.sum(torch.where(mask, terms, zero)) / mask.sum()


def sac_log_ratio(log_pi, log_pi_hat, *, beta: float = -1.0, clip: bool = True) -> torch.Tensor:
    """``log pi(a|s) - clip(log pi_hat(a|s), beta, 0)``, the SAC+BIRIS log-ratio (Appendix F).

    The torch form of ``biris.regularizers.sac_log_ratio``.

    Args:
      log_pi: ``log pi(a|s)`` of the current actor at the stored actions.
      log_pi_hat: the stored ``log pi_hat(a|s)``, same shape.
      beta: the clip's lower end, <= 0.
      clip: False gives ``log pi - log pi_hat``.

    Returns:
      The log-ratio, shaped as ``log_pi``.
    """
    beta = check_real("beta", beta, high=0.0)
    log_pi = torch.as_tensor(log_pi)
    log_pi_hat = torch.as_tensor(log_pi_hat, dtype=log_pi.dtype, device=log_pi.device)
    _same_shape("log_pi_hat", log_pi_hat, "log_pi", log_pi)
    _check_no_nan("log_pi", log_pi)
    _check_no_nan("log_pi_hat", log_pi_hat)
    if clip:
        log_pi_hat = torch.clamp(log_pi_hat, beta, 0.0)
    return log_pi - log_pi_hat


def gaussian_log_ratio(action, mean, behavior_mean, *, sigma: float = 1.0) -> torch.Tensor:
    """``(||a - mu_hat(s)||^2 - ||a - mu(s)||^2) / (2 sigma^2)``, summed over the last axis.

    The TD3+BIRIS log-ratio (Appendix F); the torch form of
    ``biris.regularizers.gaussian_log_ratio``.

    Args:
      action: the stored actions, shape ``(..., act_dim)``.
      mean: ``mu(s)`` of the current actor, same shape.
      behavior_mean: ``mu_hat(s)`` of the actor that chose the action, same shape.
      sigma: the Gaussian's standard deviation, > 0 (1: the paper's formula).

    Returns:
      The log-ratio, shape ``action.shape[:-1]``.
    """
    sigma = check_real("sigma", sigma, low=0.0, low_open=True)
    mean = torch.as_tensor(mean)
    action = torch.as_tensor(action, dtype=mean.dtype, device=mean.device)
    behavior_mean = torch.as_tensor(behavior_mean, dtype=mean.dtype, device=mean.device)
    if not (action.shape == mean.shape == behavior_mean.shape):
        raise InputError(
            "action, mean and behavior_mean must have one shape, got "
            f"{tuple(action.shape)}, {tuple(mean.shape)}, {tuple(behavior_mean.shape)}"
        )
    if action.ndim == 0:
        raise InputError("action must have an action axis (last axis), got a scalar")
    sq_hat = torch.sum((action - behavior_mean) ** 2, dim=-1)
    sq = torch.sum((action - mean) ** 2, dim=-1)
    return (sq_hat - sq) / (2.0 * sigma**2)


# ---- densities (those of biris.agents.networks) -------------------------------------


def _log_one_minus_tanh_sq(u):
    return 2.0 * (math.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))


def _normal_logp(x, mean, log_std):
    z = (x - mean) * torch.exp(-log_std)
    return torch.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), dim=-1)


def _stored_u(action):
    return torch.atanh(torch.clamp(action, -ACTION_CLIP, ACTION_CLIP))


def tanh_gaussian_log_prob(mean, log_std, action) -> torch.Tensor:
    """``log pi(a|s)`` of a stored action ``a`` in (-1, 1)^d under ``tanh(N(mean, std^2))``.

    Args:
      mean: the Gaussian's mean, shape ``(..., d)``.
      log_std: its log standard deviation, same shape.
      action: the stored action (clipped just inside the box before ``atanh``).

    Returns:
      The log-density on the box (tanh Jacobian included), shape ``(...)``.
    """
    u = _stored_u(torch.as_tensor(action, dtype=mean.dtype, device=mean.device))
    return _normal_logp(u, mean, log_std) - torch.sum(_log_one_minus_tanh_sq(u), dim=-1)


def pre_tanh_log_prob(mean, log_std, action) -> torch.Tensor:
    """``log N(u; mean, std^2)`` of ``u = atanh(a)`` (no tanh Jacobian).

    Args:
      mean: the Gaussian's mean, shape ``(..., d)``.
      log_std: its log standard deviation, same shape.
      action: the stored action in (-1, 1)^d.

    Returns:
      The log-density of ``u``, shape ``(...)``.
    """
    u = _stored_u(torch.as_tensor(action, dtype=mean.dtype, device=mean.device))
    return _normal_logp(u, mean, log_std)


def tanh_log_det(action) -> torch.Tensor:
    """``sum_i log(1 - a_i^2)``: ``log |da/du|`` of ``a = tanh(u)`` at a stored action.

    Args:
      action: the stored action in (-1, 1)^d, shape ``(..., d)``.

    Returns:
      The log-determinant, shape ``(...)``.
    """
    u = _stored_u(torch.as_tensor(action))
    return torch.sum(_log_one_minus_tanh_sq(u), dim=-1)


def gaussian_log_density(action, mean, sigma: float) -> torch.Tensor:
    """``log N(a; mean, sigma^2 I)``, summed over the action axis.

    Args:
      action: the actions, shape ``(..., d)``.
      mean: the means, same shape.
      sigma: the standard deviation, > 0.

    Returns:
      The log-density, shape ``(...)``.
    """
    sigma = check_real("sigma", sigma, low=0.0, low_open=True)
    action = torch.as_tensor(action, dtype=mean.dtype, device=mean.device)
    return _normal_logp(action, mean, torch.full_like(mean, math.log(sigma)))


def uniform_log_density(act_dim: int) -> float:
    """``log`` of the uniform density on ``[-1, 1]^d`` (a random warm-up's behaviour).

    Args:
      act_dim: d.

    Returns:
      ``-d log 2``.
    """
    return -act_dim * math.log(2.0)


def sac_biris_log_densities(mean, log_std, action, behavior_logp, space: str):
    """``(log pi(a|s), log pi_hat(a|s))`` of stored actions in the space SAC+BIRIS clips in.

    On the box (``"action"``, the paper's formula) or both moved to ``u = atanh(a)``
    (``"pre-tanh"``: the stored log-density gets ``log(1 - a^2)`` added, which removes the
    tanh Jacobian from both before the clip).

    Args:
      mean: the current actor's Gaussian mean, shape ``(..., d)``.
      log_std: its log standard deviation, same shape.
      action: the stored actions in (-1, 1)^d.
      behavior_logp: the stored ``log pi_hat(a|s)`` on the box, shape ``(...)``.
      space: ``"action"`` or ``"pre-tanh"``.

    Returns:
      ``(log pi, log pi_hat)``, two tensors of shape ``(...)``.
    """
    behavior_logp = torch.as_tensor(behavior_logp, dtype=mean.dtype, device=mean.device)
    if space == "action":
        return tanh_gaussian_log_prob(mean, log_std, action), behavior_logp
    if space == "pre-tanh":
        action = torch.as_tensor(action, dtype=mean.dtype, device=mean.device)
        return pre_tanh_log_prob(mean, log_std, action), behavior_logp + tanh_log_det(action)
    raise InputError(f"space must be one of 'action', 'pre-tanh', got {space!r}")


__all__ = [
    "gaussian_log_density",
    "gaussian_log_ratio",
    "pre_tanh_log_prob",
    "sac_biris_log_densities",
    "sac_log_ratio",
    "state_biris_penalty",
    "tanh_gaussian_log_prob",
    "tanh_log_det",
    "uniform_log_density",
]
