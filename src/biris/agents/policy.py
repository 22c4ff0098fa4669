"""A trained actor as an object: act on observations, save, load, and evaluate with the
names and return shapes of Stable-Baselines3's ``evaluate_policy``.

- ``Policy``: the actors of one run (one per seed, or the one of a chosen seed), its
  config and a record of its env (``PolicyEnv``). ``act(obs)`` maps one observation (or
  a batch) to the env's action (or a batch of them); ``save`` / ``Policy.load`` go through
  ``biris.agents.saved_policy``'s file (msgpack and a JSON header, never pickle).
- ``evaluate_policy(policy, env, n_eval_episodes, deterministic, return_episode_rewards)``:
  test episodes on an env, a registered task id or a factory (``"module:factory"`` too),
  made by ``biris.agents.env_source.make_env_from``.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

import numpy as np

from biris._checks import check_int
from biris.agents.config import ExperimentConfig

# the env's record and how to make the env again (also what the Trainer takes from here)
from biris.agents.env_source import PolicyEnv, env_label, make_env_from
from biris.errors import InputError


def _actor_programs(agent_cfg: ExperimentConfig, obs_dim: int, act_dim: int):
    """(state template, greedy, explore) of one seed's actor, compiled."""
    from biris.agents.common import fast_compile

    return _compiled(agent_cfg.agent_key(), obs_dim, act_dim, fast_compile())


@functools.cache
def _compiled(agent_cfg: ExperimentConfig, obs_dim: int, act_dim: int, fast: bool):
    import jax

    from biris.agents.common import jit
    from biris.agents.factory import make_agent

    agent = make_agent(agent_cfg, obs_dim, act_dim)
    template = agent.init(jax.random.key(0))
    greedy = jit(lambda actor, obs: agent.greedy(template.replace(actor=actor), obs))
    explore = jit(lambda actor, obs, key: agent.explore(template.replace(actor=actor), obs, key)[0])
    return template, greedy, explore


