"""The tables against the real env: every transition, observation and reward."""

from __future__ import annotations

import gymnasium as gym
import minigrid  # noqa: F401
import numpy as np
import pytest
from scipy import stats

from biris.gridworld import SUPPORTED_TASKS, build_mdp


def _agent(u):
    return int(u.agent_pos[0]), int(u.agent_pos[1]), int(u.agent_dir)


# Tasks with a fixed grid and start that are not EmptyEnv: lava, no layout seed.
FIXED_START_TASKS = ("MiniGrid-DistShift1-v0", "MiniGrid-DistShift2-v0")


@pytest.mark.parametrize("task", SUPPORTED_TASKS + FIXED_START_TASKS)
def test_every_transition_and_observation(task):
    """Put the real (wrapped) env in every state at a random step count, take every
    action, and compare position, direction, image, reward and termination (a terminal
    step that does not enter the goal, into lava, pays nothing)."""
    mdp = build_mdp(task)
    rng = np.random.default_rng(0)
    env = gym.make(task)
    env.reset(seed=0)
    u = env.unwrapped
    for s in range(mdp.n_states):
        x, y, d = mdp.cells_dirs[s]
        for a in range(mdp.n_actions):
            k = int(rng.integers(0, mdp.max_steps - 1))  # steps already taken
            u.agent_pos, u.agent_dir, u.step_count = (int(x), int(y)), int(d), k
            obs, r, term, trunc, _ = env.step(a)
            nxt = mdp.next_state[s, a]
            assert term == (nxt == mdp.n_states)
            assert not trunc
            if term:
                want = mdp.goal_reward(k) if mdp.enters_goal[s, a] else 0.0
                assert r == pytest.approx(want, abs=1e-12)
            else:
                assert r == 0 and not mdp.enters_goal[s, a]
                assert _agent(u) == tuple(mdp.cells_dirs[nxt])
                # The image returned by the real step is the table's image of nxt.
                np.testing.assert_array_equal(obs["image"], mdp.obs[nxt])
        # Observation of s itself, through a real no-op step ('done').
        u.agent_pos, u.agent_dir, u.step_count = (int(x), int(y)), int(d), 0
        obs, *_ = env.step(6)
        np.testing.assert_array_equal(obs["image"], mdp.obs[s])
        assert obs["direction"] == d
    env.close()


@pytest.mark.parametrize(
    "task, episodes",
    [("MiniGrid-Empty-Random-5x5-v0", 60), ("MiniGrid-Empty-8x8-v0", 20)],
)
def test_random_rollouts_follow_the_table(task, episodes):
    """Roll the real env from its own resets (no state setting) with uniform actions:
    every observed step, including truncation, is what the table predicts."""
    mdp = build_mdp(task)
    rng = np.random.default_rng(1)
    env = gym.make(task)
    u = env.unwrapped
    truncated = 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        s = mdp.state_of(*_agent(u))
        assert mdp.init_dist[s] > 0
        np.testing.assert_array_equal(obs["image"], mdp.obs[s])
        for t in range(mdp.max_steps):
            a = int(rng.integers(7))
            obs, r, term, trunc, _ = env.step(a)
            nxt = mdp.next_state[s, a]
            assert term == mdp.enters_goal[s, a]
            assert r == pytest.approx(mdp.goal_reward(t) if term else 0.0, abs=1e-12)
            assert trunc == (t == mdp.max_steps - 1)
            if term:
                break
            assert _agent(u) == tuple(mdp.cells_dirs[nxt])
            np.testing.assert_array_equal(obs["image"], mdp.obs[nxt])
            s = nxt
        truncated += trunc and not term
    assert 0 < truncated < episodes  # both endings were exercised
    env.close()


@pytest.mark.parametrize("task", ["MiniGrid-Empty-Random-5x5-v0", "MiniGrid-Empty-Random-6x6-v0"])
def test_random_start_distribution_matches_resets(task):
    """Chi-square of many real resets against ``init_dist`` (uniform over states)."""
    mdp = build_mdp(task)
    env = gym.make(task)
    u = env.unwrapped
    n = 100 * mdp.n_states
    hits = np.zeros(mdp.n_states)
    env.reset(seed=123)
    for _ in range(n):
        env.reset()
        hits[mdp.state_of(*_agent(u))] += 1
    env.close()
    p = stats.chisquare(hits, n * mdp.init_dist).pvalue
    assert p > 1e-3, p


@pytest.mark.parametrize(
    "task", ["MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-16x16-v0", *FIXED_START_TASKS]
)
def test_fixed_start(task):
    mdp = build_mdp(task)
    env = gym.make(task)
    starts, grids = set(), set()
    for seed in [*range(20), 10**6]:  # also seeds beyond the builder's reset check
        env.reset(seed=seed)
        starts.add(_agent(env.unwrapped))
        grids.add(env.unwrapped.grid.encode().tobytes())
    env.reset()  # and an unseeded reset
    starts.add(_agent(env.unwrapped))
    env.close()
    assert starts == {(1, 1, 0)} and grids == {mdp.grid.tobytes()}
    assert mdp.init_dist[mdp.state_of(1, 1, 0)] == 1.0


def test_fixed_seed_four_rooms_follows_the_table():
    """The generic builder on a task with a random layout, fixed by the seed."""
    task = "MiniGrid-FourRooms-v0"
    mdp = build_mdp(task, seed=3, fixed_seed=True)
    assert mdp.init_dist.max() == 1.0 and mdp.enters_goal.sum() >= 1
    rng = np.random.default_rng(2)
    env = gym.make(task)
    u = env.unwrapped
    for _ in range(3):
        obs, _ = env.reset(seed=3)
        np.testing.assert_array_equal(u.grid.encode(), mdp.grid)
        s = mdp.state_of(*_agent(u))
        assert mdp.init_dist[s] == 1.0
        for t in range(mdp.max_steps):
            a = int(rng.choice([0, 1, 2, 2, 3, 5, 6]))
            obs, r, term, trunc, _ = env.step(a)
            assert term == mdp.enters_goal[s, a]
            assert r == pytest.approx(mdp.goal_reward(t) if term else 0.0, abs=1e-12)
            if term:
                break
            s = mdp.next_state[s, a]
            assert _agent(u) == tuple(mdp.cells_dirs[s])
            np.testing.assert_array_equal(obs["image"], mdp.obs[s])
    env.close()
