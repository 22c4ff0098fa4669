"""The host side of a trainer's step, seed by seed: each seed's replay buffer, the uniform
actions of the warm-up, one env step of every seed into its buffer, and a batch of every
seed's buffer for the compiled update (with the priorities back for PER).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from biris.agents.common import Batch
from biris.agents.config import ExperimentConfig
from biris.agents.envs import TaskSpec
from biris.agents.networks import uniform_log_density
from biris.buffers import PrioritizedReplayBuffer, ReplayBuffer


def make_buffer(
    cfg: ExperimentConfig, spec: TaskSpec, rng: np.random.Generator
) -> ReplayBuffer | PrioritizedReplayBuffer:
    """A seed's replay buffer: prioritized for ``cfg.replay == "per"``, else uniform.

    Args:
      cfg: the run's config (the buffer's size and PER's settings).
      spec: the task (observation and action dimensions).
      rng: the buffer's own generator.

    Returns:
      The empty buffer.
    """
    if cfg.replay == "per":
        return PrioritizedReplayBuffer(
            cfg.buffer_size,
            spec.obs_dim,
            spec.act_dim,
            rng,
            alpha=cfg.per_alpha,
            beta=cfg.per_beta,
            eps=cfg.per_eps,
        )
    return ReplayBuffer(cfg.buffer_size, spec.obs_dim, spec.act_dim, rng)


def warmup_actions(rngs: Sequence[np.random.Generator], act_dim: int):
    """The warm-up's actions: uniform on ``[-1, 1]^act_dim``, one from each seed's generator.

    Args:
      rngs: each seed's warm-up generator.
      act_dim: the action dimension.

    Returns:
      ``(actions, log-densities)``: float32 ``(n_seeds, act_dim)`` and ``(n_seeds,)``.
    """
    a = np.stack([r.uniform(-1.0, 1.0, act_dim) for r in rngs])
    return a.astype(np.float32), np.full(len(rngs), uniform_log_density(act_dim))


def step_envs(
    envs,
    buffers,
    obs: np.ndarray,
    action,
    logp,
    *,
    stopped: np.ndarray,
    episode_return: np.ndarray,
    train_returns: list[list[float]],
    to_env: Callable,
) -> np.ndarray:
    """One step of every seed's env, each transition into its seed's buffer; a finished
    episode's return goes into ``train_returns`` and its env is reset.

    Args:
      envs: each seed's training env.
      buffers: each seed's buffer.
      obs: each seed's current observation.
      action: each seed's action in ``[-1, 1]^act_dim``.
      logp: each action's behaviour log-density.
      stopped: whether each seed has stopped (its actions come from NaN weights: its env
        stays put).
      episode_return: each seed's return of its current episode, updated in place.
      train_returns: each seed's returns of its finished episodes, appended to.
      to_env: maps an action to the env's action space.

    Returns:
      The next observations.
    """
    next_obs = np.empty_like(obs)
    for i, (env, buf) in enumerate(zip(envs, buffers)):
        if stopped[i]:
            next_obs[i] = obs[i]
            continue
        o2, r, term, trunc, _ = env.step(to_env(action[i]))
        buf.add(obs[i], action[i], r, o2, float(term), logp[i])
        episode_return[i] += r
        if term or trunc:
            train_returns[i].append(float(episode_return[i]))
            episode_return[i] = 0.0
            o2, _ = env.reset()
        next_obs[i] = o2
    return next_obs


def sample_batch(buffers, cfg: ExperimentConfig, step: int):
    """A batch of ``cfg.batch_size`` transitions from every seed's buffer, stacked; with
    PER, the buffers' ``beta`` annealed to ``per_beta_final`` at the last step first.

    Args:
      buffers: each seed's buffer.
      cfg: the run's config.
      step: the current step.

    Returns:
      ``(batch, samples)``: the ``Batch`` of numpy arrays ``(n_seeds, batch_size, ...)``
      and each buffer's ``(transitions, indices, weights)``.
    """
    if cfg.replay == "per":
        beta = cfg.per_beta + (cfg.per_beta_final - cfg.per_beta) * min(1.0, step / cfg.steps)
        for buf in buffers:
            buf.beta = beta
    samples = [buf.sample(cfg.batch_size) for buf in buffers]
    # numpy arrays straight into the compiled step: jit's own transfer is the cheapest
    batch = Batch(
        *(np.stack([s[0][k] for s in samples]) for k in range(6)),
        weight=np.stack([s[2] for s in samples]),
    )
    return batch, samples


def update_priorities(buffers, samples, td_error, stopped: np.ndarray) -> None:
    """Give each sampled transition of a seed not stopped its TD error as priority.

    Args:
      buffers: each seed's prioritized buffer.
      samples: what ``sample_batch`` drew from each.
      td_error: each seed's TD errors of its sample, ``(n_seeds, batch_size)``.
      stopped: whether each seed has stopped.
    """
    td = np.asarray(td_error)
    for i, (buf, (_, idx, _), td_i) in enumerate(zip(buffers, samples, td)):
        if not stopped[i]:
            buf.update_priorities(idx, td_i)