class Policy:
    """The trained actors of a run: one per seed (``seeds``), each SAC's or TD3's
    deterministic policy, mapping observations to the env's actions.

    ``Trainer.policy()`` and ``RunResult.policy`` give one; ``Policy.load(path)`` reads a
    file that ``save`` (or ``biris train --save-policy``) wrote. ``act`` and
    ``evaluate_policy`` on a policy of several seeds: ``act`` needs one seed
    (``for_seed(s)``); ``evaluate_policy`` tests each seed's actor.

    Args:
      config: the run's ``ExperimentConfig`` (it says the algorithm and network sizes).
      seeds: the seeds, one per actor.
      actor: the actors' parameters, a pytree of arrays with a leading seed axis.
      env: what the run's env was (``PolicyEnv``); by default the task ``config.env``.
    """

    def __init__(
        self, config: ExperimentConfig, seeds, actor, env: PolicyEnv | None = None
    ) -> None:
        import jax

        if not isinstance(config, ExperimentConfig):
            raise InputError(f"config must be an ExperimentConfig, got {type(config).__name__}")
        self.config = config
        self.seeds = [int(s) for s in seeds]
        self.actor = jax.tree.map(np.array, jax.device_get(actor))  # copies, on the host
        sizes = {np.shape(x)[0] if np.ndim(x) else None for x in jax.tree.leaves(self.actor)}
        if sizes != {len(self.seeds)}:
            raise InputError(
                f"actor must have a leading seed axis of {len(self.seeds)} (the seeds "
                f"{self.seeds}), got leading sizes {sorted(sizes, key=str)}"
            )
        self.env = PolicyEnv(name=config.env, id=config.env) if env is None else env
        self._key = jax.random.key(0)

    def __repr__(self) -> str:
        return f"Policy({self.config.name} on {self.env.name!r}, seeds {self.seeds})"

    # ---- files -------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy to ``path`` (atomically; the folders are made).

        Args:
          path: the file to write (``.msgpack`` by convention).

        Returns:
          The path written.
        """
        from biris.agents.saved_policy import save_policy

        return save_policy(path, self.config, self.seeds, self.actor, env=self.env.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike, seed: int | None = None) -> Policy:
        """The policy saved in ``path`` (refused with the reason if damaged or foreign).

        Args:
          path: a file written by ``Policy.save`` or ``biris train --save-policy``.
          seed: keep only this seed's actor (None: every seed the file holds).

        Returns:
          The ``Policy``.
        """
        from biris.agents.saved_policy import read_policy

        cfg, seeds, actor, record = read_policy(path)
        env = PolicyEnv(name=cfg.env, id=cfg.env) if record is None else PolicyEnv.from_json(record)
        policy = cls(cfg, seeds, actor, env=env)
        return policy if seed is None else policy.for_seed(seed)

    def finite_seeds(self) -> list[int]:
        """The seeds whose actor's weights are all finite (a diverged run's are NaN).

        Returns:
          Those of ``seeds``, in order.
        """
        import jax

        leaves = jax.tree.leaves(self.actor)
        return [s for i, s in enumerate(self.seeds) if all(np.isfinite(x[i]).all() for x in leaves)]

    def for_seed(self, seed: int) -> Policy:
        """The policy of one of the seeds.

        Args:
          seed: one of ``seeds``.

        Returns:
          A ``Policy`` of that seed's actor alone.
        """
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise InputError(f"seed must be one of {self.seeds}, got {seed!r}")
        if int(seed) not in self.seeds:
            raise InputError(f"seed must be one of {self.seeds}, got {seed}")
        import jax

        i = self.seeds.index(int(seed))
        one = jax.tree.map(lambda x: x[i : i + 1], self.actor)
        config = dataclasses.replace(self.config, seeds=1, seed=int(seed))  # its own run
        return Policy(config, [int(seed)], one, env=self.env)

    # ---- acting ------------------------------------------------------------------------

    def _dims(self) -> tuple[int, int, np.ndarray, np.ndarray]:
        """(obs_dim, act_dim, low, high) of the env, from the record or else its task."""
        e = self.env
        if None in (e.obs_dim, e.act_dim, e.action_low, e.action_high):
            if e.source() is None:
                raise InputError(
                    f"the policy of {e.name!r} records neither its env's sizes nor a way to "
                    "make the env"
                )
            env, _ = make_env_from(e.source())
            try:
                from biris.agents.envs import env_spec

                spec = env_spec(env, e.name)
            finally:
                env.close()
            self.env = dataclasses.replace(
                e,
                obs_dim=spec.obs_dim,
                act_dim=spec.act_dim,
                action_low=tuple(float(x) for x in spec.low),
                action_high=tuple(float(x) for x in spec.high),
            )
            e = self.env
        return e.obs_dim, e.act_dim, np.asarray(e.action_low), np.asarray(e.action_high)

    def _one(self, what: str):
        if len(self.seeds) != 1:
            raise InputError(
                f"{what} needs the actor of one seed, and this policy holds seeds "
                f"{self.seeds}: take one with policy.for_seed(seed) (or Policy.load(path, "
                "seed=...))"
            )
        if not hasattr(self, "_params"):
            import jax
            import jax.numpy as jnp

            self._params = jax.tree.map(lambda x: jnp.asarray(x[0]), self.actor)
        return self._params

    def _programs(self, obs_dim: int, act_dim: int):
        return _actor_programs(self.config, obs_dim, act_dim)

    def _unit_action(self, obs: np.ndarray, deterministic: bool, key=None) -> np.ndarray:
        """The actor's action in [-1, 1]^act_dim for a batch of float32 observations."""
        obs_dim, act_dim, _, _ = self._dims()
        _, greedy, explore = self._programs(obs_dim, act_dim)
        params = self._one("act")
        if deterministic:
            return np.asarray(greedy(params, obs))
        if key is None:
            import jax

            self._key, key = jax.random.split(self._key)
        return np.asarray(explore(params, obs, key))

    def act(self, obs, deterministic: bool = True, *, key=None) -> np.ndarray:
        """The env's action for one observation, or a batch of them.

        Args:
          obs: one observation, shape (obs_dim,), or a batch, (B, obs_dim).
          deterministic: the greedy action (SAC: tanh of the mean; TD3: the actor's
            output); False samples the behaviour action (SAC's tanh-Gaussian, TD3's
            Gaussian exploration noise).
          key: with ``deterministic=False``, the JAX key of the draw (default: the
            policy's own key stream, seeded 0).

        Returns:
          The action in the env's bounds, shape (act_dim,) for one observation, (B,
          act_dim) for a batch (float64).
        """
        if not isinstance(deterministic, bool):
            raise InputError(f"deterministic must be True or False, got {deterministic!r}")
        self._one("act")
        obs_dim, _, low, high = self._dims()
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != obs_dim:
            raise InputError(
                f"obs must have shape ({obs_dim},) or (batch, {obs_dim}), got {list(x.shape)}"
            )
        single = x.ndim == 1
        unit = self._unit_action(x[None] if single else x, deterministic, key)
        action = low + (unit.astype(np.float64) + 1.0) * 0.5 * (high - low)
        return action[0] if single else action


def _check_fits(policy: Policy, spec, name: str) -> None:
    """InputError unless the env of ``spec`` has the policy's observation and action sizes."""
    from biris.agents.saved_policy import check_actor

    obs_dim, act_dim = check_actor(repr(policy), policy.config, len(policy.seeds), policy.actor)
    if (obs_dim, act_dim) != (spec.obs_dim, spec.act_dim):
        raise InputError(
            f"the saved actor does not fit {name!r}: it takes observations of size {obs_dim} "
            f"and gives actions of size {act_dim}, {name!r} has {spec.obs_dim} and "
            f"{spec.act_dim} (it was trained on {policy.env.name!r})"
        )


