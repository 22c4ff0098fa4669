"""Truncated importance weights: the estimator with ``min(w_i, c)`` in place of ``w_i``
in the objective, ``(1/m) sum_i min(w_i, c) R_i`` (IS) or
``sum_i min(w_i, c) R_i / sum_i min(w_i, c)`` (WIS)."""

from __future__ import annotations

from biris.gridworld.methods.registry import Family, TrainInputs, estimate, register_family


def truncated_loss(x: TrainInputs, estimator: str, c):
    """``-J_hat`` with the weights truncated at ``c``.

    Args:
        x: the method's inputs.
        estimator: ``"is"`` or ``"wis"``.
        c: the truncation level (> 0).

    Returns:
        The scalar loss.
    """
    import jax.numpy as jnp

    return -estimate(estimator, jnp.minimum(x.log_w, jnp.log(c)), x.returns, x.mask)


FAMILY = register_family(
    Family(
        name="truncated",
        loss=truncated_loss,
        label="{E}+trunc c={coef:g}",
        coef="c",
        low_open=True,
        description="PG on the buffer with the weights truncated at c",
    )
)
"""The registered family (see ``biris.gridworld.methods.registry.Family``)."""
