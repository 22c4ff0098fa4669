"""The reuse bias on a logged dataset: record, train with importance sampling, measure.

1. Record a Pendulum-v1 dataset with a Gaussian behaviour policy through
   ``biris.data.RecordBehaviorLogProb`` (each step's info gets log pi_hat(a|s)) and a
   ``minari.DataCollector``; read it back with ``biris.data.from_minari``.
2. For each of ``--runs`` disjoint parts of it: split the part into a training half and a
   held-out half, and train a linear-Gaussian policy on the training half by gradient
   ascent on its weighted-IS estimate (``biris.ope.weighted_is``), optionally with the BIRIS
   penalty ``alpha * L(pi, B)`` (``biris.regularizers.biris_penalty``).
3. Judge each trained policy three ways: WIS on the half that trained it, WIS on the
   held-out half, and its true discounted return from fresh env rollouts. The reuse bias
   (Definition 1) is the mean over runs of J_hat(training half) - J; the held-out half
   has no such bias (only its noise), which the CIs show.

    python examples/pendulum_offline_reuse.py              # needs the minari extra
    python examples/pendulum_offline_reuse.py --alpha 1.0  # with BIRIS
"""

from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import dataclass

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax
import tyro

from biris.data import RecordBehaviorLogProb, from_minari
from biris.ope import reuse_bias, weighted_is
from biris.regularizers import biris_penalty
from biris.rollouts import rollout


@dataclass
class Args:
    runs: int = 10
    """independent buffers (disjoint parts of the dataset), each split in two halves"""
    episodes_per_half: int = 10
    horizon: int = 20
    """steps per episode"""
    gamma: float = 0.99
    sigma: float = 0.5
    """std of the Gaussian policies (behaviour and trained)"""
    steps: int = 100
    """gradient steps of the training on each training half"""
    lr: float = 0.05
    alpha: float = 0.0
    """BIRIS weight of L(pi, B) in the training loss (0: plain IS)"""
    true_episodes: int = 300
    """env rollouts per trained policy for its true return"""
    seed: int = 0


BEHAVIOUR_W = np.array([-1.0, -0.5, -0.2])  # a = w . (cos th, sin th, th') + noise


def gaussian_logp(w, obs, action, sigma):
    """log N(a; w . obs, sigma^2) of a 1-D action (numpy or JAX)."""
    z = (action[..., 0] - obs @ w) / sigma
    return -0.5 * z**2 - math.log(sigma) - 0.5 * math.log(2 * math.pi)


def record(args: Args, path: str):
    """A Minari dataset of 2 * runs * episodes_per_half episodes of the behaviour policy."""
    import os

    import minari

    os.environ["MINARI_DATASETS_PATH"] = path
    rng = np.random.default_rng(args.seed)
    env = gym.make("Pendulum-v1", max_episode_steps=args.horizon)
    env = RecordBehaviorLogProb(
        env, lambda o, a: float(gaussian_logp(BEHAVIOUR_W, o, a[None], args.sigma)[0])
    )
    env = minari.DataCollector(env, record_infos=True, data_format="arrow")
    # the stored action is the Gaussian's draw (its density is pi_hat's); Pendulum clips the
    # torque to +-2 itself, so minari's note that a draw lies outside the box is dropped
    warnings.filterwarnings("ignore", message="Action is not in action space")
    # every reset gets its seed: without one, minari's DataCollector reseeds the env itself
    # and the dataset differs from run to run
    for reset_seed in rng.integers(0, 2**31 - 1, size=2 * args.runs * args.episodes_per_half):
        obs, _ = env.reset(seed=int(reset_seed))
        done = False
        while not done:
            a = np.array([obs @ BEHAVIOUR_W + args.sigma * rng.normal()], np.float32)
            obs, _, term, trunc, _ = env.step(a)
            done = term or trunc
    with warnings.catch_warnings():  # minari's notes on a dataset without author etc.
        warnings.simplefilter("ignore", UserWarning)
        return env.create_dataset("biris/pendulum-gaussian-v0", algorithm_name="gaussian")


def make_trainer(args: Args):
    tx = optax.adam(args.lr)

    def loss(w, obs, act, rew, logp_hat, lengths):
        target = gaussian_logp(w, obs, act, args.sigma)
        j_hat = weighted_is(target, logp_hat, rew, lengths=lengths, discount=args.gamma)
        if args.alpha > 0:
            return -j_hat + args.alpha * biris_penalty(target, logp_hat, lengths=lengths)
        return -j_hat

    @jax.jit
    def train(w, obs, act, rew, logp_hat, lengths):
        def step(carry, _):
            w, opt = carry
            g = jax.grad(loss)(w, obs, act, rew, logp_hat, lengths)
            updates, opt = tx.update(g, opt)
            return (optax.apply_updates(w, updates), opt), None

        (w, _), _ = jax.lax.scan(step, (w, tx.init(w)), None, length=args.steps)
        return w

    return train


def wis(w, part, args: Args) -> float:
    target = gaussian_logp(w, part.observations, part.actions, args.sigma)
    return float(
        weighted_is(
            target, part.behavior_logp, part.rewards, lengths=part.lengths, discount=args.gamma
        )
    )


def true_return(w, envs, args: Args, seed: int) -> float:
    """Mean discounted return of the Gaussian policy over one episode in each env."""
    rng = np.random.default_rng(seed)

    def policy(obs):
        return (obs @ w + args.sigma * rng.normal(size=len(obs)))[:, None]

    seeds = [seed * 100_003 + j for j in range(len(envs))]
    return float(np.mean(rollout(policy, envs, gamma=args.gamma, seeds=seeds).discounted_returns))


def main(args: Args) -> None:
    with tempfile.TemporaryDirectory() as path:
        data = from_minari(record(args, path))
    print(f"dataset: {len(data)} episodes of {data.rewards.shape[1]} steps, log pi_hat logged")
    train = make_trainer(args)
    envs = [
        gym.make("Pendulum-v1", max_episode_steps=args.horizon) for _ in range(args.true_episodes)
    ]
    m = args.episodes_per_half
    rows = []
    for k in range(args.runs):
        part = data.select(np.arange(2 * m * k, 2 * m * (k + 1)))
        buffer, held_out = part.split(0.5, seed=args.seed + k)
        w = train(
            jnp.asarray(BEHAVIOUR_W, jnp.float32),
            buffer.observations,
            buffer.actions,
            buffer.rewards,
            buffer.behavior_logp,
            buffer.lengths,
        )
        w = np.asarray(w, np.float64)
        rows.append((wis(w, buffer, args), wis(w, held_out, args), true_return(w, envs, args, k)))
        print(
            f"run {k}: J_hat(training half) {rows[-1][0]:8.2f}  J_hat(held-out half) "
            f"{rows[-1][1]:8.2f}  J (env rollouts) {rows[-1][2]:8.2f}"
        )
    j_train, j_held, j_true = map(np.array, zip(*rows))
    b_train = reuse_bias(j_train, j_true)
    b_held = reuse_bias(j_held, j_true)
    j_beh = true_return(BEHAVIOUR_W, envs, args, 10_000)
    print(f"behaviour policy: J = {j_beh:.2f}; trained policies: mean J = {j_true.mean():.2f}")
    print(
        f"reuse bias, training half - J: {b_train.value:.2f} [{b_train.ci_low:.2f}, "
        f"{b_train.ci_high:.2f}]"
    )
    print(
        f"held-out half - J:             {b_held.value:.2f} [{b_held.ci_low:.2f}, "
        f"{b_held.ci_high:.2f}]"
    )


if __name__ == "__main__":
    main(tyro.cli(Args))
