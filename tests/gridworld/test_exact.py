"""Exact evaluation: reference values, a dense float64 reference, the real env."""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import minigrid  # noqa: F401
import numpy as np
import pytest
from conftest import random_table_policy, shortest_path_actions

from biris.gridworld import (
    build_mdp,
    exact_evaluation,
    exact_return,
    goal_probability,
    trajectory_kl,
)


def dense_reference(mdp, pi, pi_hat=None, discount=1.0):
    """Float64 numpy forward DP with a dense (S, S) transition matrix."""
    n_s = mdp.n_states
    p = np.zeros((n_s, n_s + 1))
    for s in range(n_s):
        for a in range(mdp.n_actions):
            p[s, mdp.next_state[s, a]] += pi[s, a]
    p_goal = (pi * mdp.enters_goal).sum(1)
    kl_s = np.zeros(n_s)
    if pi_hat is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            kl_s = np.where(pi > 0, pi * np.log(pi / pi_hat), 0.0).sum(1)
    d = mdp.init_dist.copy()
    ret = goal = kl = length = 0.0
    visits = np.zeros(n_s)
    for t in range(mdp.max_steps):
        ret += discount**t * mdp.goal_reward(t) * d @ p_goal
        goal += d @ p_goal
        kl += d @ kl_s
        length += d.sum()
        visits += d
        d = d @ p[:, :n_s]
    return ret, goal, kl, length, visits


@pytest.mark.parametrize(
    "task, expected",
    [
        ("MiniGrid-Empty-5x5-v0", 0.200),
        ("MiniGrid-Empty-8x8-v0", 0.085),
        ("MiniGrid-Empty-16x16-v0", 0.038),
    ],
)
def test_uniform_policy_returns(task, expected):
    # facts of the real minigrid package, checked by these tests
    mdp = build_mdp(task)
    pi = jnp.full((mdp.n_states, 7), 1 / 7)
    assert round(float(exact_return(mdp, pi)), 3) == expected


@pytest.mark.parametrize("task", ["MiniGrid-Empty-Random-6x6-v0", "MiniGrid-Empty-8x8-v0"])
def test_matches_dense_float64_reference(task):
    mdp = build_mdp(task)
    pi = random_table_policy(mdp, seed=1, greedy=(0.0, 0.1))
    pi_hat = random_table_policy(mdp, seed=2, greedy=(0.0, 0.1))
    ref = dense_reference(mdp, pi, pi_hat)
    ev = exact_evaluation(mdp, pi, pi_hat)
    for got, want in zip(ev[:4], ref[:4], strict=True):
        assert float(got) == pytest.approx(want, rel=2e-4, abs=1e-6)
    np.testing.assert_allclose(ev.state_visits, ref[4], rtol=2e-4, atol=1e-5)
    assert float(ev.state_visits.sum()) == pytest.approx(ref[3], rel=2e-4)
    disc = exact_evaluation(mdp, pi, discount=0.97).expected_return
    assert float(disc) == pytest.approx(dense_reference(mdp, pi, discount=0.97)[0], rel=2e-4)
    assert float(goal_probability(mdp, pi)) == pytest.approx(ref[1], rel=2e-4)
    assert float(trajectory_kl(mdp, pi, pi_hat)) == pytest.approx(ref[2], rel=2e-4)


@pytest.mark.parametrize(
    "task",
    [
        "MiniGrid-Empty-5x5-v0",
        "MiniGrid-Empty-8x8-v0",
        "MiniGrid-Empty-16x16-v0",
        "MiniGrid-DistShift1-v0",  # not EmptyEnv: its start is read from the real env
    ],
)
def test_deterministic_policy_equals_one_real_episode(task):
    """Deterministic start, dynamics and policy: J is the return of one real episode
    (three forward-heavy random policies, and a shortest path to the goal)."""
    mdp = build_mdp(task)
    rng = np.random.default_rng(3)
    policies = [rng.choice([0, 1, 2, 2, 2], size=mdp.n_states) for _ in range(3)]
    for actions in [*policies, shortest_path_actions(mdp)]:
        env = gym.make(task)
        env.reset(seed=0)
        u = env.unwrapped
        total, steps = 0.0, 0
        while True:
            s = mdp.state_of(u.agent_pos[0], u.agent_pos[1], u.agent_dir)
            _, r, term, trunc, _ = env.step(int(actions[s]))
            total, steps = total + r, steps + 1
            if term or trunc:
                break
        pi = np.eye(7)[actions]
        ev = exact_evaluation(mdp, pi)
        assert float(ev.expected_return) == pytest.approx(total, abs=1e-5)
        assert float(ev.goal_probability) == pytest.approx(float(term and r > 0), abs=1e-6)
        assert float(ev.expected_length) == pytest.approx(steps, rel=1e-6)


def test_agrees_with_real_env_monte_carlo(real_env_samples):
    for task, (mdp, pi, _, buf) in real_env_samples.items():
        ev = exact_evaluation(mdp, pi)
        m = buf.returns.shape[0]
        for est, exact in [
            (buf.returns, ev.expected_return),
            (buf.reached_goal.astype(float), ev.goal_probability),
            (buf.lengths.astype(float), ev.expected_length),
        ]:
            se = est.std(ddof=1) / np.sqrt(m)
            # 1/m: a sample with no spread (e.g. every episode reached the goal).
            assert abs(est.mean() - float(exact)) < 3 * se + 1 / m, (task, est.mean(), exact)
        # Expected state visits against the real env's mean visit counts (a few states).
        visits = buf.counts.sum(-1)
        for s in np.argsort(-np.asarray(ev.state_visits))[:3]:
            se = visits[:, s].std(ddof=1) / np.sqrt(m)
            assert abs(visits[:, s].mean() - float(ev.state_visits[s])) < 3.5 * se


