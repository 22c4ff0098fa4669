"""A KL penalty (the trust region of TRPO, PPO's penalty form): minimise
``-J_hat_B(pi) + beta * KL(pi_hat || pi)``, the KL averaged over the states the buffer
visits.

Per distinct image u, ``KL_u = sum_a pi_hat(a|u) (log pi_hat(a|u) - log pi(a|u))``; the
average weights each image by its visits in the trajectories the method trains on,
``n_u = sum_i sum_a N_i[u, a]``. (The policy sees images, so the image is its state.)
"""

from __future__ import annotations

from biris.gridworld.methods.registry import Family, TrainInputs, estimate, register_family


def buffer_kl(x: TrainInputs):
    """``sum_u n_u KL(pi_hat(.|u) || pi(.|u)) / sum_u n_u`` over the trajectories of ``x.mask``.

    Args:
        x: the method's inputs.

    Returns:
        The visit-weighted mean KL, a scalar (>= 0).
    """
    import jax.numpy as jnp

    visits = jnp.einsum("mua,m->u", x.counts_u, x.mask.astype(x.counts_u.dtype))
    kl_u = jnp.sum(jnp.exp(x.logp_ref_u) * (x.logp_ref_u - x.logp_u), axis=-1)
    return jnp.sum(visits * kl_u) / jnp.maximum(jnp.sum(visits), 1.0)


def kl_loss(x: TrainInputs, estimator: str, beta):
    """``-J_hat_B(pi) + beta * KL(pi_hat || pi)`` (see ``buffer_kl``).

    Args:
        x: the method's inputs.
        estimator: ``"is"`` or ``"wis"``.
        beta: the penalty's weight (>= 0).

    Returns:
        The scalar loss.
    """
    return -estimate(estimator, x.log_w, x.returns, x.mask) + beta * buffer_kl(x)


FAMILY = register_family(
    Family(
        name="kl",
        loss=kl_loss,
        label="{E}+KL b={coef:g}",
        coef="beta",
        description="PG on the buffer with beta * KL(pi_hat || pi) over the visited states",
    )
)
"""The registered family (see ``biris.gridworld.methods.registry.Family``)."""
