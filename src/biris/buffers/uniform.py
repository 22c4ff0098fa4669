"""Uniform replay: a ring buffer of transitions, each with its behaviour log-density."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from biris._checks import check_int
from biris.errors import InputError


class Transition(NamedTuple):
    """A batch of transitions; every field has a leading batch axis.

    ``terminated`` is 1.0 where the episode ended in a terminal state (no bootstrap);
    time-limit truncation is not termination. ``behavior_logp`` is ``log pi_hat(a|s)`` of
    the stored (normalised, in [-1, 1]) action under the policy that took it.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    behavior_logp: np.ndarray


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


class ReplayBuffer:
    """Ring buffer of ``capacity`` transitions; uniform sampling with its own generator.

    Storage is float32, allocated once (pages are only touched as the buffer fills).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, rng: np.random.Generator):
        self.capacity = check_int("capacity", capacity, minimum=1)
        self.obs_dim = check_int("obs_dim", obs_dim, minimum=1)
        self.act_dim = check_int("act_dim", act_dim, minimum=1)
        self.rng = _check_rng(rng)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.behavior_logp = np.zeros(capacity, np.float32)
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    @property
    def nbytes(self) -> int:
        fields = (self.obs, self.next_obs, self.action, self.reward, self.terminated)
        return sum(a.nbytes for a in fields) + self.behavior_logp.nbytes

    def add(self, obs, action, reward, next_obs, terminated, behavior_logp) -> int:
        """Store one transition; returns the slot it went to."""
        i = self.ptr
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = terminated
        self.behavior_logp[i] = behavior_logp
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

    def gather(self, indices: np.ndarray) -> Transition:
        return Transition(
            self.obs[indices],
            self.action[indices],
            self.reward[indices],
            self.next_obs[indices],
            self.terminated[indices],
            self.behavior_logp[indices],
        )

    def _check_batch(self, batch_size: int) -> int:
        batch_size = check_int("batch_size", batch_size, minimum=1)
        if batch_size > self.size:
            raise InputError(
                f"batch_size must be <= the number of stored transitions ({self.size}), "
                f"got {batch_size}"
            )
        return batch_size

    def sample(self, batch_size: int) -> tuple[Transition, np.ndarray, np.ndarray]:
        """``(batch, indices, weights)``: indices uniform with replacement, weights all 1."""
        batch_size = self._check_batch(batch_size)
        idx = self.rng.integers(0, self.size, batch_size)
        return self.gather(idx), idx, np.ones(batch_size, np.float32)

    def update_priorities(self, indices, td_errors) -> None:
        """Uniform replay ignores TD errors (kept so both buffers share one interface)."""

    # Checkpoints hold only the filled part of the storage.
    _ARRAYS = ("obs", "next_obs", "action", "reward", "terminated", "behavior_logp")

    def __getstate__(self):
        state = self.__dict__.copy()
        for name in self._ARRAYS:
            state[name] = state[name][: self.size].copy()
        return state

    def __setstate__(self, state):
        state = dict(state)
        for name in self._ARRAYS:
            part = state[name]
            full = np.zeros((state["capacity"], *part.shape[1:]), np.float32)
            full[: len(part)] = part
            state[name] = full
        self.__dict__.update(state)
