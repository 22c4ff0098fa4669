"""A trained actor saved as data: flax's msgpack of the parameters and a JSON header,
never pickle, so loading a file cannot run code.

The file holds the run's config (which says the algorithm, task and network sizes), its
seeds and one actor per seed. ``evaluate_policy`` rebuilds the agent from the config and
runs deterministic test episodes, as ``Trainer.evaluate`` does.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from biris.agents.config import ExperimentConfig
from biris.errors import InputError

FORMAT = "biris-policy"
"""The format name written in every saved policy; any other file is refused."""
VERSION = 1
"""The format version: a saved policy of another version is refused, not guessed at."""


def save_policy(path: str | os.PathLike, cfg: ExperimentConfig, seeds, actor) -> Path:
    """Write the actors atomically (msgpack of arrays, with the config and seeds).

    Args:
      path: the file.
      cfg: the run's config.
      seeds: the seeds, one per actor.
      actor: a pytree whose leaves have a leading seed axis.

    Returns:
      The path written.
    """
    path = Path(path)
    header = {
        "format": FORMAT,
        "version": VERSION,
        "config": dataclasses.asdict(cfg),
        "seeds": [int(s) for s in seeds],
    }
    blob = serialization.msgpack_serialize(
        {"header": json.dumps(header), "actor": jax.tree.map(np.asarray, jax.device_get(actor))}
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(blob)
    tmp.replace(path)
    return path


def load_policy(path: str | os.PathLike) -> tuple[ExperimentConfig, list[int], dict]:
    """Read a saved policy.

    Args:
      path: the file written by ``save_policy``.

    Returns:
      ``(config, seeds, actor parameters with a leading seed axis)``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no saved policy at {str(path)!r}")
    try:
        data = serialization.msgpack_restore(path.read_bytes())
        header = json.loads(data["header"])
    except Exception as err:  # msgpack or JSON: a damaged or foreign file
        raise InputError(f"{path} is not a biris policy file ({type(err).__name__})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise InputError(f"{path} is not a biris policy file")
    if header.get("version") != VERSION:
        raise InputError(
            f"{path} is a policy file of version {header.get('version')!r}; "
            f"this biris reads version {VERSION}"
        )
    c = header["config"]
    cfg = ExperimentConfig(**{**c, "hidden": tuple(c["hidden"])})
    return cfg, list(header["seeds"]), data["actor"]


def evaluate_policy(
    path: str | os.PathLike, episodes: int = 10, env: str | None = None, seed: int = 0
) -> np.ndarray:
    """Test returns of each saved actor's deterministic action.

    Args:
      path: the file written by ``save_policy``.
      episodes: test episodes per seed.
      env: the task (default: the one it was trained on).
      seed: the seed of the episodes' starts.

    Returns:
      The returns, shape ``(n_seeds, episodes)``.
    """
    from biris._checks import check_int
    from biris.agents.envs import make_env, task_spec
    from biris.agents.training import make_agent

    episodes = check_int("episodes", episodes, minimum=1)
    seed = check_int("seed", seed, minimum=0)
    cfg, seeds, actor = load_policy(path)
    env_id = cfg.env if env is None else env
    spec = task_spec(env_id)
    agent = make_agent(cfg, spec.obs_dim, spec.act_dim)
    template = agent.init(jax.random.key(0))
    want = jax.tree.map(jnp.shape, template.actor)
    got = jax.tree.map(lambda x: jnp.shape(x)[1:], actor)
    if jax.tree.structure(want) != jax.tree.structure(got) or want != got:
        raise InputError(
            f"the saved actor does not fit {env_id!r} (its observation or action "
            f"size differs from {cfg.env!r}'s)"
        )
    greedy = jax.jit(lambda a, obs: agent.greedy(template.replace(actor=a), obs))
    out = np.zeros((len(seeds), episodes))
    starts = np.random.SeedSequence(seed).generate_state(episodes)
    for i in range(len(seeds)):
        params = jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), actor)
        e = make_env(env_id)
        for j in range(episodes):
            obs, _ = e.reset(seed=int(starts[j]))
            done = False
            while not done:
                action = np.asarray(greedy(params, jnp.asarray(obs, jnp.float32)[None]))[0]
                obs, r, term, trunc, _ = e.step(spec.to_env(action))
                out[i, j] += r
                done = term or trunc
        e.close()
    return out
