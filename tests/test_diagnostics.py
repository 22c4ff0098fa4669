"""biris.diagnostics: the actor-critic reuse error from plain callables, against closed forms
and against the trainer's own figure on the same run."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biris.diagnostics import (
    actor_critic_reuse_error,
    evenly_spaced,
    mean_q,
    reuse_error_parts,
)
from biris.rollouts import rollout


class Countdown(gym.Env):
    """Observation: the step t (and the reset seed); reward: the action's first entry;
    ``horizon`` steps, then truncation. A policy of constant action a earns
    ``a (1 - gamma^horizon) / (1 - gamma)`` discounted."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-10.0, 10.0, (1,), np.float32)

    def __init__(self, horizon=5):
        self.horizon, self.t, self.s = horizon, 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.s = 0, seed or 0
        return np.array([0.0, self.s], np.float32), {}

    def step(self, action):
        self.t += 1
        r = float(np.asarray(action).reshape(-1)[0])
        return np.array([self.t, self.s], np.float32), r, False, self.t >= self.horizon, {}


def constant(a):
    return lambda obs: np.full((len(obs), 1), a, np.float32)


def q_sum(obs, actions):
    return obs[:, 0] + actions[:, 0]


def test_closed_form_of_a_constant_policy():
    gamma, horizon, a = 0.9, 5, 0.5
    states = np.array([[0, 0], [1, 0], [2, 0]], np.float32)
    est = actor_critic_reuse_error(
        constant(a), q_sum, states, lambda: Countdown(horizon), episodes=3, gamma=gamma
    )
    g = a * (1 - gamma**horizon) / (1 - gamma)
    assert est.q_buffer == pytest.approx(1.0 + a)
    assert est.mc_return == pytest.approx(g)
    assert est.reuse_error == pytest.approx(1.0 + a - g)
    assert est.q_init == pytest.approx(a)  # initial states have t = 0
    assert est.reuse_error_init == pytest.approx(a - g)
    assert est.return_mean == pytest.approx(a * horizon)
    assert (est.n_states, est.n_episodes) == (3, 3)
    assert est.ci_low <= est.reuse_error <= est.ci_high


def test_ci_covers_the_spread_of_episode_returns():
    # reward = the reset seed: episodes differ, so the CI has width; Q is constant 0
    def policy(obs):
        return obs[:, 1:2]

    est = actor_critic_reuse_error(
        policy,
        lambda o, a: np.zeros(len(o)),
        np.zeros((4, 2), np.float32),
        lambda: Countdown(1),
        episodes=20,
        gamma=1.0,
        seed=0,
    )
    returns = np.arange(20.0)
    assert est.mc_return == pytest.approx(returns.mean())
    assert est.ci_low < -returns.mean() < est.ci_high
    # a normal-approximation check of the width: +-1.96 sd/sqrt(n) within a factor 1.5
    half = 1.96 * returns.std() / np.sqrt(20)
    assert half / 1.5 < (est.ci_high - est.ci_low) / 2 < half * 1.5
    none = actor_critic_reuse_error(
        policy,
        lambda o, a: np.zeros(len(o)),
        np.zeros((4, 2), np.float32),
        lambda: Countdown(1),
        episodes=20,
        gamma=1.0,
        confidence=None,
    )
    assert np.isnan(none.ci_low) and none.reuse_error == est.reuse_error


def test_rollout_steps_envs_together_and_honours_its_options():
    envs = [Countdown(3), Countdown(6), Countdown(6)]
    calls = []

    def policy(obs):
        calls.append(obs.shape)
        return np.ones((len(obs), 1), np.float32)

    runs = rollout(
        policy,
        envs,
        gamma=0.5,
        seeds=[7, 8, 9],
        to_env=lambda a: 2 * a,
        active=[True, True, False],
        max_steps=4,
    )
    np.testing.assert_array_equal(runs.lengths, [3, 4, 0])
    np.testing.assert_array_equal(runs.returns, [6.0, 8.0, 0.0])
    np.testing.assert_allclose(runs.discounted_returns, [2 * 1.75, 2 * 1.875, 0.0])
    np.testing.assert_array_equal(runs.initial_obs[:, 1], [7, 8, 9])
    assert calls == [(3, 2)] * 4  # one batched call per step while any env is alive


