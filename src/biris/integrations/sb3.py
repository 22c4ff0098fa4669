"""Stable-Baselines3 with biris: the reuse-error callback, a replay buffer that stores the
behaviour log-density, and SAC and TD3 with BIRIS (Sec. 4.3).

Install: ``pip install torch==2.13.0`` (the CPU wheel) first, then ``pip install -e
'.[sb3]'``. Tested with stable-baselines3 2.9.x and torch 2.13.

- ``ReuseErrorCallback(env_fn, every=N)``: every ``N`` calls (environment steps of the
  vectorised env) logs the actor-critic reuse error of ``biris.diagnostics`` and its parts
  (``reuse/error``, ``reuse/ci_low``, ``reuse/q_buffer``, ...) to the model's logger, so
  to its CSV and TensorBoard, as rows of their own at that timestep. Works for SB3's own
  SAC, TD3 and DDPG (any off-policy model with a ``critic`` and a ``replay_buffer``).
- ``BehaviorLogProbReplayBuffer``: SB3's ``ReplayBuffer`` plus ``behavior_logp``, the
  behaviour log-density ``log pi_hat(a|s)`` of each stored (scaled) action, taken when the
  action was chosen.
- ``SACBIRIS`` / ``TD3BIRIS``: SB3's SAC and TD3 with ``biris_alpha * L_BR`` added to the
  actor loss, with the options of ``biris train`` (``biris_beta``, ``biris_clip``,
  ``biris_space`` for SAC, ``biris_sigma`` for TD3). ``biris_alpha = 0`` gives exactly SB3's
  numbers at the same seed.

How they hook in. SB3 has no hook for the actor loss nor for the density of a sampled
action, so:

- the agents override ``_sample_action`` (``OffPolicyAlgorithm``'s, SB3 2.9.x) to compute
  ``log pi_hat`` of the action just chosen (no random draw: the numbers do not change)
  and hand it to the buffer, and ``_setup_model`` to register the penalty;
- the penalty enters through a torch *optimizer step pre-hook* on the actor's optimizer:
  before each actor step, ``alpha * L_BR`` of the batch the step's loss was computed on is
  back-propagated into the gradients SB3's actor loss left, so the step is that of
  ``L_actor + alpha * L_BR``. SB3's ``train/actor_loss`` is its own loss, without the
  term; ``train/biris_penalty`` is the mean L_BR of the updates;
- the buffer overrides ``_get_samples`` (``ReplayBuffer``'s, SB3 2.9.x) to remember the
  batch and its ``behavior_logp``, replaying numpy's global random state to read the same
  env indices SB3 drew.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np

try:
    import torch as th
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
except ImportError:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "biris.integrations.sb3 needs the sb3 extra: python -m pip install torch==2.13.0 "
        "(the CPU wheel) first, then python -m pip install -e '.[sb3]'"
    ) from None

from biris._checks import check_int, check_real
from biris.diagnostics import (
    SCALARS,
    ReuseErrorEstimate,
    actor_critic_reuse_error,
    warn_if_signs_differ,
)
from biris.errors import InputError
from biris.integrations.torch_forms import (
    gaussian_log_density,
    sac_biris_log_densities,
    sac_log_ratio,
    state_biris_penalty,
    tanh_gaussian_log_prob,
    uniform_log_density,
)

BIRIS_SPACES = ("action", "pre-tanh")


class BehaviorLogProbReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` that also stores ``behavior_logp[pos, env] = log pi_hat(a|s)``
    of each stored action (in SB3's scaled action space, [-1, 1]^d).

    ``add`` takes the log-densities from ``pending_behavior_logp`` (one per env; the BIRIS
    agents set it when they choose the action) or else from each env's step info under
    ``info_key`` (e.g. an env wrapped in ``biris.data.RecordBehaviorLogProb``); with
    neither it raises. After ``sample``, ``last_sample`` and ``last_behavior_logp`` (a
    tensor, (batch,)) hold the batch. Overrides ``_get_samples`` (SB3 2.9.x).
    """

    def __init__(self, *args, info_key: str = "behavior_logp", **kwargs):
        super().__init__(*args, **kwargs)
        self.behavior_logp = np.zeros((self.buffer_size, self.n_envs), np.float32)
        self.info_key = info_key
        self.pending_behavior_logp: np.ndarray | None = None
        self.last_sample = None
        self.last_behavior_logp: th.Tensor | None = None

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        """Store a step of every env, with ``log pi_hat(a|s)`` of its actions.

        The log-densities are the ones the agent set just before (``pending_behavior_logp``),
        or else read from each info under ``info_key``.

        Args:
          obs: observations, as SB3's ``ReplayBuffer.add`` takes them.
          next_obs: next observations.
          action: actions.
          reward: rewards.
          done: episode ends.
          infos: one info dict per env.
        """
        logp = self.pending_behavior_logp
        if logp is None:
            if not all(self.info_key in info for info in infos):
                raise InputError(
                    "BehaviorLogProbReplayBuffer needs log pi_hat(a|s) of every stored action: "
                    f"use SACBIRIS/TD3BIRIS (they set it), or put it in each step's info under "
                    f"{self.info_key!r} (biris.data.RecordBehaviorLogProb does)"
                )
            logp = [info[self.info_key] for info in infos]
        self.behavior_logp[self.pos] = np.asarray(logp, np.float32).reshape(self.n_envs)
        self.pending_behavior_logp = None
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds, env=None):
        # SB3 draws the env indices from numpy's global generator first: draw them again
        rng = np.random  # noqa: NPY002 (SB3's own generator)
        before = rng.get_state()
        samples = super()._get_samples(batch_inds, env)
        after = rng.get_state()
        rng.set_state(before)
        env_indices = rng.randint(0, high=self.n_envs, size=(len(batch_inds),))
        rng.set_state(after)
        self.last_sample = samples
        self.last_behavior_logp = self.to_torch(self.behavior_logp[batch_inds, env_indices])
        return samples


