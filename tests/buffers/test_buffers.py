"""Replay buffers: ring semantics, sum tree, PER frequencies and importance weights."""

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


def test_buffer_own_generator_and_state_dict_roundtrip():
    a = ReplayBuffer(50, 3, 2, np.random.default_rng(7))
    b = ReplayBuffer(50, 3, 2, np.random.default_rng(7))
    fill(a, 20)
    fill(b, 20)
    a.sample(8)
    b.sample(8)
    state = a.state_dict()
    assert state["obs"].shape == (20, 3)  # the filled part only
    c = ReplayBuffer(50, 3, 2, np.random.default_rng(99))
    fill(c, 30)  # contents that the state replaces
    c.load_state_dict(state)
    assert c.obs.shape == (50, 3) and len(c) == 20 and c.ptr == 20 and (c.obs[20:] == 0).all()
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


def test_per_state_dict_roundtrip_continues_identically():
    buf = PrioritizedReplayBuffer(32, 3, 2, np.random.default_rng(5))
    fill(buf, 40)  # wrapped
    buf.update_priorities(np.arange(32), np.linspace(0, 3, 32))
    buf.update_priorities([3, 3, 9], [7.0, 0.5, 2.0])
    copy = PrioritizedReplayBuffer(32, 3, 2, np.random.default_rng(0), alpha=0.1)
    copy.load_state_dict(buf.state_dict())
    assert copy.alpha == buf.alpha and copy.max_priority == buf.max_priority
    # the tree rebuilt from its leaves is the incrementally updated one, bit for bit
    np.testing.assert_array_equal(copy.tree.sums, buf.tree.sums)
    np.testing.assert_array_equal(copy.tree.mins, buf.tree.mins)
    for _ in range(3):
        _, i1, w1 = buf.sample(10)
        _, i2, w2 = copy.sample(10)
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(w1, w2)
        buf.update_priorities(i1, w1)
        copy.update_priorities(i2, w2)
        buf.add(np.ones(3), np.ones(2), 1.0, np.ones(3), 0.0, 0.0)
        copy.add(np.ones(3), np.ones(2), 1.0, np.ones(3), 0.0, 0.0)


@pytest.mark.parametrize("capacity", [1, 2, 7, 64])
def test_sum_tree_set_leaves_equals_updates(capacity):
    rng = np.random.default_rng(capacity)
    tree, rebuilt = SumTree(capacity), SumTree(capacity)
    n = max(1, capacity - 1)
    tree.update(np.arange(n), rng.uniform(0, 3, n))  # each stored transition has a priority
    for _ in range(5):
        tree.update(rng.integers(0, n, 4), rng.uniform(0, 3, 4))
    rebuilt.set_leaves(tree.leaves(n))
    np.testing.assert_array_equal(rebuilt.sums, tree.sums)
    np.testing.assert_array_equal(rebuilt.mins, tree.mins)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"capacity": 64}, "capacity is 64, the buffer's 32"),
        ({"size": 33}, r"size must be an integer in \[0, 32\]"),
        ({"ptr": 3}, "ptr 3 does not fit size 20"),
        ({"obs": np.zeros((20, 4), np.float32)}, r"obs must be a float32 array of shape \(20, 3\)"),
        ({"reward": np.zeros(20)}, "reward must be a float32 array"),
        ({"rng": {"bit_generator": "MT19937"}}, "the RNG state is not a PCG64 state"),
        ({"priorities": np.full(20, np.nan)}, "priorities must be a float64 array, finite"),
        ({"beta": 2.0}, r"beta must be in \[0, 1\]"),
    ],
)
def test_a_state_that_does_not_fit_is_refused_and_changes_nothing(edit, message):
    buf = PrioritizedReplayBuffer(32, 3, 2, np.random.default_rng(5))
    fill(buf, 20)
    other = PrioritizedReplayBuffer(32, 3, 2, np.random.default_rng(6))
    fill(other, 5)
    before = other.state_dict()
    with pytest.raises(ValueError, match=message):
        other.load_state_dict({**buf.state_dict(), **edit})
    after = other.state_dict()
    assert after["size"] == 5 and after["rng"] == before["rng"]
    np.testing.assert_array_equal(after["priorities"], before["priorities"])
