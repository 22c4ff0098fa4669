"""A trained actor saved as data: flax's msgpack of the parameters and a JSON header,
never pickle, so loading a file cannot run code.

The file is a msgpack map of two entries: ``header``, a JSON object (``format``
``"biris-policy"``, ``version``, the run's ``config`` with every field, and its ``seeds``),
and ``actor``, the actor's parameters with a leading seed axis (one actor per seed).
``load_policy`` reads it against that schema before anything is built from it: the header's
keys and types, the format version (a file of a newer biris says so), the config through
``ExperimentConfig.from_dict`` (every field known, typed and in range), the seed list
against the config and the actors, and every array's shape and dtype against the actor the
config builds. ``evaluate_policy`` then checks the task's observation and action sizes, and
runs deterministic test episodes, as ``Trainer.evaluate`` does.
"""

from __future__ import annotations

import dataclasses
import json
import os
import uuid
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from biris._checks import check_int, check_output_file
from biris.agents.config import ExperimentConfig
from biris.errors import InputError

FORMAT = "biris-policy"
"""The format name written in every saved policy; any other file is refused."""
VERSION = 1
"""The format version: a file of another version is refused, not guessed at."""
_HEADER_KEYS = ("format", "version", "config", "seeds")
_ENTRIES = ("header", "actor")


def _path(name: str, path) -> Path:
    if not isinstance(path, str | os.PathLike):
        raise InputError(f"{name} must be a file path (str or os.PathLike), got {path!r}")
    return Path(path)


def _check_seeds(where: str, seeds, n_config: int) -> list[int]:
    """The seed list: distinct integers >= 0, one per seed the config trains."""
    if not isinstance(seeds, list | tuple) or not all(
        isinstance(s, int | np.integer) and not isinstance(s, bool) and s >= 0 for s in seeds
    ):
        raise InputError(f"{where} must be a list of integers >= 0, got {seeds!r}")
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise InputError(f"{where} must be distinct, got {seeds}")
    if len(seeds) != n_config:
        raise InputError(
            f"{where} must list one seed per seed of the config ({n_config}), got "
            f"{len(seeds)}: {seeds}"
        )
    return seeds


def _leaf(tree, *keys):
    for k in keys:
        if not isinstance(tree, dict) or k not in tree:
            return None
        tree = tree[k]
    return tree


def _path_name(path) -> str:
    return "/".join(str(getattr(k, "key", k)) for k in path)


def actor_template(cfg: ExperimentConfig, obs_dim: int, act_dim: int):
    """The shapes and dtypes of one actor of ``cfg``, found by tracing, not by allocating.

    Args:
      cfg: the run's config.
      obs_dim: the observation size.
      act_dim: the action size.

    Returns:
      The actor's parameter pytree with ``jax.ShapeDtypeStruct`` leaves.
    """
    from biris.agents.training import make_agent

    agent = make_agent(cfg, obs_dim, act_dim)
    return jax.eval_shape(agent.init, jax.random.key(0)).actor


