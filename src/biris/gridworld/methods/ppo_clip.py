"""PPO's clipped ratio (Schulman et al. 2017), with the trajectory's return in place of
the advantage: maximise ``(1/m) sum_i min(w_i R_i, clip(w_i, 1 - eps, 1 + eps) R_i)``.

The minimum keeps, per trajectory, the effective weight ``v_i = min(w_i, 1 + eps)`` where
``R_i >= 0`` and ``v_i = max(w_i, 1 - eps)`` where ``R_i < 0``: the objective is then the
estimator applied to ``v_i``, and the WIS form normalises the clipped weights,
``sum_i v_i R_i / sum_i v_i``. Computed on log-weights, so that a weight of hundreds of
nats never overflows.
"""

from __future__ import annotations

from biris.gridworld.methods.registry import Family, TrainInputs, estimate, register_family


def clipped_log_weights(log_w, returns, eps):
    """``log v_i``: PPO's effective log-weight of each trajectory.

    Args:
        log_w: ``(m,)`` trajectory log-weights.
        returns: ``(m,)`` returns.
        eps: the clip's half-width, in (0, 1).

    Returns:
        ``(m,)``: ``min(log w_i, log(1 + eps))`` where ``R_i >= 0``, else
        ``max(log w_i, log(1 - eps))``.
    """
    import jax.numpy as jnp

    up = jnp.minimum(log_w, jnp.log1p(eps))
    down = jnp.maximum(log_w, jnp.log1p(-eps))
    return jnp.where(returns >= 0, up, down)


def ppo_clip_loss(x: TrainInputs, estimator: str, eps):
    """``-(1/m) sum_i min(w_i R_i, clip(w_i, 1 - eps, 1 + eps) R_i)`` (IS), or its WIS form.

    Args:
        x: the method's inputs.
        estimator: ``"is"`` or ``"wis"`` (normalised by the clipped weights).
        eps: the clip's half-width.

    Returns:
        The scalar loss.
    """
    return -estimate(estimator, clipped_log_weights(x.log_w, x.returns, eps), x.returns, x.mask)


FAMILY = register_family(
    Family(
        name="ppo-clip",
        loss=ppo_clip_loss,
        label="{E}+PPO-clip eps={coef:g}",
        coef="eps",
        low=0.0,
        high=1.0,
        low_open=True,
        high_open=True,
        description="PPO's clipped ratio, the trajectory's return as the advantage",
    )
)
"""The registered family (see ``biris.gridworld.methods.registry.Family``)."""
