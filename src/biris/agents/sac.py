"""Soft Actor-Critic (Haarnoja et al., 2018) with optional BIRIS on the actor (Sec. 4.3).

Critic (each of the twins, importance-weighted for PER):
    L_Q = mean_B w (Q_k(s, a) - y)^2,
    y = r + gamma (1 - d) (min_k Q'_k(s', a') - alpha log pi(a'|s'))
with ``a' ~ pi(.|s')``. The online twins and the target twins are each one vmapped ensemble
call: stacking all four into one call would make XLA differentiate the target half too.
Actor:
    L_pi = mean_B (alpha log pi(a~|s) - min_k Q_k(s, a~)) + alpha_BIRIS * L_BR,
    L_BR = mean_B |pi(a|s) / pi_hat(a|s) - 1|
where ``a`` is the *stored* action, ``log pi_hat(a|s)`` its stored behaviour log-density and
the ratio is ``sac_log_ratio`` (``log pi_hat`` clipped to [beta, 0], Appendix F). With
``biris_space="pre-tanh"`` both log-densities are those of ``u = atanh(a)`` (each plus the
same ``log |da/du|``): the unclipped ratio is unchanged, but the clip's ceiling 0 no longer
cuts the tanh Jacobian from ``pi_hat`` while ``pi`` keeps it.
Entropy coefficient (with ``auto_entropy``): L_alpha = -mean log_alpha (log pi(a~|s) - d).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from biris.agents.common import Agent, Batch, gradient_update_fn
from biris.agents.config import NO_BIRIS, BirisSettings, ExperimentConfig
from biris.agents.networks import (
    Critic,
    GaussianActor,
    init_ensemble,
    polyak,
    pre_tanh_log_prob,
    tanh_gaussian_log_prob,
    tanh_gaussian_sample,
    tanh_log_det,
)
from biris.regularizers import biris_loss, sac_log_ratio, state_biris_penalty


@struct.dataclass
class SACState:
    """SAC's training state, one pytree: actor, twin critics and their targets, log of the
    entropy coefficient, and the three optimiser states.
    """

    actor: dict
    critic: dict  # twin critics, stacked on axis 0
    target_critic: dict
    log_alpha: jax.Array
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState


def sac_biris_log_densities(mean, log_std, action, behavior_logp, space: str):
    """``(log pi(a|s), log pi_hat(a|s))`` of stored actions in the space SAC+BIRIS clips in.

    On the box (``"action"``, the paper's formula), or both moved to ``u = atanh(a)`` by the
    same Jacobian (``"pre-tanh"``).

    Args:
      mean: the actor's Gaussian mean at the stored states, shape ``(B, d)``.
      log_std: its log standard deviation, same shape.
      action: the stored actions.
      behavior_logp: the stored ``log pi_hat(a|s)`` on the box, shape ``(B,)``.
      space: ``"action"`` or ``"pre-tanh"``.

    Returns:
      ``(log pi, log pi_hat)``, each of shape ``(B,)``.
    """
    if space == "action":
        return tanh_gaussian_log_prob(mean, log_std, action), behavior_logp
    return pre_tanh_log_prob(mean, log_std, action), behavior_logp + tanh_log_det(action)


def make_sac_losses(
    actor_apply,
    critic_apply,
    act_dim: int,
    *,
    gamma: float = 0.99,
    biris: BirisSettings = NO_BIRIS,
):
    """The three pure SAC losses ``(critic_loss, actor_loss, alpha_loss)``.

    Each loss returns ``(loss, aux)``. The actor loss adds ``biris.alpha * L_BR`` (eq. (20)
    of the paper) when ``biris.alpha > 0``, with the ratio of ``sac_log_ratio``.

    Args:
      actor_apply: ``actor_apply(params, obs) -> (mean, log_std)``.
      critic_apply: ``critic_apply(params, obs, action) -> (B,)`` for one critic
        (ensembles are vmapped here).
      act_dim: the action dimension (the target entropy is ``-act_dim``).
      gamma: the discount.
      biris: the BIRIS settings (``NO_BIRIS``: off).

    Returns:
      ``(critic_loss, actor_loss, alpha_loss)``.
    """
    biris_alpha = biris.alpha
    target_entropy = -float(act_dim)
    ensemble = jax.vmap(critic_apply, (0, None, None))

    def critic_loss(critic, target_critic, actor, log_alpha, batch: Batch, key):
        mean, log_std = actor_apply(actor, batch.next_obs)
        next_action, next_logp = tanh_gaussian_sample(mean, log_std, key)
        q = ensemble(critic, batch.obs, batch.action)
        q_next = jnp.min(
            ensemble(jax.lax.stop_gradient(target_critic), batch.next_obs, next_action), axis=0
        )
        soft_v = q_next - jnp.exp(log_alpha) * next_logp
        y = jax.lax.stop_gradient(batch.reward + gamma * (1.0 - batch.terminated) * soft_v)
        td = q - y
        loss = jnp.sum(jnp.mean(batch.weight * td**2, axis=1))
        return loss, {"critic_loss": loss, "q": jnp.mean(q), "td_error": jnp.mean(td, axis=0)}

    def actor_loss(actor, critic, log_alpha, batch: Batch, key):
        mean, log_std = actor_apply(actor, batch.obs)
        action, logp = tanh_gaussian_sample(mean, log_std, key)
        q = jnp.min(jax.vmap(critic_apply, (0, None, None))(critic, batch.obs, action), axis=0)
        loss = jnp.mean(jnp.exp(log_alpha) * logp - q)
        aux = {"entropy": -jnp.mean(logp), "logp": logp}
        if biris_alpha > 0:
            log_pi, log_pi_hat = sac_biris_log_densities(
                mean, log_std, batch.action, batch.behavior_logp, biris.space
            )
            log_ratio = sac_log_ratio(log_pi, log_pi_hat, beta=biris.beta, clip=biris.clip)
            penalty = state_biris_penalty(log_ratio)
            aux["biris_penalty"] = penalty
            loss = biris_loss(loss, penalty, biris_alpha)
        aux["actor_loss"] = loss
        return loss, aux

    def alpha_loss(log_alpha, logp):
        return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + target_entropy))

    return critic_loss, actor_loss, alpha_loss


def make_sac(cfg: ExperimentConfig, obs_dim: int, act_dim: int) -> Agent:
    """SAC as pure functions of one ``SACState`` (see ``biris.agents.common.Agent``).

    Args:
      cfg: the run's config.
      obs_dim: the observation dimension.
      act_dim: the action dimension.

    Returns:
      The ``Agent``.
    """
    actor_net = GaussianActor(cfg.hidden, act_dim)
    critic_net = Critic(cfg.hidden)
    critic_loss, actor_loss, alpha_loss = make_sac_losses(
        actor_net.apply, critic_net.apply, act_dim, gamma=cfg.gamma, biris=cfg.biris
    )
    actor_tx = optax.adam(cfg.actor_lr)
    critic_tx = optax.adam(cfg.critic_lr)
    alpha_tx = optax.adam(cfg.alpha_lr)
    update_critic = gradient_update_fn(critic_loss, critic_tx, has_aux=True)
    update_actor = gradient_update_fn(actor_loss, actor_tx, has_aux=True)
    update_alpha = gradient_update_fn(alpha_loss, alpha_tx)

    def init(key) -> SACState:
        k_actor, k_critic = jax.random.split(key)
        obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
        actor = actor_net.init(k_actor, obs)
        critic = init_ensemble(critic_net, k_critic, 2, obs, act)
        log_alpha = jnp.log(jnp.asarray(cfg.entropy_coef, jnp.float32))
        return SACState(
            actor=actor,
            critic=critic,
            target_critic=critic,
            log_alpha=log_alpha,
            actor_opt=actor_tx.init(actor),
            critic_opt=critic_tx.init(critic),
            alpha_opt=alpha_tx.init(log_alpha),
        )

    def update(state: SACState, batch: Batch, key, actor_step: bool = True):
        k_critic, k_actor = jax.random.split(key)
        (_, m_critic), critic, critic_opt = update_critic(
            state.critic,
            state.target_critic,
            state.actor,
            state.log_alpha,
            batch,
            k_critic,
            optimizer_state=state.critic_opt,
        )
        (_, m_actor), actor, actor_opt = update_actor(
            state.actor, critic, state.log_alpha, batch, k_actor, optimizer_state=state.actor_opt
        )
        log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
        if cfg.auto_entropy:
            _, log_alpha, alpha_opt = update_alpha(
                log_alpha, m_actor["logp"], optimizer_state=alpha_opt
            )

        state = state.replace(
            actor=actor,
            critic=critic,
            target_critic=polyak(state.target_critic, critic, cfg.tau),
            log_alpha=log_alpha,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            alpha_opt=alpha_opt,
        )
        metrics = {k: v for k, v in {**m_critic, **m_actor}.items() if k != "logp"}
        metrics["entropy_coef"] = jnp.exp(log_alpha)
        return state, metrics

    def explore(state: SACState, obs, key):
        mean, log_std = actor_net.apply(state.actor, obs)
        return tanh_gaussian_sample(mean, log_std, key)

    def greedy(state: SACState, obs):
        return jnp.tanh(actor_net.apply(state.actor, obs)[0])

    def q_value(state: SACState, obs, action):
        return jnp.mean(jax.vmap(critic_net.apply, (0, None, None))(state.critic, obs, action), 0)

    return Agent(init, update, explore, greedy, q_value, lambda i: True)