def check_actor(where: str, cfg: ExperimentConfig, n_seeds: int, actor) -> tuple[int, int]:
    """Check that ``actor`` is ``n_seeds`` actors of ``cfg`` stacked.

    Args:
      where: names the actor in errors.
      cfg: the run's config (its ``algo`` and ``hidden`` give the layers).
      n_seeds: the seeds the actor must hold, its leaves' leading axis.
      actor: the parameter pytree (numpy float32 leaves).

    Returns:
      ``(obs_dim, act_dim)``, the sizes its input and output layers give. InputError
      naming ``where`` and the array otherwise.
    """
    first = _leaf(actor, "params", "MLP_0", "TorchDense_0", "kernel")
    last = _leaf(actor, "params", "TorchDense_0", "bias")
    kind = f"{n_seeds} {cfg.algo} actor(s) with hidden {list(cfg.hidden)}"
    if not all(isinstance(x, np.ndarray) and x.ndim >= 2 for x in (first, last)):
        raise InputError(f"{where}: the actor is not {kind} (its layers are not there)")
    held = {x.shape[0] for x in jax.tree.leaves(actor) if isinstance(x, np.ndarray) and x.ndim}
    if len(held) == 1 and held != {n_seeds}:
        raise InputError(
            f"{where}: it holds {held.pop()} actor(s) and lists {n_seeds} seed(s); it must "
            "hold one actor per seed"
        )
    obs_dim, act_dim = int(first.shape[1]), int(last.shape[-1])
    if obs_dim < 1 or act_dim < 1:
        raise InputError(f"{where}: the actor is not {kind} (a layer of size 0)")
    want = actor_template(cfg, obs_dim, act_dim)
    try:
        got_leaves, got_def = jax.tree_util.tree_flatten_with_path(actor)
    except TypeError:  # keys of mixed types, which do not sort
        raise InputError(f"{where}: the actor is not {kind} (keys that are not names)") from None
    want_leaves, want_def = jax.tree_util.tree_flatten_with_path(want)
    if got_def != want_def:
        have = sorted(_path_name(p) for p, _ in got_leaves)
        raise InputError(f"{where}: the actor is not {kind}: it holds the arrays {have}")
    for (path, x), (_, ref) in zip(got_leaves, want_leaves):
        shape = (n_seeds, *ref.shape)
        if not isinstance(x, np.ndarray) or x.shape != shape or x.dtype != ref.dtype:
            got = f"{x.dtype}{list(x.shape)}" if isinstance(x, np.ndarray) else type(x).__name__
            raise InputError(
                f"{where}: the actor is not {kind}: {_path_name(path)} is {got}, it must be "
                f"{ref.dtype}{list(shape)}"
            )
    return obs_dim, act_dim


def save_policy(path: str | os.PathLike, cfg: ExperimentConfig, seeds, actor) -> Path:
    """Write the actors atomically (a temporary file beside ``path``, then a rename).

    Args:
      path: the file to write (its folder is made if missing).
      cfg: the run's config (``Trainer.cfg``).
      seeds: the run's seeds, one per actor (``RunResult.seeds``).
      actor: the actors' parameters, a pytree whose leaves have a leading seed axis
        (``Trainer.state.actor``).

    Returns:
      ``path``. InputError, before anything is written, if an argument does not fit the
      others (the file would not load).
    """
    from biris.agents.training import check_config

    path = check_output_file("path", _path("path", path))
    check_config("cfg", cfg)
    cfg = cfg.validate()
    if isinstance(seeds, np.ndarray) and seeds.ndim == 1:
        seeds = seeds.tolist()
    seeds = _check_seeds("seeds", seeds, cfg.seeds)
    arrays = jax.tree.map(np.asarray, jax.device_get(actor))
    check_actor("actor", cfg, len(seeds), arrays)
    header = {
        "format": FORMAT,
        "version": VERSION,
        "config": {**dataclasses.asdict(cfg), "hidden": list(cfg.hidden)},
        "seeds": seeds,
    }
    blob = serialization.msgpack_serialize({"header": json.dumps(header), "actor": arrays})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_policy(path: str | os.PathLike) -> tuple[ExperimentConfig, list[int], dict]:
    """A saved policy, read against its schema before anything is built from it.

    Args:
      path: a file written by ``save_policy`` (``biris train --save-policy``).

    Returns:
      ``(config, seeds, actor)``: the run's validated config, its seeds and the actors'
      parameters (numpy leaves with a leading seed axis, one actor per seed). InputError,
      naming the file and what is wrong, for a missing or unreadable file, one that is not
      a policy file, of another format version, a header without a key or with an unknown
      one, an invalid config, seeds that do not match the config or the actors, or an
      array whose shape or dtype is not the config's actor.
    """
    path = _path("path", path)
    if path.is_dir():
        raise InputError(f"{str(path)!r} is a folder, not a saved policy file")
    if not path.exists():
        raise InputError(f"no saved policy at {str(path)!r}")
    try:
        blob = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read the saved policy {str(path)!r}: {err.strerror}") from None
    if not blob:
        raise InputError(f"{path} is empty (0 bytes), not a biris policy file")
    try:
        data = serialization.msgpack_restore(blob)
    except Exception as err:  # msgpack's errors, or numpy's on a bad array entry
        raise InputError(f"{path} is not a biris policy file ({type(err).__name__})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path} is not a biris policy file (not a map of entries)")
    for key in _ENTRIES:
        if key not in data:
            raise InputError(f"{path} is not a complete biris policy file: it has no {key!r}")
    if set(data) != set(_ENTRIES):
        extra = sorted(map(str, set(data) - set(_ENTRIES)))
        raise InputError(f"{path} has unknown entries {extra}; a policy file holds header, actor")
    try:
        header = json.loads(data["header"]) if isinstance(data["header"], str) else None
    except (ValueError, RecursionError):
        header = None
    if not isinstance(header, dict):
        raise InputError(f"{path} is not a biris policy file (its header is not a JSON object)")
    if header.get("format") != FORMAT:
        raise InputError(f"{path} is not a biris policy file (no {FORMAT!r} header)")
    version = header.get("version")
    if type(version) is int and version > VERSION:
        raise InputError(
            f"{path} was written by a newer biris (policy format version {version}); this "
            f"biris reads version {VERSION}: read it with a biris that knows version {version}"
        )
    if version != VERSION or type(version) is not int:
        raise InputError(
            f"{path} is a policy file of version {version!r}; this biris reads version {VERSION}"
        )
    for key in _HEADER_KEYS:
        if key not in header:
            raise InputError(f"{path}: its header has no {key!r}")
    extra = sorted(set(header) - set(_HEADER_KEYS))
    if extra:
        raise InputError(
            f"{path}: its header has unknown keys {extra}; allowed: {', '.join(_HEADER_KEYS)}"
        )
    cfg = ExperimentConfig.from_dict(header["config"], f"{path}: its config")
    seeds = _check_seeds(f"{path}: the seeds of its header", header["seeds"], cfg.seeds)
    check_actor(str(path), cfg, len(seeds), data["actor"])
    return cfg, seeds, data["actor"]