def test_parts_and_spacing():
    parts = reuse_error_parts(
        np.array([3.0, 4.0]), np.array([1.0, 2.0]), np.array([[1.0, 3.0], [0.0, 0.0]])
    )
    np.testing.assert_array_equal(parts["mc_return"], [2.0, 0.0])
    np.testing.assert_array_equal(parts["reuse_error"], [1.0, 4.0])
    np.testing.assert_array_equal(parts["reuse_error_init"], [-1.0, 2.0])
    np.testing.assert_array_equal(evenly_spaced(10, 4), [0, 3, 6, 9])
    np.testing.assert_array_equal(evenly_spaced(3, 100), [0, 1, 2])
    est = actor_critic_reuse_error(
        constant(0.0),
        q_sum,
        np.array([[t, 0] for t in range(10)], np.float32),
        lambda: Countdown(2),
        episodes=2,
        gamma=0.9,
        max_states=4,
    )
    assert est.n_states == 4 and est.q_buffer == pytest.approx(np.mean([0, 3, 6, 9]))
    one = actor_critic_reuse_error(
        constant(1.0),
        q_sum,
        np.array([[2, 0]], np.float32),
        lambda: Countdown(1),
        episodes=2,
        gamma=0.9,
    )
    assert one.reuse_error == one.ci_low == one.ci_high == pytest.approx(2.0)


def test_mean_q_under_jit_and_vmap():
    w = jnp.array([[1.0], [2.0]])

    def f(scale, states):
        return mean_q(lambda s: scale * s[:, :1], lambda s, a: (s @ w)[:, 0] + a[:, 0], states)

    states = jnp.arange(8.0).reshape(4, 2)
    out = jax.jit(jax.vmap(f, (0, None)))(jnp.array([0.0, 1.0]), states)
    expect = [float(np.mean(states @ w)), float(np.mean(states @ w + states[:, :1]))]
    np.testing.assert_allclose(out, expect, rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(episodes=0), "episodes must be an integer >= 1"),
        (dict(episodes=1), "a CI needs at least 2 test episodes"),
        (dict(gamma=1.5), r"gamma must be in \[0, 1\]"),
        (dict(reset_seeds=[1]), r"reset_seeds must hold one seed per episode \(2\)"),
        (dict(q_fn=lambda o, a: np.zeros(1)), "q_fn must return one value per state"),
        (dict(q_fn=lambda o, a: np.full(len(o), np.nan)), "q_fn returned non-finite"),
        (dict(states=np.zeros((0, 2))), "states must be a non-empty batch"),
        (dict(confidence=1.0), r"confidence must be in \(0, 1\)"),
    ],
)
def test_bad_input_is_named(kwargs, message):
    args = dict(
        policy=constant(0.0),
        q_fn=q_sum,
        states=np.zeros((3, 2), np.float32),
        env_fn=lambda: Countdown(2),
        episodes=2,
        gamma=0.9,
    )
    with pytest.raises(ValueError, match=message):
        actor_critic_reuse_error(**{**args, **kwargs})


def test_equals_the_trainers_figure_on_the_same_run(monkeypatch):
    monkeypatch.setenv("BIRIS_FAST_COMPILE", "1")
    from biris.agents import Trainer, make_config
    from biris.agents.envs import make_env

    cfg = make_config(
        "sac",
        env="InvertedPendulum-v5",
        steps=200,
        warmup=64,
        batch_size=32,
        hidden=(16, 16),
        buffer_size=500,
        eval_every=100,
        eval_episodes=3,
        reuse_states=40,
    )
    trainer = Trainer(cfg)
    trainer.run()
    k = len(trainer.eval_steps)  # the index the next evaluation seeds its episodes with
    ev = trainer.evaluate()
    seeds = [int(np.random.SeedSequence([0, 2, k, j]).generate_state(1)[0]) for j in range(3)]
    state0 = jax.tree.map(lambda x: x[0], trainer.state)
    buf = trainer.buffers[0]
    est = actor_critic_reuse_error(
        # the trainer's own compiled greedy policy (one seed): the same test episodes
        lambda o: np.asarray(trainer._greedy(trainer.state, jnp.asarray(o)[None]))[0],
        lambda o, a: trainer.agent.q_value(state0, jnp.asarray(o), jnp.asarray(a)),
        buf.obs[: len(buf)],
        lambda: make_env(cfg.env),
        episodes=cfg.eval_episodes,
        gamma=cfg.gamma,
        reset_seeds=seeds,
        to_env=trainer.spec.to_env,
        max_states=cfg.reuse_states,
    )
    for name in (
        "q_buffer",
        "q_init",
        "mc_return",
        "reuse_error",
        "reuse_error_init",
        "return_mean",
    ):
        np.testing.assert_allclose(getattr(est, name), ev[name][0], rtol=1e-5, atol=1e-5)
    assert est.ci_low <= est.reuse_error <= est.ci_high
