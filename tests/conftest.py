"""Opt-in slow tests: ``@pytest.mark.slow`` runs only with ``--runslow`` or ``BIRIS_RUNSLOW=1``."""

import os

import gymnasium as gym
import numpy as np
import pytest


class NaNRewardAfter(gym.Wrapper):
    """A task whose reward turns NaN after ``after`` steps of an env instance: a loss that
    becomes NaN on demand (the trainer's and the sweep's handling of a diverged run)."""

    def __init__(self, env, after=100):
        super().__init__(env)
        self.t, self.after = 0, after

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.t += 1
        return obs, (np.nan if self.t > self.after else r), term, trunc, info


gym.register(
    "BirisTestNaNReward-v0",
    entry_point=lambda **kw: NaNRewardAfter(gym.make("InvertedPendulum-v5").unwrapped),
    max_episode_steps=1000,
)


class NaNRewardForSeed(gym.Wrapper):
    """The same, only in an env instance first reset with ``seed`` (a trainer's env of
    that seed): one seed of a batch whose loss becomes NaN."""

    def __init__(self, env, seed=1, after=100):
        super().__init__(env)
        self.t, self.after, self.seed, self.first_seed = 0, after, seed, None

    def reset(self, *, seed=None, options=None):
        if self.first_seed is None:
            self.first_seed = seed
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.t += 1
        nan = self.first_seed == self.seed and self.t > self.after
        return obs, (np.nan if nan else r), term, trunc, info


gym.register(
    "BirisTestNaNRewardSeed1-v0",
    entry_point=lambda **kw: NaNRewardForSeed(gym.make("InvertedPendulum-v5").unwrapped),
    max_episode_steps=1000,
)


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run the slow tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow") or os.environ.get("BIRIS_RUNSLOW"):
        return
    skip = pytest.mark.skip(reason="opt-in slow test: pass --runslow or set BIRIS_RUNSLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
