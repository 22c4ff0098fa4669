"""Shared fixtures of the gridworld tests: random policies and real-env samples."""

from __future__ import annotations

import numpy as np
import pytest

from biris.gridworld import build_mdp, sample_visit_counts_env


def shortest_path_actions(mdp) -> np.ndarray:
    """(S,) an action on a shortest path to the goal from every state (table BFS)."""
    dist = np.full(mdp.n_states + 1, np.inf)
    dist[mdp.n_states] = 0.0
    for _ in range(4 * mdp.n_states):
        nxt = dist[mdp.next_state] + 1.0
        nxt[~mdp.enters_goal & (mdp.next_state == mdp.n_states)] = np.inf  # lava
        new = np.minimum(dist[:-1], nxt.min(axis=1))
        if np.array_equal(new, dist[:-1]):
            break
        dist[:-1] = new
    return np.argmin(dist[mdp.next_state], axis=1)


def random_table_policy(mdp, seed: int, greedy: tuple = (0.3, 0.7)) -> np.ndarray:
    """A random (S, 7) policy, different in every state: a shortest-path action with a
    probability drawn uniformly from ``greedy``, plus a random Dirichlet mixture over all
    actions (so real-env episodes stay short enough for Monte Carlo)."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(*greedy, size=mdp.n_states)
    pi = rng.dirichlet(np.ones(mdp.n_actions), size=mdp.n_states) * (1.0 - w)[:, None]
    pi[np.arange(mdp.n_states), shortest_path_actions(mdp)] += w
    return pi


# Real-env Monte-Carlo samples, shared by several test modules (the real env is slow):
# task -> (episodes, greedy range of the sampled policy). The 5x5 policy is weak (about
# 77% reach the goal, the rest is truncated), the Random-6x6 one strong but short. On
# DistShift1 (not EmptyEnv: start read from the real env) about 65% reach the goal and
# most of the rest end in lava.
MC_TASKS = {
    "MiniGrid-Empty-5x5-v0": (500, (0.0, 0.2)),
    "MiniGrid-Empty-Random-6x6-v0": (2000, (0.15, 0.5)),
    "MiniGrid-DistShift1-v0": (1000, (0.3, 0.7)),
}


@pytest.fixture(scope="session")
def real_env_samples():
    """``{task: (mdp, pi, pi_hat, VisitCounts of the real env under pi)}``."""
    out = {}
    for i, (task, (m, greedy)) in enumerate(MC_TASKS.items()):
        mdp = build_mdp(task)
        pi = random_table_policy(mdp, seed=100 + i, greedy=greedy)
        pi_hat = random_table_policy(mdp, seed=200 + i, greedy=(0.0, 0.3))
        out[task] = (mdp, pi, pi_hat, sample_visit_counts_env(task, pi, m, seed=7 + i))
    return out