def evaluate_policy(
    path: str | os.PathLike, episodes: int = 10, env: str | None = None, seed: int = 0
) -> np.ndarray:
    """Test returns of the saved actors, each acting deterministically.

    Args:
      path: a file written by ``save_policy``.
      episodes: test episodes per saved actor, an integer >= 1.
      env: the task to test on (default: the one it was trained on); its observation and
        action sizes must be the actor's.
      seed: the seed of the episodes' starts, an integer >= 0.

    Returns:
      Returns of shape ``(n_seeds, episodes)``. An actor whose weights are not all finite
      (its seed diverged in training) gets NaN, not episodes; InputError if every one is.
    """
    from biris.agents.envs import make_env, task_spec
    from biris.agents.training import make_agent

    episodes = check_int("episodes", episodes, minimum=1)
    seed = check_int("seed", seed, minimum=0)
    if env is not None and (not isinstance(env, str) or not env):
        raise InputError(f"env must be a Gymnasium task id (a str) or None, got {env!r}")
    cfg, seeds, actor = load_policy(path)
    env_id = cfg.env if env is None else env
    spec = task_spec(env_id)
    obs_dim, act_dim = check_actor(str(path), cfg, len(seeds), actor)
    if (obs_dim, act_dim) != (spec.obs_dim, spec.act_dim):
        raise InputError(
            f"the saved actor does not fit {env_id!r}: it takes observations of size {obs_dim} "
            f"and gives actions of size {act_dim}, {env_id!r} has {spec.obs_dim} and "
            f"{spec.act_dim} (it was trained on {cfg.env!r})"
        )
    finite = [
        all(np.isfinite(x[i]).all() for x in jax.tree.leaves(actor)) for i in range(len(seeds))
    ]
    if not any(finite):
        raise InputError(
            f"{path}: every saved actor holds NaN or infinite weights (its training diverged): "
            "there is no policy to evaluate"
        )
    agent = make_agent(cfg, spec.obs_dim, spec.act_dim)
    template = agent.init(jax.random.key(0))
    greedy = jax.jit(lambda a, obs: agent.greedy(template.replace(actor=a), obs))
    out = np.zeros((len(seeds), episodes))
    starts = np.random.SeedSequence(seed).generate_state(episodes)
    for i in range(len(seeds)):
        if not finite[i]:
            out[i] = np.nan
            continue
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