def _env_to_test(policy: Policy, env):
    """``(env, name, owned)`` to test ``policy`` on: ``env`` itself (not owned: the caller
    closes it), or the env it makes or (None) the one the policy records (owned: closed
    after the test)."""
    import gymnasium as gym

    if env is None:
        if policy.env.source() is None:
            raise InputError(
                f"the policy of {policy.env.name!r} records no env to make again (a factory "
                "defined in __main__, a lambda, or wrappers): pass env"
            )
        e, _ = make_env_from(policy.env.source())
        return e, policy.env.name, True
    if isinstance(env, gym.Env):
        return env, env_label(env), False
    return (*make_env_from(env), True)


def _unit_actor(policy: Policy, spec, deterministic: bool, keys: list):
    """``act(obs batch of one) -> action in [-1, 1]`` of a one-seed policy; sampled actions
    draw from ``keys[0]``, which it advances."""
    import jax

    _, greedy, explore = policy._programs(spec.obs_dim, spec.act_dim)
    params = policy._one("evaluate_policy")

    def act(x):
        if deterministic:
            return np.asarray(greedy(params, x))[0]
        keys[0], k = jax.random.split(keys[0])
        return np.asarray(explore(params, x, k))[0]

    return act


def _episode(e, spec, act, start: int | None) -> tuple[float, int]:
    """One test episode from ``e.reset(seed=start)``: its return and its length."""
    obs, _ = e.reset(seed=start)
    total, length, done = 0.0, 0, False
    while not done:
        unit = act(np.asarray(obs, np.float32)[None])
        obs, r, term, trunc, _ = e.step(spec.to_env(unit))
        total += float(r)
        length += 1
        done = term or trunc
    return total, length


def evaluate_policy(
    policy,
    env=None,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    return_episode_rewards: bool = False,
    *,
    seed: int | None = 0,
):
    """Test episodes of a policy, with the names, order and returns of Stable-Baselines3's
    ``evaluate_policy``.

    Each seed's actor plays ``n_eval_episodes`` episodes, the same starts for every seed
    (episode j starts from ``reset(seed=s_j)``, the ``s_j`` drawn from ``seed``).

    Args:
      policy: a ``Policy``, or the path of a saved one.
      env: a ``gymnasium.Env`` (reset by this function; not closed), a registered task
        id, a dotted path ``"module:factory"``, or a factory ``() -> gymnasium.Env``.
        None: the env the policy records (its factory, else its task id).
      n_eval_episodes: episodes per seed.
      deterministic: greedy actions (True) or sampled behaviour actions.
      return_episode_rewards: return every episode's return and length instead of the
        mean and std.
      seed: seed of the episodes' starts and, with ``deterministic=False``, of the action
        draws (None: the env's own resets, unseeded).

    Returns:
      ``(mean, std)`` of the episode returns over every episode of every seed (floats);
      with ``return_episode_rewards``, ``(episode_rewards, episode_lengths)``: lists of
      ``len(policy.seeds) * n_eval_episodes`` floats and ints, seed by seed. A seed whose
      weights are not all finite (it diverged in training) plays no episode: its returns
      are NaN and its lengths 0, and the mean and std leave it out. InputError if every
      seed is so.
    """
    import jax

    from biris.agents.envs import env_spec

    n_eval_episodes = check_int("n_eval_episodes", n_eval_episodes, minimum=1)
    for name, flag in (
        ("deterministic", deterministic),
        ("return_episode_rewards", return_episode_rewards),
    ):
        if not isinstance(flag, bool):
            raise InputError(f"{name} must be True or False, got {flag!r}")
    if seed is not None:
        seed = check_int("seed", seed, minimum=0)
    if isinstance(policy, str | os.PathLike):
        policy = Policy.load(policy)
    if not isinstance(policy, Policy):
        raise InputError(f"policy must be a Policy or a saved policy's path, got {policy!r}")
    e, name, owned = _env_to_test(policy, env)
    try:
        spec = env_spec(e, name)
        _check_fits(policy, spec, name)
        starts = (
            [None] * n_eval_episodes
            if seed is None
            else [int(s) for s in np.random.SeedSequence(seed).generate_state(n_eval_episodes)]
        )
        keys = [jax.random.key(0 if seed is None else seed)]  # one stream over every seed
        finite = policy.finite_seeds()
        if not finite:
            raise InputError(
                f"every actor of {policy!r} holds NaN or infinite weights (its training "
                "diverged): there is no policy to evaluate"
            )
        rewards, lengths = [], []
        for s in policy.seeds:
            if s not in finite:  # a diverged seed: NaN returns, no episodes played
                rewards += [float("nan")] * n_eval_episodes
                lengths += [0] * n_eval_episodes
                continue
            one = policy.for_seed(s) if len(policy.seeds) > 1 else policy
            act = _unit_actor(one, spec, deterministic, keys)
            for start in starts:
                total, length = _episode(e, spec, act, start)
                rewards.append(total)
                lengths.append(length)
    finally:
        if owned:
            e.close()
    if return_episode_rewards:
        return rewards, lengths
    return float(np.nanmean(rewards)), float(np.nanstd(rewards))
