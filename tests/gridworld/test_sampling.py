"""Sampling visit counts from the tables and from the real env."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_table_policy

from biris.gridworld import (
    VisitCounts,
    build_mdp,
    exact_evaluation,
    sample_visit_counts,
    sample_visit_counts_env,
)


def _check_consistent(mdp, buf, pi_hat):
    counts = np.asarray(buf.counts)
    lengths = np.asarray(buf.lengths)
    reached = np.asarray(buf.reached_goal)
    returns = np.asarray(buf.returns)
    assert counts.shape[-2:] == (mdp.n_states, mdp.n_actions)
    np.testing.assert_array_equal(counts.sum((-1, -2)), lengths)
    assert (counts[..., np.asarray(pi_hat) == 0] == 0).all()
    assert ((lengths >= 1) & (lengths <= mdp.max_steps)).all()
    if not ((mdp.next_state == mdp.n_states) & ~mdp.enters_goal).any():  # no lava:
        np.testing.assert_array_equal(lengths[~reached], mdp.max_steps)  # truncated
    np.testing.assert_allclose(returns[reached], mdp.goal_reward(lengths[reached] - 1), rtol=1e-6)
    assert (returns[~reached] == 0).all()


def test_same_key_same_sample_different_keys_differ():
    mdp = build_mdp("MiniGrid-Empty-Random-5x5-v0")
    pi = random_table_policy(mdp, seed=0)
    a = sample_visit_counts(mdp, pi, 20, jax.random.key(1))
    b = sample_visit_counts(mdp, pi, 20, jax.random.key(1))
    c = sample_visit_counts(mdp, pi, 20, jax.random.key(2))
    assert isinstance(a, VisitCounts)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.counts, c.counts)
    _check_consistent(mdp, a, pi)


def test_vmap_over_keys_and_policies():
    mdp = build_mdp("MiniGrid-Empty-6x6-v0")
    pis = jnp.stack([random_table_policy(mdp, seed=i, greedy=(0.0, 0.2)) for i in range(4)])
    pis = pis.at[:, :, 5].set(0.0)  # an action pi_hat never takes ...
    pis = pis / pis.sum(-1, keepdims=True)
    keys = jax.random.split(jax.random.key(0), 4)
    buf = jax.jit(jax.vmap(lambda p, k: sample_visit_counts(mdp, p, 16, k)))(pis, keys)
    assert buf.counts.shape == (4, 16, mdp.n_states, 7)
    assert buf.returns.shape == buf.lengths.shape == buf.reached_goal.shape == (4, 16)
    assert buf.counts.dtype == jnp.float32 and buf.lengths.dtype == jnp.int32
    _check_consistent(mdp, buf, pis[0])  # ... is never counted (pis[:, :, 5] == 0)
    assert not bool(buf.reached_goal.all())  # truncated episodes are in the sample
    # Each row of the batch is the unbatched sample with that key and policy.
    one = sample_visit_counts(mdp, pis[2], 16, keys[2])
    np.testing.assert_array_equal(buf.counts[2], one.counts)
    np.testing.assert_array_equal(buf.returns[2], one.returns)


@pytest.mark.parametrize("task", ["MiniGrid-Empty-Random-6x6-v0", "MiniGrid-Empty-8x8-v0"])
def test_table_sampling_matches_exact_values(task):
    mdp = build_mdp(task)
    pi = random_table_policy(mdp, seed=3, greedy=(0.0, 0.1))
    m = 4000
    buf = sample_visit_counts(mdp, pi, m, jax.random.key(3))
    ev = exact_evaluation(mdp, pi)
    ret, lengths = np.asarray(buf.returns), np.asarray(buf.lengths, float)
    reached = np.asarray(buf.reached_goal, float)
    for est, exact in [
        (ret, ev.expected_return),
        (lengths, ev.expected_length),
        (reached, ev.goal_probability),
    ]:
        se = est.std(ddof=1) / np.sqrt(m)
        assert abs(est.mean() - float(exact)) < 3.5 * se, (est.mean(), exact, se)
    # Mean visit counts of the most visited state-action pairs: E N[s,a] = visits(s) pi(a|s).
    expected = np.asarray(ev.state_visits)[:, None] * pi
    counts = np.asarray(buf.counts)
    for flat in np.argsort(-expected.ravel())[:5]:
        s, a = divmod(int(flat), mdp.n_actions)
        se = counts[:, s, a].std(ddof=1) / np.sqrt(m)
        assert abs(counts[:, s, a].mean() - expected[s, a]) < 3.5 * se


def test_table_and_real_env_sampling_agree(real_env_samples):
    """Two-sample comparison: the table sampler against the real env (same policy)."""
    for i, (task, (mdp, pi, _, env_buf)) in enumerate(real_env_samples.items()):
        tab = sample_visit_counts(mdp, pi, 4000, jax.random.key(10 + i))
        _check_consistent(mdp, env_buf, pi)
        pairs = [
            (np.asarray(tab.returns), env_buf.returns),
            (np.asarray(tab.lengths, float), env_buf.lengths.astype(float)),
        ]
        mean_counts = env_buf.counts.mean(0)
        for flat in np.argsort(-mean_counts.ravel())[:4]:
            s, a = divmod(int(flat), mdp.n_actions)
            pairs.append((np.asarray(tab.counts[:, s, a]), env_buf.counts[:, s, a]))
        for x, y in pairs:
            se = np.sqrt(x.var(ddof=1) / x.size + y.var(ddof=1) / y.size)
            assert abs(x.mean() - y.mean()) < 3.5 * se, (task, x.mean(), y.mean(), se)


def test_real_env_sampler_table_and_callable_policies_agree():
    """A callable on the image and the equivalent table give the same real-env sample."""
    task = "MiniGrid-Empty-Random-5x5-v0"
    mdp = build_mdp(task)
    table_by_image = {}
    rng = np.random.default_rng(0)
    for o in mdp.obs:
        table_by_image.setdefault(o.tobytes(), rng.dirichlet(np.ones(7) * 0.5))

    def policy(image):
        assert image.shape == (7, 7, 3) and image.dtype == np.uint8
        return table_by_image[image.tobytes()]

    table = np.stack([table_by_image[o.tobytes()] for o in mdp.obs])
    a = sample_visit_counts_env(task, policy, 15, seed=5)
    b = sample_visit_counts_env(task, table, 15, seed=5)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    _check_consistent(mdp, a, table)
    c = sample_visit_counts_env(task, table, 15, seed=6)
    assert not np.array_equal(a.counts, c.counts)


def test_shape_errors():
    mdp = build_mdp("MiniGrid-Empty-5x5-v0")
    with pytest.raises(ValueError, match="shape"):
        sample_visit_counts(mdp, jnp.ones((3, 7)) / 7, 4, jax.random.key(0))
    with pytest.raises(ValueError, match="shape"):
        sample_visit_counts_env("MiniGrid-Empty-5x5-v0", np.ones((3, 7)) / 7, 4)
