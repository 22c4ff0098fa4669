"""Logged data as the padded ``(n, T)`` arrays the estimators of ``biris.ope`` take.

Importance sampling needs, for every stored step, the behaviour log-density
``log pi_hat(a_t|s_t)`` of the action actually taken. ``Episodes`` holds a batch of
episodes of unequal length padded to the longest (padding is 0; ``lengths`` says where
each episode ends, so pass ``lengths=episodes.lengths`` to the estimators):

- ``from_episodes(list)``: episodes as mappings (or objects) with ``observations``,
  ``actions``, ``rewards`` and the behaviour log-density;
- ``from_buffer(buffer)``: the episodes of a ``biris.buffers`` replay buffer;
- ``from_minari(dataset, behavior_logp_key=...)``: a Minari dataset (``pip install -e
  '.[minari]'``) whose step infos hold the log-density under the key the user names.

``RecordBehaviorLogProb`` is a Gymnasium wrapper that puts that log-density into each
step's info at collection, so that a ``minari.DataCollector`` records it. Data without it
cannot be reweighted: either log it when collecting, or fit a behaviour model pi_hat to
the data's (s, a) pairs (behaviour cloning) and compute it; biris does not build one.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from biris._checks import check_array, check_callable, check_int, check_real
from biris.errors import InputError

DEFAULT_KEY = "behavior_logp"
"""The info key under which ``log pi_hat(a_t|s_t)`` is recorded and read: ``"behavior_logp"``."""
_BUFFER_FIELDS = (
    "capacity",
    "ptr",
    "obs",
    "next_obs",
    "action",
    "reward",
    "terminated",
    "behavior_logp",
    "__len__",
)

_WAYS_OUT = (
    "Either log it at collection (wrap the env in biris.data.RecordBehaviorLogProb, which "
    "puts log pi_hat(a|s) into each step's info; with minari.DataCollector pass "
    "record_infos=True), or fit a behaviour model pi_hat to the data's (s, a) pairs "
    "(behaviour cloning) and compute log pi_hat(a|s) with it: biris does not build one."
)


@dataclass(frozen=True)
class Episodes:
    """``n`` episodes padded to the longest, ``T`` steps (padding holds 0).

    ``observations[i, t]`` is the state the action ``actions[i, t]`` was taken in (an
    episode's final next state is not kept); ``behavior_logp[i, t] = log pi_hat(a_t|s_t)``.
    """

    observations: np.ndarray
    """(n, T, *obs_shape)"""
    actions: np.ndarray
    """(n, T, *act_shape)"""
    rewards: np.ndarray
    """(n, T) float32"""
    behavior_logp: np.ndarray
    """(n, T) float32"""
    lengths: np.ndarray
    """(n,) int64: the steps of each episode"""

    @property
    def mask(self) -> np.ndarray:
        """(n, T) bool: True on the stored steps, False on the padding."""
        return np.arange(self.rewards.shape[1])[None, :] < self.lengths[:, None]

    def __len__(self) -> int:
        return len(self.lengths)

    def log_prob(self, fn: Callable) -> np.ndarray:
        """``log pi(a_t|s_t)`` of a target policy on every stored step, 0 on the padding.

        Args:
          fn: ``fn(observations, actions) -> log-densities`` on the valid steps flattened,
            ``(N, *obs_shape)`` and ``(N, *act_shape)``, returning ``(N,)``.

        Returns:
          The log-densities, shape ``(n, T)``: the ``target_logp`` of ``biris.ope``.
        """
        check_callable("fn", fn, "(observations, actions) -> log-densities")
        mask = self.mask
        values = check_array("fn's result", fn(self.observations[mask], self.actions[mask]))
        values = values.astype(np.float32)
        if values.shape != (int(mask.sum()),):
            raise InputError(
                f"fn must return one log-density per stored step ({int(mask.sum())}), got "
                f"shape {tuple(values.shape)}"
            )
        out = np.zeros(mask.shape, np.float32)
        out[mask] = values
        return out

    def split(self, fraction: float = 0.5, *, seed: int = 0) -> tuple[Episodes, Episodes]:
        """Two disjoint parts of the episodes, shuffled by ``seed``.

        For example a buffer to train on and a held-out one to judge with.

        Args:
          fraction: the share of the episodes in the first part.
          seed: seed of the shuffle.

        Returns:
          ``(first, second)``.
        """
        check_real("fraction", fraction, low=0.0, high=1.0, low_open=True, high_open=True)
        check_int("seed", seed, minimum=0)
        n = len(self)
        k = int(round(fraction * n))
        if not 0 < k < n:
            raise InputError(f"{n} episodes cannot be split into two non-empty parts at {fraction}")
        order = np.random.default_rng(seed).permutation(n)
        return self.select(np.sort(order[:k])), self.select(np.sort(order[k:]))

    def select(self, indices) -> Episodes:
        """The episodes at ``indices``, padded to their own longest.

        Args:
          indices: episode indices.

        Returns:
          The ``Episodes``.
        """
        idx = check_array("indices", indices, kinds="iu", what="a list of episode indices")
        n = len(self)
        if idx.ndim != 1 or (idx.size and not (0 <= idx.min() and idx.max() < n)):
            raise InputError(
                f"indices must be a 1-D list of episode indices in [0, {n}), got "
                f"{idx.tolist() if idx.size <= 10 else f'shape {idx.shape}'}"
            )
        idx = idx.astype(np.int64)
        horizon = int(self.lengths[idx].max()) if idx.size else 0
        return Episodes(
            self.observations[idx, :horizon],
            self.actions[idx, :horizon],
            self.rewards[idx, :horizon],
            self.behavior_logp[idx, :horizon],
            self.lengths[idx],
        )


def _field(episode, name: str):
    if isinstance(episode, Mapping):
        if name not in episode:
            return None
        return episode[name]
    return getattr(episode, name, None)


def _missing_key(where: str, key: str, present) -> InputError:
    have = ", ".join(map(repr, sorted(map(str, present)))) or "none"
    return InputError(
        f"{where} has no behaviour log-density under {key!r} (it holds: {have}). BIRIS and "
        f"importance sampling need log pi_hat(a|s) of every stored action. {_WAYS_OUT}"
    )


def _pad(rows: list[np.ndarray], horizon: int, dtype) -> np.ndarray:
    out = np.zeros((len(rows), horizon, *rows[0].shape[1:]), dtype)
    for i, row in enumerate(rows):
        out[i, : len(row)] = row
    return out


def from_episodes(episodes: Sequence, *, behavior_logp_key: str = DEFAULT_KEY) -> Episodes:
    """Padded arrays from a list of episodes of unequal length.

    Args:
      episodes: each a mapping (or an object with attributes) holding ``observations``
        (``T`` or ``T + 1`` entries: a final next state is dropped), ``actions`` (``T``),
        ``rewards`` (``T``) and ``behavior_logp_key`` (``T`` log-densities, or ``T + 1`` when
        the first is a reset's placeholder, as in infos recorded at reset).
      behavior_logp_key: the name of the behaviour log-densities in each episode.

    Returns:
      ``Episodes``: ``observations``, ``actions``, ``rewards``, ``behavior_logp`` padded to
      the longest episode, and ``lengths``.
    """
    allowed = (
        "a list of episodes, each a mapping or an object with observations, actions, rewards "
        "and the behaviour log-density"
    )
    if isinstance(episodes, str | bytes | Mapping) or not isinstance(episodes, Iterable):
        raise InputError(f"episodes must be {allowed}, got {type(episodes).__name__}")
    if not isinstance(behavior_logp_key, str):
        raise InputError(f"behavior_logp_key must be a str, got {behavior_logp_key!r}")
    episodes = list(episodes)
    if not episodes:
        raise InputError("episodes must hold at least one episode")
    obs_rows, act_rows, rew_rows, logp_rows = [], [], [], []
    for i, ep in enumerate(episodes):
        if isinstance(ep, str | bytes | numbers.Number) or ep is None:
            raise InputError(f"episodes[{i}] must be a mapping or an object, got {ep!r}")
        got = {n: _field(ep, n) for n in ("observations", "actions", "rewards")}
        for name, value in got.items():
            if value is None:
                raise InputError(f"episode {i} has no {name!r}")
        logp = _field(ep, behavior_logp_key)
        if logp is None:
            present = ep.keys() if isinstance(ep, Mapping) else getattr(ep, "__dict__", {}).keys()
            raise _missing_key(f"episode {i}", behavior_logp_key, present)
        numbers_of = "an array of numbers, one entry per step"
        arrays = {
            name: check_array(f"episode {i}: {name}", value, kinds="biuf", what=numbers_of)
            for name, value in {**got, behavior_logp_key: logp}.items()
        }
        for name, value in arrays.items():
            if value.ndim == 0:
                raise InputError(f"episode {i}: {name} must be {numbers_of}, got a scalar")
        actions, obs = arrays["actions"], arrays["observations"]
        rewards = arrays["rewards"].astype(np.float32).reshape(-1)
        logp = arrays[behavior_logp_key].astype(np.float32).reshape(-1)
        horizon = len(actions)
        if horizon == 0:
            raise InputError(f"episode {i} has no steps")
        if len(rewards) != horizon:
            raise InputError(
                f"episode {i}: rewards must have one entry per action ({horizon}), got "
                f"{len(rewards)}"
            )
        if len(obs) not in (horizon, horizon + 1):
            raise InputError(
                f"episode {i}: observations must have {horizon} or {horizon + 1} entries "
                f"(one per action, or with the final next state), got {len(obs)}"
            )
        if len(logp) == horizon + 1:  # the reset's placeholder first
            logp = logp[1:]
        if len(logp) != horizon:
            raise InputError(
                f"episode {i}: {behavior_logp_key!r} must have one entry per action "
                f"({horizon}), got {len(logp)}"
            )
        if not np.isfinite(logp).all() or not np.isfinite(rewards).all():
            what = behavior_logp_key if not np.isfinite(logp).all() else "rewards"
            raise InputError(f"episode {i}: {what!r} has non-finite entries")
        obs_rows.append(obs[:horizon])
        act_rows.append(actions)
        rew_rows.append(rewards)
        logp_rows.append(logp)
    for name, rows in (("observations", obs_rows), ("actions", act_rows)):
        shapes = {r.shape[1:] for r in rows}
        if len(shapes) > 1:
            raise InputError(f"{name} must have one shape per step in every episode, got {shapes}")
    lengths = np.array([len(r) for r in rew_rows], np.int64)
    horizon = int(lengths.max())
    return Episodes(
        _pad(obs_rows, horizon, np.result_type(*obs_rows)),
        _pad(act_rows, horizon, np.result_type(*act_rows)),
        _pad(rew_rows, horizon, np.float32),
        _pad(logp_rows, horizon, np.float32),
        lengths,
    )


def from_buffer(buffer, *, keep_partial: bool = False) -> Episodes:
    """The episodes stored in a ``biris.buffers`` replay buffer, oldest first.

    The buffer stores transitions, not episodes: a new episode starts after a terminal
    transition or where a transition's ``next_obs`` is not the next one's ``obs`` (a reset:
    exact with continuous observations). Unless ``keep_partial``, the first episode of a
    full buffer (its start may have been overwritten) and the last one, unless it ended
    in a terminal state (it may be unfinished), are left out.

    Args:
      buffer: a ``ReplayBuffer`` or ``PrioritizedReplayBuffer`` of one seed.
      keep_partial: keep those first and last episodes.

    Returns:
      ``Episodes``: padded arrays with ``lengths``, ready for ``biris.ope``.
    """
    if not all(hasattr(buffer, a) for a in _BUFFER_FIELDS):
        raise InputError(
            "buffer must be a biris.buffers ReplayBuffer or PrioritizedReplayBuffer, got "
            f"{type(buffer).__name__}"
        )
    if not isinstance(keep_partial, bool):
        raise InputError(f"keep_partial must be True or False, got {keep_partial!r}")
    size = len(buffer)
    if size == 0:
        raise InputError("the buffer is empty")
    wrapped = size == buffer.capacity and buffer.ptr != 0
    order = (buffer.ptr + np.arange(size)) % buffer.capacity if wrapped else np.arange(size)
    obs, next_obs = buffer.obs[order], buffer.next_obs[order]
    term = buffer.terminated[order] > 0
    ends = term[:-1] | (next_obs[:-1] != obs[1:]).reshape(size - 1, -1).any(axis=1)
    starts = np.concatenate([[0], np.flatnonzero(ends) + 1])
    stops = np.concatenate([starts[1:], [size]])
    keep = np.ones(len(starts), bool)
    if not keep_partial:
        if size == buffer.capacity:
            keep[0] = False
        if not term[-1]:
            keep[-1] = False
    if not keep.any():
        raise InputError(
            f"the buffer holds no complete episode ({len(starts)} partial or unfinished); "
            "pass keep_partial=True to take them as they are"
        )
    episodes = [
        {
            "observations": obs[a:b],
            "actions": buffer.action[order[a:b]],
            "rewards": buffer.reward[order[a:b]],
            DEFAULT_KEY: buffer.behavior_logp[order[a:b]],
        }
        for a, b, k in zip(starts, stops, keep)
        if k
    ]
    return from_episodes(episodes)


def from_minari(dataset, *, behavior_logp_key: str = DEFAULT_KEY, episode_indices=None) -> Episodes:
    """The episodes of a Minari dataset, with ``log pi_hat(a_t|s_t)`` read from each step's info.

    Needs the ``minari`` extra. The dataset must have been collected with
    ``record_infos=True`` and the key in every step's info (``RecordBehaviorLogProb``
    does that).

    Args:
      dataset: a ``minari.MinariDataset`` or a local dataset id.
      behavior_logp_key: the info key of the behaviour log-densities.
      episode_indices: the episodes to read (default: all).

    Returns:
      ``Episodes``, as ``from_episodes`` gives them.
    """
    try:
        import minari
    except ImportError:
        raise InputError(
            "reading Minari datasets needs minari: python -m pip install -e '.[minari]'"
        ) from None
    if not isinstance(behavior_logp_key, str):
        raise InputError(f"behavior_logp_key must be a str, got {behavior_logp_key!r}")
    if isinstance(dataset, str):
        dataset = minari.load_dataset(dataset)
    elif not hasattr(dataset, "iterate_episodes"):
        raise InputError(
            f"dataset must be a minari.MinariDataset or a local dataset id (a str), got "
            f"{type(dataset).__name__}"
        )
    name = getattr(getattr(dataset, "spec", None), "dataset_id", None) or "the dataset"
    episodes = list(dataset.iterate_episodes(episode_indices))
    if not episodes:
        raise InputError(f"dataset {name!r} holds no episodes")
    rows = []
    for ep in episodes:
        infos = ep.infos or {}
        if behavior_logp_key not in infos:
            raise _missing_key(
                f"dataset {name!r} (episode {ep.id}'s step infos)", behavior_logp_key, infos.keys()
            )
        rows.append(
            {
                "observations": ep.observations,
                "actions": ep.actions,
                "rewards": ep.rewards,
                DEFAULT_KEY: infos[behavior_logp_key],
            }
        )
    return from_episodes(rows)


class RecordBehaviorLogProb(gym.Wrapper):
    """Puts ``log pi_hat(a|s)`` of each action into the step's info under ``key``.

    ``log_prob(obs, action) -> float`` is the behaviour policy's log-density of ``action``
    in state ``obs`` (the observation before the step), in the action space the env takes.
    The reset's info gets NaN under the same key (one info structure for every step, as
    ``minari.DataCollector`` wants; ``from_minari`` drops it).
    """

    def __init__(self, env: gym.Env, log_prob: Callable, *, key: str = DEFAULT_KEY):
        if not isinstance(env, gym.Env):
            raise InputError(f"env must be a gymnasium.Env, got {type(env).__name__}")
        check_callable("log_prob", log_prob, "(obs, action) -> float")
        if not isinstance(key, str):
            raise InputError(f"key must be a str (the info key), got {key!r}")
        super().__init__(env)
        self.log_prob, self.key, self._obs = log_prob, key, None

    def reset(self, **kwargs):
        """Reset the env; its info gets NaN under ``key``.

        Args:
          **kwargs: passed to the env's ``reset`` (``seed=``, ``options=``).

        Returns:
          ``(obs, info)``.
        """
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, {**info, self.key: np.float64(np.nan)}

    def step(self, action):
        """Step the env; the info gets ``log_prob(obs, action)`` of the state before the step.

        Args:
          action: the action taken.

        Returns:
          ``(obs, reward, terminated, truncated, info)``, as gymnasium's ``step``.
        """
        if self._obs is None:
            raise ValueError("call reset() before step()")
        logp = np.float64(self.log_prob(self._obs, action))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs = obs
        return obs, reward, terminated, truncated, {**info, self.key: logp}


__all__ = [
    "DEFAULT_KEY",
    "Episodes",
    "RecordBehaviorLogProb",
    "from_buffer",
    "from_episodes",
    "from_minari",
]
