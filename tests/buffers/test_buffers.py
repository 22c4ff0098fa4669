"""Replay buffers: ring semantics, sum tree, PER frequencies and importance weights."""

import pickle

import numpy as np
import pytest
from scipy import stats

from biris.buffers import PrioritizedReplayBuffer, ReplayBuffer, SumTree


def fill(buf, n, obs_dim=3, act_dim=2):
    for i in range(n):
        buf.add(np.full(obs_dim, i), np.full(act_dim, -i), i, np.full(obs_dim, i + 1), i % 2, -i)


def test_ring_buffer_wraps_and_samples_stored_transitions():
    buf = ReplayBuffer(5, 3, 2, np.random.default_rng(0))
    fill(buf, 7)
    assert len(buf) == 5 and buf.ptr == 2
    assert sorted(buf.reward.tolist()) == [2, 3, 4, 5, 6]
    batch, idx, w = buf.sample(5)
    for _ in range(20):
        b, i, _ = buf.sample(5)
        batch = type(b)(*(np.concatenate([x, y]) for x, y in zip(batch, b)))
        idx = np.concatenate([idx, i])
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.obs[:, 0] + 1)
    np.testing.assert_array_equal(batch.reward, buf.reward[idx])
    np.testing.assert_array_equal(batch.behavior_logp, -batch.reward)
    assert (w == 1).all() and w.dtype == np.float32 and set(idx.tolist()) == set(range(5))


def test_batch_larger_than_filled_buffer_is_an_error():
    buf = ReplayBuffer(100, 3, 2, np.random.default_rng(0))
    fill(buf, 10)
    with pytest.raises(ValueError, match="batch_size must be <= the number of stored"):
        buf.sample(11)
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        ReplayBuffer(10, 3, 2, rng=0)


def test_buffer_own_generator_and_pickle_roundtrip():
    a = ReplayBuffer(50, 3, 2, np.random.default_rng(7))
    b = ReplayBuffer(50, 3, 2, np.random.default_rng(7))
    fill(a, 20)
    fill(b, 20)
    a.sample(8)
    b.sample(8)
    c = pickle.loads(pickle.dumps(a))
    assert c.obs.shape == (50, 3) and len(c) == 20
    first = a.sample(16)[1]
    np.testing.assert_array_equal(first, c.sample(16)[1])
    np.testing.assert_array_equal(first, b.sample(16)[1])


def test_sum_tree_prefix_search_matches_cumsum():
    rng = np.random.default_rng(1)
    tree = SumTree(13)
    p = rng.uniform(0, 2, 13)
    p[[3, 7]] = 0.0
    tree.update(np.arange(13), p)
    assert tree.total == pytest.approx(p.sum()) and tree.min == 0.0
    u = rng.uniform(0, p.sum(), 1000)
    np.testing.assert_array_equal(tree.find(u), np.searchsorted(np.cumsum(p), u, side="right"))
    assert not np.isin(tree.find(u), [3, 7]).any()
    tree.update([3], [5.0])
    assert tree.total == pytest.approx(p.sum() + 5.0)


def test_per_sampling_frequencies_match_priorities_chi_square():
    buf = PrioritizedReplayBuffer(8, 3, 2, np.random.default_rng(3), alpha=0.6, beta=0.4)
    fill(buf, 8)
    td = np.array([0.0, 0.1, 0.5, 1.0, 2.0, 4.0, 0.3, 8.0])
    buf.update_priorities(np.arange(8), td)
    expected_p = (td + buf.eps) ** 0.6
    np.testing.assert_allclose(buf.probabilities(), expected_p / expected_p.sum())
    n = 5000 * 8
    counts = np.zeros(8)
    for _ in range(5000):
        _, idx, _ = buf.sample(8)
        counts += np.bincount(idx, minlength=8)
    _, pvalue = stats.chisquare(counts, n * expected_p / expected_p.sum())
    assert pvalue > 0.01
    # the same test rejects uniform frequencies
    assert stats.chisquare(counts, np.full(8, n / 8)).pvalue < 1e-6


def test_per_importance_weights_formula_and_new_transitions_at_max_priority():
    buf = PrioritizedReplayBuffer(16, 3, 2, np.random.default_rng(4), alpha=0.5, beta=0.7)
    fill(buf, 6)
    td = np.array([0.2, 1.0, 3.0, 0.05, 0.5, 2.0])
    buf.update_priorities(np.arange(6), td)
    _, idx, w = buf.sample(6)
    probs = buf.probabilities()
    n = len(buf)
    raw = (n * probs) ** -0.7
    np.testing.assert_allclose(w, raw[idx] / raw.max(), rtol=1e-6)
    assert w.max() <= 1.0
    buf.add(np.zeros(3), np.zeros(2), 0.0, np.zeros(3), 0.0, 0.0)
    assert buf.tree[[6]][0] == pytest.approx(buf.max_priority)
    assert buf.max_priority == pytest.approx((3.0 + buf.eps) ** 0.5)


def test_per_pickle_roundtrip_continues_identically():
    buf = PrioritizedReplayBuffer(32, 3, 2, np.random.default_rng(5))
    fill(buf, 20)
    buf.update_priorities(np.arange(20), np.linspace(0, 3, 20))
    copy = pickle.loads(pickle.dumps(buf))
    for _ in range(3):
        _, i1, w1 = buf.sample(10)
        _, i2, w2 = copy.sample(10)
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(w1, w2)
        buf.update_priorities(i1, w1)
        copy.update_priorities(i2, w2)
