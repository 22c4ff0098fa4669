"""Sample splitting and cross-fitting: plain PG, judged on data it was not trained on.

- ``split``: train on the first half of the buffer, judge on the second (J_hat then comes
  from trajectories the policy never saw, so it is unbiased for that policy).
- ``cross-fit``: two policies, each trained on one half and judged on the other; the
  reported J_hat is the mean of the two judged estimates and the truth the mean of the
  two policies' exact J.

Both train on ``floor(m / 2)`` (or ``ceil``) trajectories, so they give up data for
honesty: their cost is in true improvement.
"""

from __future__ import annotations

from biris.gridworld.methods.registry import Family, TrainInputs, estimate, register_family


def plain_loss(x: TrainInputs, estimator: str, coef):
    """``-J_hat`` on the training half.

    Args:
        x: the method's inputs (``x.mask`` is the training half).
        estimator: ``"is"`` or ``"wis"``.
        coef: unused (these families take no coefficient; it is 0).

    Returns:
        The scalar loss.
    """
    return -estimate(estimator, x.log_w, x.returns, x.mask)


SPLIT = register_family(
    Family(
        name="split",
        loss=plain_loss,
        label="{E} split",
        split="half",
        description="train on half of the buffer, judge on the other half",
    )
)
"""The registered family (see ``biris.gridworld.methods.registry.Family``)."""
CROSS_FIT = register_family(
    Family(
        name="cross-fit",
        loss=plain_loss,
        label="{E} cross-fit",
        split="cross",
        description="two policies, each trained on one half and judged on the other",
    )
)
"""The registered family (see ``biris.gridworld.methods.registry.Family``)."""
