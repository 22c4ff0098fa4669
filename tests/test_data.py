"""biris.data: padded (n, T) arrays from episode lists, replay buffers and Minari datasets,
fed to the estimators of biris.ope."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

from biris.buffers import ReplayBuffer
from biris.data import (
    Episodes,
    RecordBehaviorLogProb,
    from_buffer,
    from_episodes,
    from_minari,
)
from biris.ope import ordinary_is, weighted_is


def random_episodes(rng, lengths, obs_dim=3, act_dim=2, final_obs=True):
    return [
        {
            "observations": rng.normal(size=(t + int(final_obs), obs_dim)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (t, act_dim)).astype(np.float32),
            "rewards": rng.normal(size=t),
            "behavior_logp": rng.normal(-1.0, 0.3, t),
        }
        for t in lengths
    ]


def test_episodes_of_unequal_length_are_padded_and_feed_the_estimators():
    rng = np.random.default_rng(0)
    eps = random_episodes(rng, [4, 7, 1, 5])
    data = from_episodes(eps)
    assert data.observations.shape == (4, 7, 3) and data.actions.shape == (4, 7, 2)
    assert data.rewards.shape == data.behavior_logp.shape == (4, 7)
    np.testing.assert_array_equal(data.lengths, [4, 7, 1, 5])
    np.testing.assert_array_equal(data.mask.sum(axis=1), [4, 7, 1, 5])
    for i, ep in enumerate(eps):
        t = len(ep["actions"])
        np.testing.assert_array_equal(data.observations[i, :t], ep["observations"][:t])
        np.testing.assert_allclose(data.rewards[i, :t], ep["rewards"], rtol=1e-6)
        assert not data.rewards[i, t:].any() and not data.observations[i, t:].any()
    # a target policy's log-densities on the stored steps, then IS / WIS against a
    # per-episode computation without padding
    target = data.log_prob(lambda o, a: -np.sum(a**2, axis=-1) + 0.1 * o[:, 0])
    assert target.shape == (4, 7) and not target[~data.mask].any()
    gamma = 0.9
    log_w, ret = [], []
    for ep in eps:
        t = len(ep["actions"])
        lp = -np.sum(ep["actions"] ** 2, axis=-1) + 0.1 * ep["observations"][:t, 0]
        log_w.append(np.sum(lp - ep["behavior_logp"]))
        ret.append(np.sum(gamma ** np.arange(t) * ep["rewards"]))
    w, ret = np.exp(log_w), np.array(ret)
    kw = dict(lengths=data.lengths, discount=gamma)
    np.testing.assert_allclose(
        ordinary_is(target, data.behavior_logp, data.rewards, **kw), np.mean(w * ret), rtol=1e-5
    )
    np.testing.assert_allclose(
        weighted_is(target, data.behavior_logp, data.rewards, **kw),
        np.sum(w * ret) / np.sum(w),
        rtol=1e-5,
    )


def test_observations_without_final_state_and_logp_with_a_reset_placeholder():
    rng = np.random.default_rng(1)
    eps = random_episodes(rng, [3, 2], final_obs=False)
    eps[0]["behavior_logp"] = np.concatenate([[np.nan], eps[0]["behavior_logp"]])
    data = from_episodes(eps)
    np.testing.assert_allclose(data.behavior_logp[0, :3], eps[0]["behavior_logp"][1:], rtol=1e-6)


def test_split_and_select():
    data = from_episodes(random_episodes(np.random.default_rng(2), [2, 5, 3, 4, 6, 1]))
    a, b = data.split(0.5, seed=3)
    assert len(a) == len(b) == 3
    assert sorted([*a.lengths, *b.lengths]) == [1, 2, 3, 4, 5, 6]
    for part in (a, b):
        assert part.rewards.shape[1] == part.lengths.max()
    with pytest.raises(ValueError, match="fraction must be in"):
        data.split(1.0)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda e: e.pop("behavior_logp"), "episode 0 has no behaviour log-density under"),
        (lambda e: e.update(rewards=e["rewards"][:-1]), "rewards must have one entry per"),
        (lambda e: e.update(observations=e["observations"][:1]), "observations must have"),
        (lambda e: e.update(behavior_logp=e["behavior_logp"][:-2]), "one entry per action"),
        (lambda e: e["behavior_logp"].__setitem__(0, np.inf), "non-finite"),
        (lambda e: e.pop("actions"), "episode 0 has no 'actions'"),
    ],
)
def test_bad_episodes_are_named(edit, message):
    eps = random_episodes(np.random.default_rng(4), [3, 4])
    edit(eps[0])
    with pytest.raises(ValueError, match=message):
        from_episodes(eps)


def test_missing_key_names_the_key_and_the_ways_out():
    eps = random_episodes(np.random.default_rng(5), [3])
    with pytest.raises(ValueError) as err:
        from_episodes(eps, behavior_logp_key="logp_b")
    msg = str(err.value)
    assert "'logp_b'" in msg and "log it at collection" in msg
    assert "behaviour model" in msg and "biris does not build one" in msg
    with pytest.raises(ValueError, match="at least one episode"):
        from_episodes([])


def fill(buffer, episodes):
    for ep in episodes:
        t = len(ep["actions"])
        for k in range(t):
            term = float(ep.get("terminal", False) and k == t - 1)
            buffer.add(
                ep["observations"][k],
                ep["actions"][k],
                ep["rewards"][k],
                ep["observations"][k + 1],
                term,
                ep["behavior_logp"][k],
            )


def test_episodes_from_a_replay_buffer():
    rng = np.random.default_rng(6)
    eps = random_episodes(rng, [4, 6, 3, 5])
    eps[0]["terminal"] = eps[3]["terminal"] = True  # 1 and 2 end by truncation
    buf = ReplayBuffer(100, 3, 2, np.random.default_rng(0))
    fill(buf, eps)
    data = from_buffer(buf)
    np.testing.assert_array_equal(data.lengths, [4, 6, 3, 5])
    for i, ep in enumerate(eps):
        t = len(ep["actions"])
        np.testing.assert_array_equal(data.actions[i, :t], ep["actions"])
        np.testing.assert_allclose(data.behavior_logp[i, :t], ep["behavior_logp"], rtol=1e-6)
    # the last episode unfinished: left out unless asked for
    fill(buf, random_episodes(rng, [2]))
    np.testing.assert_array_equal(from_buffer(buf).lengths, [4, 6, 3, 5])
    np.testing.assert_array_equal(from_buffer(buf, keep_partial=True).lengths, [4, 6, 3, 5, 2])


def test_a_wrapped_buffer_drops_its_overwritten_first_episode():
    rng = np.random.default_rng(7)
    eps = random_episodes(rng, [5, 4, 3, 4])
    for ep in eps:
        ep["terminal"] = True
    buf = ReplayBuffer(12, 3, 2, np.random.default_rng(0))
    fill(buf, eps)  # 16 transitions: the first 4 are gone, episode 0 keeps its last step
    assert buf.ptr == 4
    np.testing.assert_array_equal(from_buffer(buf).lengths, [4, 3, 4])
    np.testing.assert_array_equal(from_buffer(buf, keep_partial=True).lengths, [1, 4, 3, 4])
    np.testing.assert_array_equal(from_buffer(buf).actions[0, :4], eps[1]["actions"])
    with pytest.raises(ValueError, match="the buffer is empty"):
        from_buffer(ReplayBuffer(5, 3, 2, np.random.default_rng(0)))


def gaussian_logp(obs, action, sigma=0.5):
    mean = -0.5 * obs[..., :1]
    z = (np.asarray(action) - mean) / sigma
    return float(np.sum(-0.5 * z**2 - np.log(sigma) - 0.5 * np.log(2 * np.pi)))


def test_the_wrapper_logs_each_actions_log_density():
    env = RecordBehaviorLogProb(gym.make("Pendulum-v1", max_episode_steps=5), gaussian_logp)
    obs, info = env.reset(seed=0)
    assert np.isnan(info["behavior_logp"])
    for _ in range(5):
        a = np.array([0.3], np.float32)
        expect = gaussian_logp(obs, a)
        obs, _, _, _, info = env.step(a)
        assert info["behavior_logp"] == pytest.approx(expect)
    with pytest.raises(ValueError, match="log_prob must be a callable"):
        RecordBehaviorLogProb(env, log_prob=3.0)


def collect(path, monkeypatch, record_logp=True, episodes=3, horizon=6):
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(path))
    env = gym.make("Pendulum-v1", max_episode_steps=horizon)
    if record_logp:
        env = RecordBehaviorLogProb(env, gaussian_logp, key="logp_b")
    env = minari.DataCollector(env, record_infos=record_logp, data_format="arrow")
    rng = np.random.default_rng(0)
    logged = []
    obs, _ = env.reset(seed=0)
    for _ in range(episodes):
        done, lp = False, []
        while not done:
            a = (-0.5 * obs[:1] + 0.5 * rng.normal(size=1)).astype(np.float32)
            lp.append(gaussian_logp(obs, a))
            obs, _, term, trunc, _ = env.step(a)
            done = term or trunc
        logged.append(lp)
        obs, _ = env.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # minari's "no author/description" notes
        ds = env.create_dataset("biris/pendulum-test-v0", algorithm_name="gaussian")
    return ds, np.array(logged)


def test_minari_dataset_with_logged_densities(tmp_path, monkeypatch):
    ds, logged = collect(tmp_path, monkeypatch)
    data = from_minari(ds, behavior_logp_key="logp_b")
    assert isinstance(data, Episodes) and data.observations.shape == (3, 6, 3)
    np.testing.assert_array_equal(data.lengths, [6, 6, 6])
    np.testing.assert_allclose(data.behavior_logp, logged, rtol=1e-5)
    ep = next(ds.iterate_episodes([1]))
    np.testing.assert_array_equal(data.observations[1], ep.observations[:6])
    np.testing.assert_allclose(data.rewards[1], ep.rewards, rtol=1e-6)
    # by id, from the local store; one episode
    one = from_minari("biris/pendulum-test-v0", behavior_logp_key="logp_b", episode_indices=[2])
    np.testing.assert_allclose(one.behavior_logp[0], logged[2], rtol=1e-5)


def test_minari_dataset_without_the_key_says_what_to_do(tmp_path, monkeypatch):
    ds, _ = collect(tmp_path, monkeypatch, record_logp=False)
    with pytest.raises(ValueError) as err:
        from_minari(ds, behavior_logp_key="logp_b")
    msg = str(err.value)
    assert "'biris/pendulum-test-v0'" in msg and "'logp_b'" in msg and "(it holds: none)" in msg
    assert "RecordBehaviorLogProb" in msg and "record_infos=True" in msg
    assert "biris does not build one" in msg
