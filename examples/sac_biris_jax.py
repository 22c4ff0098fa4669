"""SAC + BIRIS in one file, CleanRL style (JAX, flax, optax), on any Gymnasium Box task.

BIRIS (Sec. 4.3 of "On the Reuse Bias in Off-Policy RL") adds to SAC's actor loss
``alpha * L_BR``, ``L_BR = mean_B |pi(a|s) / pi_hat(a|s) - 1|`` over the *stored* actions of
the batch, with ``log pi_hat(a|s)`` the behaviour log-density saved when each action was
taken. ``biris.buffers.ReplayBuffer`` stores it; ``biris.regularizers`` gives the ratio
(``sac_log_ratio``: log pi_hat clipped to [beta, 0]) and the penalty. At the end the
actor-critic reuse error (mean Q(s, pi(s)) over buffer states minus the discounted return of
test episodes) is measured with ``biris.diagnostics``.

    python examples/sac_biris_jax.py --env-id Pendulum-v1 --total-timesteps 20000
    python examples/sac_biris_jax.py --biris-alpha 0 --seed 1   # plain SAC, another seed
    tensorboard --logdir runs                                    # the curves of every run

As CleanRL's files do, each run writes TensorBoard scalars to ``runs/<env>__<exp>__<seed>__<time>``
(``charts/*``, ``losses/*`` and, at the end, the reuse error under ``reuse/*``: the names
of ``biris.integrations.sb3.ReuseErrorCallback`` and ``biris train --tensorboard``). The
seed fixes everything: the networks, the warm-up actions, the buffer's draws, the training
env's resets and the test episodes, so a seed prints the same figures on every run (all
but steps/s).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from functools import partial

import flax.linen as nn
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax
import tyro
from tensorboardX import SummaryWriter

from biris.buffers import ReplayBuffer
from biris.diagnostics import SCALARS, actor_critic_reuse_error
from biris.regularizers import biris_loss, sac_log_ratio, state_biris_penalty


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment (in the run folder's name)"""
    seed: int = 0
    """seed of the networks, the warm-up actions, the buffer, the env resets and the tests"""
    env_id: str = "Pendulum-v1"
    """Gymnasium task with Box observations and actions"""
    total_timesteps: int = 20_000
    """environment steps"""
    learning_starts: int = 2_000
    """uniform random steps before learning"""
    buffer_size: int = 1_000_000
    batch_size: int = 256
    hidden: int = 256
    """width of the two hidden layers"""
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 1e-3
    ent_coef: float = 0.2
    """fixed entropy coefficient"""
    biris_alpha: float = 0.05
    """weight of L_BR in the actor loss (0: plain SAC)"""
    biris_beta: float = -1.0
    """log pi_hat is clipped to [beta, 0]"""
    log_every: int = 5_000
    """print the losses every this many steps"""
    eval_episodes: int = 5
    """test episodes of the final reuse error"""


class Actor(nn.Module):
    act_dim: int
    hidden: int

    @nn.compact
    def __call__(self, obs):
        x = nn.relu(nn.Dense(self.hidden)(obs))
        x = nn.relu(nn.Dense(self.hidden)(x))
        log_std = jnp.clip(nn.Dense(self.act_dim)(x), -20.0, 2.0)
        return nn.Dense(self.act_dim)(x), log_std


class Critic(nn.Module):
    hidden: int

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], -1)
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.relu(nn.Dense(self.hidden)(x))
        return nn.Dense(1)(x)[..., 0]


def log_prob_of(u, mean, log_std):
    """log pi(a|s) of a = tanh(u) under tanh(N(mean, std^2)), in action space."""
    normal = -0.5 * ((u - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    log_det = 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))  # log(1 - tanh(u)^2)
    return jnp.sum(normal - log_det, -1)


def sample(actor, params, obs, key):
    mean, log_std = actor.apply(params, obs)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return jnp.tanh(u), log_prob_of(u, mean, log_std)