class _BirisAgent:
    """What SACBIRIS and TD3BIRIS share: the behaviour log-density at collection and the
    penalty's optimizer hook."""

    biris_alpha: float

    def _check_biris_kwargs(self, kwargs: dict) -> None:
        if kwargs.get("use_sde"):
            raise InputError("BIRIS agents do not support use_sde=True (gSDE changes pi_hat)")
        cls = kwargs.setdefault("replay_buffer_class", BehaviorLogProbReplayBuffer)
        if not (isinstance(cls, type) and issubclass(cls, BehaviorLogProbReplayBuffer)):
            raise InputError(
                "replay_buffer_class must be BehaviorLogProbReplayBuffer or a subclass "
                f"(BIRIS needs the stored log pi_hat), got {cls!r}"
            )

    def _setup_model(self) -> None:
        super()._setup_model()
        self._biris_penalties: list[float] = []
        if self.biris_alpha > 0:
            self.actor.optimizer.register_step_pre_hook(self._add_biris_gradient)

    def _add_biris_gradient(self, optimizer, args, kwargs) -> None:
        buf = self.replay_buffer
        with th.enable_grad():
            penalty = self.biris_penalty(buf.last_sample, buf.last_behavior_logp)
            (self.biris_alpha * penalty).backward()
        self._biris_penalties.append(float(penalty.detach()))

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        warmup = self.num_timesteps < learning_starts  # (use_sde is refused)
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if warmup:
            act_dim = int(np.prod(self.action_space.shape))
            logp = np.full(n_envs, uniform_log_density(act_dim), np.float32)
        else:
            with th.no_grad():
                obs = self.policy.obs_to_tensor(self._last_obs)[0]
                a = th.as_tensor(buffer_action, dtype=th.float32, device=self.device)
                logp = self._behavior_logp(obs, a.reshape(n_envs, -1)).cpu().numpy()
        self.replay_buffer.pending_behavior_logp = logp
        return action, buffer_action

    def train(self, *args, **kwargs) -> None:
        self._biris_penalties = []
        super().train(*args, **kwargs)
        if self._biris_penalties:
            self.logger.record("train/biris_penalty", float(np.mean(self._biris_penalties)))


