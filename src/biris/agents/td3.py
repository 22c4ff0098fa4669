"""TD3 (Fujimoto et al., 2018) with optional BIRIS on the actor (Sec. 4.3, Appendix F).

Critic (each twin, importance-weighted for PER), every update:
    L_Q = mean_B w (Q_k(s, a) - y)^2,  y = r + gamma (1 - d) min_k Q'_k(s', a'),
    a' = clip(mu'(s') + clip(eps, -c, c), -1, 1),  eps ~ N(0, policy_noise^2)
Actor, every ``actor_delay`` updates (followed by the Polyak update of all targets):
    L_mu = -mean_B Q_1(s, mu(s)) + alpha_BIRIS * L_BR,  L_BR = mean_B |pi(a|s)/pi_hat(a|s) - 1|
The behaviour policy is ``N(mu_hat(s), sigma^2 I)``; the stored ``log pi_hat(a|s)`` is that
density with ``sigma = biris_sigma``, and ``log pi(a|s) = log N(a; mu(s), sigma^2 I)``, so
the log-ratio is ``gaussian_log_ratio(a, mu(s), mu_hat(s), sigma)`` (sigma = 1: the paper's
formula). Warm-up transitions carry the uniform density instead.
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
    DeterministicActor,
    gaussian_log_density,
    init_ensemble,
    polyak,
)
from biris.regularizers import biris_loss, state_biris_penalty


@struct.dataclass
class TD3State:
    """TD3's training state, one pytree: actor, twin critics, their targets and the two
    optimiser states.
    """

    actor: dict
    target_actor: dict
    critic: dict  # twin critics, stacked on axis 0
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState


def make_td3_losses(
    actor_apply,
    critic_apply,
    *,
    gamma: float = 0.99,
    policy_noise: float = 0.2,
    noise_clip: float = 0.5,
    biris: BirisSettings = NO_BIRIS,
):
    """The two pure TD3 losses ``(critic_loss, actor_loss)``, each returning ``(loss, aux)``.

    The target action gets ``policy_noise`` clipped at ``noise_clip``; the actor loss adds
    ``biris.alpha * L_BR`` (eq. (20) of the paper) with the Gaussian ratio of width
    ``biris.sigma``.

    Args:
      actor_apply: ``actor_apply(params, obs) -> action``.
      critic_apply: ``critic_apply(params, obs, action) -> (B,)``.
      gamma: the discount.
      policy_noise: the std of the target policy smoothing noise.
      noise_clip: the smoothing noise is clipped to +-noise_clip.
      biris: the BIRIS settings (``NO_BIRIS``: off).

    Returns:
      ``(critic_loss, actor_loss)``.
    """
    biris_alpha = biris.alpha
    ensemble = jax.vmap(critic_apply, (0, None, None))

    def critic_loss(critic, target_critic, target_actor, batch: Batch, key):
        noise = policy_noise * jax.random.normal(key, batch.action.shape)
        noise = jnp.clip(noise, -noise_clip, noise_clip)
        next_action = jnp.clip(actor_apply(target_actor, batch.next_obs) + noise, -1.0, 1.0)
        q = ensemble(critic, batch.obs, batch.action)
        q_next = jnp.min(
            ensemble(jax.lax.stop_gradient(target_critic), batch.next_obs, next_action), axis=0
        )
        y = jax.lax.stop_gradient(batch.reward + gamma * (1.0 - batch.terminated) * q_next)
        td = q - y
        loss = jnp.sum(jnp.mean(batch.weight * td**2, axis=1))
        return loss, {"critic_loss": loss, "q": jnp.mean(q), "td_error": jnp.mean(td, axis=0)}

    def actor_loss(actor, critic, batch: Batch):
        mu = actor_apply(actor, batch.obs)
        q1 = critic_apply(jax.tree.map(lambda x: x[0], critic), batch.obs, mu)
        loss = -jnp.mean(q1)
        aux = {}
        if biris_alpha > 0:
            log_pi = gaussian_log_density(batch.action, mu, biris.sigma)
            penalty = state_biris_penalty(log_pi - batch.behavior_logp)
            aux["biris_penalty"] = penalty
            loss = biris_loss(loss, penalty, biris_alpha)
        aux["actor_loss"] = loss
        return loss, aux

    return critic_loss, actor_loss


def make_td3(cfg: ExperimentConfig, obs_dim: int, act_dim: int) -> Agent:
    """TD3 as pure functions of one ``TD3State`` (see ``biris.agents.common.Agent``).

    Args:
      cfg: the run's config.
      obs_dim: the observation dimension.
      act_dim: the action dimension.

    Returns:
      The ``Agent``.
    """
    actor_net = DeterministicActor(cfg.hidden, act_dim)
    critic_net = Critic(cfg.hidden)
    critic_loss, actor_loss = make_td3_losses(
        actor_net.apply,
        critic_net.apply,
        gamma=cfg.gamma,
        policy_noise=cfg.policy_noise,
        noise_clip=cfg.noise_clip,
        biris=cfg.biris,
    )
    actor_tx = optax.adam(cfg.actor_lr)
    critic_tx = optax.adam(cfg.critic_lr)
    update_critic = gradient_update_fn(critic_loss, critic_tx, has_aux=True)
    update_actor = gradient_update_fn(actor_loss, actor_tx, has_aux=True)

    def init(key) -> TD3State:
        k_actor, k_critic = jax.random.split(key)
        obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
        actor = actor_net.init(k_actor, obs)
        critic = init_ensemble(critic_net, k_critic, 2, obs, act)
        return TD3State(
            actor=actor,
            target_actor=actor,
            critic=critic,
            target_critic=critic,
            actor_opt=actor_tx.init(actor),
            critic_opt=critic_tx.init(critic),
        )

    def update(state: TD3State, batch: Batch, key, actor_step: bool = True):
        (_, metrics), critic, critic_opt = update_critic(
            state.critic,
            state.target_critic,
            state.target_actor,
            batch,
            key,
            optimizer_state=state.critic_opt,
        )
        state = state.replace(critic=critic, critic_opt=critic_opt)
        if not actor_step:
            return state, metrics
        (_, m_actor), actor, actor_opt = update_actor(
            state.actor, critic, batch, optimizer_state=state.actor_opt
        )
        state = state.replace(
            actor=actor,
            actor_opt=actor_opt,
            target_actor=polyak(state.target_actor, actor, cfg.tau),
            target_critic=polyak(state.target_critic, critic, cfg.tau),
        )
        return state, {**metrics, **m_actor}

    def explore(state: TD3State, obs, key):
        mu = actor_net.apply(state.actor, obs)
        noise = cfg.exploration_noise * jax.random.normal(key, mu.shape)
        action = jnp.clip(mu + noise, -1.0, 1.0)
        return action, gaussian_log_density(action, mu, cfg.biris_sigma)

    def greedy(state: TD3State, obs):
        return actor_net.apply(state.actor, obs)

    def q_value(state: TD3State, obs, action):
        return jnp.mean(jax.vmap(critic_net.apply, (0, None, None))(state.critic, obs, action), 0)

    return Agent(init, update, explore, greedy, q_value, lambda i: i % cfg.actor_delay == 0)