def test_trajectory_kl_zero_for_same_policy():
    mdp = build_mdp("MiniGrid-Empty-8x8-v0")
    pi = random_table_policy(mdp, seed=4)
    assert float(trajectory_kl(mdp, pi, pi)) == 0.0
    assert float(exact_evaluation(mdp, pi).trajectory_kl) == 0.0


def test_trajectory_kl_agrees_with_monte_carlo(real_env_samples):
    """KL[p^pi || p^pi_hat] = E_{tau ~ pi} log p^pi(tau) / p^pi_hat(tau), estimated from
    real-env episodes of pi through their visit counts."""
    for task, (mdp, pi, pi_hat, buf) in real_env_samples.items():
        log_ratio = np.einsum("msa,sa->m", buf.counts, np.log(pi) - np.log(pi_hat))
        se = log_ratio.std(ddof=1) / np.sqrt(log_ratio.size)
        exact = float(trajectory_kl(mdp, pi, pi_hat))
        assert exact > 0
        assert abs(log_ratio.mean() - exact) < 3 * se, (task, log_ratio.mean(), exact, se)


def test_kl_infinite_when_pi_hat_misses_an_action():
    mdp = build_mdp("MiniGrid-Empty-5x5-v0")
    pi = jnp.full((mdp.n_states, 7), 1 / 7)
    pi_hat = jnp.zeros((mdp.n_states, 7)).at[:, :3].set(1 / 3)
    assert float(trajectory_kl(mdp, pi, pi_hat)) == np.inf
    assert np.isfinite(float(trajectory_kl(mdp, pi_hat, pi)))  # the reverse is finite


def test_batch_vmap_and_jit_agree():
    mdp = build_mdp("MiniGrid-Empty-Random-5x5-v0")
    pis = np.stack([random_table_policy(mdp, seed=i) for i in range(6)]).reshape(2, 3, -1, 7)
    pi_hat = random_table_policy(mdp, seed=99)
    batched = exact_evaluation(mdp, pis, pi_hat)
    assert batched.expected_return.shape == (2, 3)
    assert batched.state_visits.shape == (2, 3, mdp.n_states)
    flat = pis.reshape(6, -1, 7)
    vmapped = jax.vmap(lambda p: exact_evaluation(mdp, p, pi_hat))(flat)
    jitted = jax.jit(jax.vmap(lambda p: trajectory_kl(mdp, p, pi_hat)))(flat)
    singles = [exact_evaluation(mdp, p, pi_hat) for p in flat]
    for field in range(5):
        want = np.stack([np.asarray(s[field]) for s in singles])
        np.testing.assert_allclose(np.asarray(batched[field]).reshape(want.shape), want, rtol=1e-5)
        np.testing.assert_allclose(vmapped[field], want, rtol=1e-5)
    np.testing.assert_allclose(jitted, [float(s.trajectory_kl) for s in singles], rtol=1e-5)


def test_gradient_matches_finite_differences():
    mdp = build_mdp("MiniGrid-Empty-5x5-v0")
    rng = np.random.default_rng(5)
    logits = rng.normal(size=(mdp.n_states, 7))
    direction = rng.normal(size=logits.shape)
    pi_hat = random_table_policy(mdp, seed=6, greedy=(0.0, 0.1))

    def objective_np(z):
        p = np.exp(z - z.max(1, keepdims=True))
        p /= p.sum(1, keepdims=True)
        ret, _, kl, _, _ = dense_reference(mdp, p, pi_hat)
        return ret - 0.1 * kl

    def objective_jax(z):
        ev = exact_evaluation(mdp, jax.nn.softmax(z, axis=-1), pi_hat)
        return ev.expected_return - 0.1 * ev.trajectory_kl

    g = jax.grad(objective_jax)(jnp.asarray(logits, jnp.float32))
    assert np.isfinite(g).all()
    h = 1e-5
    fd = (objective_np(logits + h * direction) - objective_np(logits - h * direction)) / (2 * h)
    assert float(jnp.vdot(g, direction)) == pytest.approx(fd, rel=1e-3)
    # Finite gradients also where pi has zeros (0 log 0).
    pi0 = jnp.zeros((mdp.n_states, 7)).at[:, 2].set(1.0)
    g0 = jax.grad(lambda p: trajectory_kl(mdp, p, pi_hat))(pi0)
    assert np.isfinite(g0).all()


def test_shape_errors():
    mdp = build_mdp("MiniGrid-Empty-5x5-v0")
    with pytest.raises(ValueError, match="n_states, n_actions"):
        exact_return(mdp, jnp.ones((mdp.n_states + 1, 7)) / 7)
    with pytest.raises(ValueError, match="pi_hat"):
        trajectory_kl(mdp, jnp.ones((mdp.n_states, 7)) / 7, jnp.ones((3, 7)) / 7)