class SACBIRIS(_BirisAgent, SAC):
    """SB3's SAC with BIRIS: ``L_actor + biris_alpha * L_BR``, ``L_BR = mean_B |pi(a|s) /
    pi_hat(a|s) - 1|`` over the batch's *stored* actions, the ratio being ``sac_log_ratio``
    (``log pi_hat`` clipped to ``[biris_beta, 0]`` unless ``biris_clip=False``), with both
    densities on the box (``biris_space="action"``, the paper's formula) or of
    ``u = atanh(a)`` (``"pre-tanh"``), as ``biris train`` does. ``log pi_hat`` is that of
    SB3's squashed Gaussian at the stored action (the uniform density in the warm-up).

    Every other argument is SAC's. Overrides ``_setup_model``, ``_sample_action`` and
    ``train`` (each calls SB3's; tested with stable-baselines3 2.9.x); ``action_noise``
    and ``use_sde`` are refused (they change pi_hat).
    """

    def __init__(
        self,
        policy,
        env,
        *args,
        biris_alpha: float = 0.05,
        biris_beta: float = -1.0,
        biris_clip: bool = True,
        biris_space: Literal["action", "pre-tanh"] = "action",
        **kwargs,
    ):
        self.biris_alpha = check_real("biris_alpha", biris_alpha, low=0.0)
        self.biris_beta = check_real("biris_beta", biris_beta, high=0.0)
        self.biris_clip = bool(biris_clip)
        if biris_space not in BIRIS_SPACES:
            raise InputError(
                f"biris_space must be one of 'action', 'pre-tanh', got {biris_space!r}"
            )
        self.biris_space = biris_space
        if kwargs.get("action_noise") is not None:
            raise InputError("SACBIRIS does not support action_noise (it changes pi_hat)")
        self._check_biris_kwargs(kwargs)
        super().__init__(policy, env, *args, **kwargs)

    def _behavior_logp(self, obs, action):
        mean, log_std, _ = self.actor.get_action_dist_params(obs)
        return tanh_gaussian_log_prob(mean, log_std, action)

    def biris_penalty(self, samples, behavior_logp) -> th.Tensor:
        """``L_BR`` (eq. (20) of the paper) of a batch under the current actor.

        Differentiable in the actor's parameters.

        Args:
          samples: SB3's ``ReplayBufferSamples``.
          behavior_logp: their stored ``log pi_hat(a|s)``.

        Returns:
          The penalty, a scalar tensor.
        """
        mean, log_std, _ = self.actor.get_action_dist_params(samples.observations)
        log_pi, log_pi_hat = sac_biris_log_densities(
            mean, log_std, samples.actions, behavior_logp, self.biris_space
        )
        log_ratio = sac_log_ratio(log_pi, log_pi_hat, beta=self.biris_beta, clip=self.biris_clip)
        return state_biris_penalty(log_ratio)


class TD3BIRIS(_BirisAgent, TD3):
    """SB3's TD3 with BIRIS: ``L_actor + biris_alpha * L_BR`` at each (delayed) actor step,
    the ratio ``N(a; mu(s), sigma^2 I) / N(a; mu_hat(s), sigma^2 I)`` of the stored action
    with ``sigma = biris_sigma`` (1: the paper's formula; the exploration noise's sigma:
    the true density), as ``biris train`` does. Exploration is SB3's: pass
    ``action_noise=NormalActionNoise(...)``. In the warm-up the stored density is the
    uniform one (SB3 also adds the action noise to warm-up actions; that is not counted).

    Every other argument is TD3's. Overrides ``_setup_model``, ``_sample_action`` and
    ``train`` (each calls SB3's; tested with stable-baselines3 2.9.x).
    """

    def __init__(
        self, policy, env, *args, biris_alpha: float = 0.05, biris_sigma: float = 1.0, **kwargs
    ):
        self.biris_alpha = check_real("biris_alpha", biris_alpha, low=0.0)
        self.biris_sigma = check_real("biris_sigma", biris_sigma, low=0.0, low_open=True)
        self._check_biris_kwargs(kwargs)
        super().__init__(policy, env, *args, **kwargs)

    def _behavior_logp(self, obs, action):
        return gaussian_log_density(action, self.actor(obs), self.biris_sigma)

    def biris_penalty(self, samples, behavior_logp) -> th.Tensor:
        """``L_BR`` (eq. (20) of the paper) of a batch under the current actor (see the class).

        Args:
          samples: SB3's ``ReplayBufferSamples``.
          behavior_logp: their stored ``log pi_hat(a|s)``, the Gaussian density of the
            exploration noise around the actor that chose them.

        Returns:
          The penalty, a scalar tensor.
        """
        log_pi = gaussian_log_density(
            samples.actions, self.actor(samples.observations), self.biris_sigma
        )
        return state_biris_penalty(log_pi - behavior_logp)


