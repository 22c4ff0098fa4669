"""Uniform replay: a ring buffer of transitions, each with its behaviour log-density."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from biris._checks import check_int
from biris._rng_state import rng_state, set_rng_state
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
        """Bytes held by the storage arrays (allocated for the full capacity)."""
        fields = (self.obs, self.next_obs, self.action, self.reward, self.terminated)
        return sum(a.nbytes for a in fields) + self.behavior_logp.nbytes

    def add(self, obs, action, reward, next_obs, terminated, behavior_logp) -> int:
        """Store one transition, over the oldest once the buffer is full.

        Args:
          obs: the observation the action was taken in.
          action: the action.
          reward: the reward.
          next_obs: the next observation.
          terminated: whether the episode ended in a terminal state (not a truncation).
          behavior_logp: ``log pi_hat(a|s)`` of the action, when it was taken.

        Returns:
          The slot it went to.
        """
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
        """The transitions at ``indices``, as one batch.

        Args:
          indices: slots, an integer array.

        Returns:
          A ``Transition`` of arrays with a leading axis of ``len(indices)``.
        """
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
        """``(batch, indices, weights)``: indices uniform with replacement, weights all 1.

        Args:
          batch_size: transitions to draw.

        Returns:
          The ``Transition`` batch, its slots and weights of 1 (float32).
        """
        batch_size = self._check_batch(batch_size)
        idx = self.rng.integers(0, self.size, batch_size)
        return self.gather(idx), idx, np.ones(batch_size, np.float32)

    def update_priorities(self, indices, td_errors) -> None:
        """Uniform replay ignores TD errors (kept so both buffers share one interface).

        Args:
          indices: the slots ``sample`` returned.
          td_errors: their TD errors.
        """

    # ---- checkpoints: plain arrays and scalars, no pickle ---------------------------------

    _ARRAYS = ("obs", "next_obs", "action", "reward", "terminated", "behavior_logp")

    def state_dict(self) -> dict:
        """The buffer as arrays (the filled part of the storage) and JSON-able scalars (the
        generator's state among them); ``load_state_dict`` puts it back exactly.

        Returns:
          The state.
        """
        state = {
            "capacity": self.capacity,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "ptr": self.ptr,
            "size": self.size,
            "rng": rng_state(self.rng),
        }
        for name in self._ARRAYS:
            state[name] = getattr(self, name)[: self.size]
        return state

    def load_state_dict(self, state: dict) -> None:
        """Take the contents of a buffer of the same capacity and dimensions (``state_dict``'s).

        Args:
          state: what ``state_dict`` returned.

        Raises:
          ValueError: naming the field if it does not fit (and the buffer unchanged).
        """
        self._check_state(state)
        set_rng_state(self.rng, state["rng"], "the replay buffer's state")
        size = state["size"]
        for name in self._ARRAYS:
            target = getattr(self, name)
            target[:size] = state[name]
            target[size:] = 0
        self.ptr, self.size = state["ptr"], size

    def _check_state(self, state) -> None:
        what = "the replay buffer's state"
        if not isinstance(state, dict):
            raise InputError(f"{what} must be a dict")
        for name in ("capacity", "obs_dim", "act_dim"):
            if state.get(name) != getattr(self, name):
                raise InputError(
                    f"{what}: {name} is {state.get(name)!r}, the buffer's {getattr(self, name)}"
                )
        size, ptr = state.get("size"), state.get("ptr")
        if not (type(size) is int and 0 <= size <= self.capacity):
            raise InputError(
                f"{what}: size must be an integer in [0, {self.capacity}], got {size!r}"
            )
        full = size == self.capacity
        if not (type(ptr) is int and 0 <= ptr < self.capacity and (full or ptr == size)):
            raise InputError(f"{what}: ptr {ptr!r} does not fit size {size}")
        for name in self._ARRAYS:
            value, target = state.get(name), getattr(self, name)
            shape = (size, *target.shape[1:])
            if not (
                isinstance(value, np.ndarray)
                and value.shape == shape
                and value.dtype == target.dtype
            ):
                raise InputError(f"{what}: {name} must be a {target.dtype} array of shape {shape}")
        set_rng_state(np.random.default_rng(), state.get("rng"), what)  # a trial run
