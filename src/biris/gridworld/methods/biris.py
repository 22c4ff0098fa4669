"""PG with the BIRIS penalty (Sec. 4.2): minimise ``-J_hat_B(pi) + alpha * L(pi, B)``.

``L(pi, B) = (1/m) sum_i |1 - w_i|`` (the paper's eq. for ``L_BIRIS``), with the
subgradient 0 at ``w_i = 1``. ``alpha = 0`` is plain PG on the buffer: the paper's
PG+IS and PG+WIS, and the trade-off's fewer or smaller gradient steps.
"""

from __future__ import annotations

from biris.gridworld.methods.registry import Family, TrainInputs, estimate, register_family


def biris_loss(x: TrainInputs, estimator: str, alpha):
    """``-J_hat_B(pi) + alpha * L(pi, B)`` on the trajectories of ``x.mask``.

    Args:
        x: the method's inputs.
        estimator: ``"is"`` or ``"wis"``.
        alpha: the BIRIS weight (>= 0).

    Returns:
        The scalar loss.
    """
    from biris.regularizers import biris_penalty_from_weights

    j_hat = estimate(estimator, x.log_w, x.returns, x.mask)
    penalty = biris_penalty_from_weights(x.log_w, mask=x.mask)
    return -j_hat + alpha * penalty


FAMILY = register_family(
    Family(
        name="biris",
        loss=biris_loss,
        label="{E}+BIRIS a={coef:g}",
        coef="alpha",
        description="PG on the buffer with the BIRIS penalty alpha * mean_i |1 - w_i|",
    )
)
"""The registered family (see ``biris.gridworld.methods.registry.Family``)."""