class ReuseErrorCallback(BaseCallback):
    """Logs the actor-critic reuse error (Sec. 4.3) of an SB3 off-policy model.

    Every ``every`` calls (steps of the vectorised env), and at the end of training:
    ``episodes`` deterministic test episodes in fresh envs from ``env_fn()`` (reset seeds
    ``seed + episodes * k + j`` at the k-th evaluation), and ``Q(s, pi(s))`` over up to
    ``max_states`` evenly spaced states of the model's replay buffer, with the critics
    combined by ``q`` (``"mean"`` as ``biris train``, ``"min"``, or ``"first"``).

    Each evaluation is one row of the model's logger (CSV, stdout, TensorBoard) at the
    current timestep, with ``time/total_timesteps`` in it: ``reuse/error``,
    ``reuse/ci_low``, ``reuse/ci_high``, ``reuse/q_buffer``, ``reuse/mc_return``,
    ``reuse/q_init``, ``reuse/error_init`` and ``reuse/test_return``
    (``biris.diagnostics.SCALARS``, the names ``biris train --tensorboard`` writes). What
    SB3 recorded since its last dump (``train/*``, ``rollout/*``) is left for SB3's own
    next row. The first time ``reuse/error`` and ``reuse/error_init`` disagree in sign it
    warns (``ReuseErrorSignWarning``): read ``reuse/error_init`` then. ``history`` holds
    ``(timestep, ReuseErrorEstimate)`` pairs. Works for SAC, TD3 and DDPG, with or without
    BIRIS.

    Args:
      env_fn: makes a fresh test env.
      every: evaluate every this many calls (steps of the vectorised env).
      episodes: test episodes per evaluation (at least 2 for a CI).
      max_states: buffer states Q is averaged over, evenly spaced.
      q: how the twin critics are combined.
      confidence: the CI's level (None: no CI, logged as NaN).
      seed: the first reset seed and the bootstrap's seed.
      verbose: SB3's verbosity.
    """

    def __init__(
        self,
        env_fn: Callable,
        *,
        every: int = 10_000,
        episodes: int = 10,
        max_states: int = 1000,
        q: Literal["mean", "min", "first"] = "mean",
        confidence: float | None = 0.95,
        seed: int = 0,
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if not callable(env_fn):
            raise InputError(f"env_fn must make a test env (a callable), got {env_fn!r}")
        if q not in ("mean", "min", "first"):
            raise InputError(f"q must be one of 'mean', 'min', 'first', got {q!r}")
        self.env_fn, self.q = env_fn, q
        self.every = check_int("every", every, minimum=1)
        self.episodes = check_int("episodes", episodes, minimum=2 if confidence else 1)
        self.max_states = check_int("max_states", max_states, minimum=1)
        self.confidence, self.seed = confidence, check_int("seed", seed, minimum=0)
        self.history: list[tuple[int, ReuseErrorEstimate]] = []
        self._warned = False

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1][0] != self.num_timesteps:
            self.evaluate()

    def _buffer_states(self) -> np.ndarray:
        rb = self.model.replay_buffer
        if isinstance(rb.observations, dict):
            raise InputError("ReuseErrorCallback supports Box observations, not Dict ones")
        size = rb.size()
        if size == 0:
            raise InputError("the replay buffer is empty: nothing to take Q over")
        return rb.observations[:size].reshape(-1, *rb.obs_shape)

    def _q(self, obs, actions) -> np.ndarray:
        model = self.model
        with th.no_grad():
            o = model.policy.obs_to_tensor(obs)[0]
            a = th.as_tensor(np.asarray(actions), dtype=th.float32, device=model.device)
            qs = th.cat(model.critic(o, a), dim=1)
            q = {
                "mean": lambda: qs.mean(1),
                "min": lambda: qs.min(1).values,
                "first": lambda: qs[:, 0],
            }[self.q]()
        return q.cpu().numpy()

    def _policy(self, obs) -> np.ndarray:
        actions, _ = self.model.predict(obs, deterministic=True)
        return self.model.policy.scale_action(actions)  # the critic's action space, [-1, 1]

    def _dump(self, values: dict[str, float]) -> None:
        """Write ``values`` as a row of their own at the current timestep, with
        ``time/total_timesteps`` as SB3's rows have it (not in TensorBoard, as SB3 does).
        What the model recorded since SB3's last dump (``train/*``, ``rollout/*``) stays
        pending for SB3's own next row: the logger's pending values (its ``name_to_*``
        tables, SB3 2.9.x) are set aside and put back."""
        log = self.logger
        tables = (log.name_to_value, log.name_to_count, log.name_to_excluded)
        pending = [dict(t) for t in tables]
        for t in tables:
            t.clear()
        for key, value in values.items():
            log.record(key, value)
        log.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        log.dump(self.num_timesteps)
        for t, saved in zip(tables, pending):
            t.update(saved)

    def evaluate(self) -> ReuseErrorEstimate:
        """Compute, log and return the reuse error now.

        Returns:
          The ``ReuseErrorEstimate``.
        """
        k = len(self.history)
        est = actor_critic_reuse_error(
            self._policy,
            self._q,
            self._buffer_states(),
            self.env_fn,
            episodes=self.episodes,
            gamma=self.model.gamma,
            reset_seeds=[self.seed + self.episodes * k + j for j in range(self.episodes)],
            to_env=self.model.policy.unscale_action,
            max_states=self.max_states,
            confidence=self.confidence,
            seed=self.seed,
        )
        self._dump({name: getattr(est, field) for name, field in SCALARS.items()})
        if not self._warned:
            where = f"ReuseErrorCallback at timestep {self.num_timesteps}"
            self._warned = warn_if_signs_differ(est.reuse_error, est.reuse_error_init, where)
        self.history.append((self.num_timesteps, est))
        return est


__all__ = [
    "BehaviorLogProbReplayBuffer",
    "ReuseErrorCallback",
    "SACBIRIS",
    "TD3BIRIS",
]