def main(args: Args) -> None:
    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    writer = SummaryWriter(f"runs/{run_name}")
    writer.add_text(
        "hyperparameters",
        "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in asdict(args).items()),
    )
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(args.env_id))
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high

    def to_env(a):  # [-1, 1] -> the task's box
        return low + (np.asarray(a, np.float64) + 1.0) * 0.5 * (high - low)

    actor, critic = Actor(act_dim, args.hidden), Critic(args.hidden)
    twin = jax.vmap(critic.apply, (0, None, None))  # two critics, parameters stacked
    key = jax.random.key(args.seed)
    key, k_actor, k_critic = jax.random.split(key, 3)
    dummy_obs, dummy_act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor_params = actor.init(k_actor, dummy_obs)
    critic_params = jax.vmap(lambda k: critic.init(k, dummy_obs, dummy_act))(
        jax.random.split(k_critic, 2)
    )
    target_params = critic_params
    tx = optax.adam(args.lr)
    actor_opt, critic_opt = tx.init(actor_params), tx.init(critic_params)
    buffer = ReplayBuffer(args.buffer_size, obs_dim, act_dim, np.random.default_rng(args.seed))

    @jax.jit
    def update(actor_params, critic_params, target_params, actor_opt, critic_opt, batch, key):
        k_next, k_pi = jax.random.split(key)

        def critic_loss(cp):
            next_a, next_logp = sample(actor, actor_params, batch.next_obs, k_next)
            q_next = jnp.min(twin(target_params, batch.next_obs, next_a), 0)
            soft = q_next - args.ent_coef * next_logp
            y = batch.reward + args.gamma * (1.0 - batch.terminated) * soft
            return jnp.sum(jnp.mean((twin(cp, batch.obs, batch.action) - y) ** 2, 1))

        c_loss, grads = jax.value_and_grad(critic_loss)(critic_params)
        updates, critic_opt = tx.update(grads, critic_opt)
        critic_params = optax.apply_updates(critic_params, updates)

        def actor_loss(ap):
            a, logp = sample(actor, ap, batch.obs, k_pi)
            sac = jnp.mean(args.ent_coef * logp - jnp.min(twin(critic_params, batch.obs, a), 0))
            # BIRIS: log pi of the *stored* actions against their stored behaviour density
            mean, log_std = actor.apply(ap, batch.obs)
            u = jnp.arctanh(jnp.clip(batch.action, -1 + 1e-6, 1 - 1e-6))
            log_ratio = sac_log_ratio(
                log_prob_of(u, mean, log_std), batch.behavior_logp, beta=args.biris_beta
            )
            penalty = state_biris_penalty(log_ratio)
            return biris_loss(sac, penalty, args.biris_alpha), (sac, penalty)

        (a_loss, (sac, penalty)), grads = jax.value_and_grad(actor_loss, has_aux=True)(actor_params)
        updates, actor_opt = tx.update(grads, actor_opt)
        actor_params = optax.apply_updates(actor_params, updates)
        target_params = optax.incremental_update(critic_params, target_params, args.tau)
        metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "biris_penalty": penalty}
        return actor_params, critic_params, target_params, actor_opt, critic_opt, metrics

    act = jax.jit(partial(sample, actor))
    greedy = jax.jit(lambda p, o: jnp.tanh(actor.apply(p, o)[0]))
    obs, _ = env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    start, metrics = time.perf_counter(), {}
    for step in range(1, args.total_timesteps + 1):
        if step <= args.learning_starts:  # uniform on [-1, 1]^d: density 2^-d
            action, logp = rng.uniform(-1, 1, act_dim), -act_dim * math.log(2.0)
        else:
            key, k = jax.random.split(key)
            action, logp = act(actor_params, jnp.asarray(obs[None], jnp.float32), k)
            action, logp = np.asarray(action[0]), float(logp[0])
        next_obs, reward, terminated, truncated, info = env.step(to_env(action))
        buffer.add(obs, action, reward, next_obs, float(terminated), logp)
        obs = next_obs
        if terminated or truncated:
            print(f"step {step}: episodic return {float(info['episode']['r']):.1f}")
            writer.add_scalar("charts/episodic_return", float(info["episode"]["r"]), step)
            writer.add_scalar("charts/episodic_length", int(info["episode"]["l"]), step)
            obs, _ = env.reset()  # the env's own generator, seeded by the first reset
        if step > args.learning_starts:
            batch, _, _ = buffer.sample(args.batch_size)
            key, k = jax.random.split(key)
            actor_params, critic_params, target_params, actor_opt, critic_opt, metrics = update(
                actor_params, critic_params, target_params, actor_opt, critic_opt, batch, k
            )
        if step % args.log_every == 0 or step == args.total_timesteps:
            sps = step / (time.perf_counter() - start)
            line = " ".join(f"{k} {float(v):.4g}" for k, v in metrics.items())
            print(f"step {step}: {sps:.0f} steps/s {line}")
            for k, v in metrics.items():
                writer.add_scalar(f"losses/{k}", float(v), step)
            writer.add_scalar("charts/SPS", int(sps), step)

    # the actor-critic reuse error of the final agent (Sec. 4.3)
    est = actor_critic_reuse_error(
        lambda o: np.asarray(greedy(actor_params, jnp.asarray(o))),
        lambda o, a: jnp.mean(twin(critic_params, jnp.asarray(o), jnp.asarray(a)), 0),
        buffer.obs[: len(buffer)],
        lambda: gym.make(args.env_id),
        episodes=args.eval_episodes,
        gamma=args.gamma,
        seed=args.seed + 1,
        to_env=to_env,
        max_states=1000,
    )
    for name, field in SCALARS.items():
        writer.add_scalar(name, getattr(est, field), args.total_timesteps)
    writer.close()
    print(
        f"reuse error {est.reuse_error:.2f} [{est.ci_low:.2f}, {est.ci_high:.2f}] = "
        f"mean Q(s, pi(s)) {est.q_buffer:.2f} - discounted return {est.mc_return:.2f} "
        f"(test return {est.return_mean:.1f} over {est.n_episodes} episodes)"
    )


if __name__ == "__main__":
    main(tyro.cli(Args))
