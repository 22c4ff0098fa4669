"""A trained actor saved as data: flax's msgpack of the parameters and a JSON header,
never pickle, so loading a file cannot run code.

The file is a msgpack map of two entries: ``header``, a JSON object (``format``
``"biris-policy"``, ``version``, the run's ``config`` with every field, its ``seeds`` and,
optionally, ``env``: the record of its env, ``biris.agents.env_source.PolicyEnv``, the task id or
factory path that makes it again, its sizes and action bounds), and ``actor``, the actor's
parameters with a leading seed axis (one actor per seed). ``read_policy`` reads it against
that schema before anything is built from it: the header's keys and types, the format
version (a file of a newer biris says so), the config through ``ExperimentConfig.from_dict``
(every field known, typed and in range), the seed list against the config and the actors,
and every array's shape and dtype against the actor the config builds. ``Policy.load``
reads it into a ``Policy`` that acts and is evaluated (``biris.agents.policy``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from biris._atomic import write_atomically
from biris._checks import check_output_file, check_version
from biris.agents.config import ExperimentConfig, check_config
from biris.errors import InputError

FORMAT = "biris-policy"
"""The format name written in every saved policy; any other file is refused."""
VERSION = 1
"""The format version: a file of another version is refused, not guessed at."""
_HEADER_KEYS = ("format", "version", "config", "seeds")
_OPTIONAL_HEADER_KEYS = ("env",)
_ENV_RECORD = {
    "name": (str,),
    "id": (str, type(None)),
    "factory": (str, type(None)),
    "obs_dim": (int, type(None)),
    "act_dim": (int, type(None)),
    "action_low": (list, type(None)),
    "action_high": (list, type(None)),
}
"""The fields of a header's env record (``PolicyEnv``) and the JSON types each takes."""
_ENTRIES = ("header", "actor")


def _check_env_record(record, where: str = "env") -> dict:
    """An env record (``PolicyEnv.to_json()``): a table of the fields of ``_ENV_RECORD``,
    each of its type, sizes >= 1 and bounds of ``act_dim`` finite numbers; InputError
    naming ``where`` and the field otherwise."""
    if not isinstance(record, dict) or "name" not in record:
        raise InputError(f"{where} must be a table with a 'name', got {record!r}")
    extra = sorted(map(str, set(record) - set(_ENV_RECORD)))
    if extra:
        raise InputError(f"{where} has unknown fields {extra}; allowed: {', '.join(_ENV_RECORD)}")
    for key, kinds in _ENV_RECORD.items():
        value = record.get(key)
        if not isinstance(value, kinds) or isinstance(value, bool):
            allowed = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
            raise InputError(f"{where}: {key} must be {allowed}, got {value!r}")
    for key in ("obs_dim", "act_dim"):
        if record.get(key) is not None and record[key] < 1:
            raise InputError(f"{where}: {key} must be >= 1, got {record[key]}")
    for key in ("action_low", "action_high"):
        bound = record.get(key)
        if bound is None:
            continue
        n = record.get("act_dim")
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in bound) or (
            n is not None and len(bound) != n
        ):
            raise InputError(f"{where}: {key} must be a list of act_dim numbers, got {bound!r}")
    return record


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
    from biris.agents.factory import make_agent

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


def save_policy(
    path: str | os.PathLike, cfg: ExperimentConfig, seeds, actor, *, env: dict | None = None
) -> Path:
    """Write the actors atomically (a temporary file beside ``path``, then a rename).

    Args:
      path: the file to write (its folder is made if missing).
      cfg: the run's config (``Trainer.cfg``).
      seeds: the run's seeds, one per actor (``RunResult.seeds``).
      actor: the actors' parameters, a pytree whose leaves have a leading seed axis
        (``Trainer.state.actor``).
      env: the record of the env the actors were trained on, ``PolicyEnv.to_json()``
        (default: the task ``cfg.env``, its sizes and bounds left to be read from it).

    Returns:
      ``path``. InputError, before anything is written, if an argument does not fit the
      others (the file would not load).
    """
    path = check_output_file("path", _path("path", path))
    check_config("cfg", cfg)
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
        "env": {"name": cfg.env, "id": cfg.env} if env is None else _check_env_record(env),
    }
    blob = serialization.msgpack_serialize({"header": json.dumps(header), "actor": arrays})
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda f: f.write(blob))
    return path


def load_policy(path: str | os.PathLike) -> tuple[ExperimentConfig, list[int], dict]:
    """A saved policy, read against its schema (``read_policy`` without the env record).

    Args:
      path: a file written by ``save_policy`` (``biris train --save-policy``).

    Returns:
      ``(config, seeds, actor)``, as ``read_policy`` gives them.
    """
    cfg, seeds, actor, _ = read_policy(path)
    return cfg, seeds, actor


def read_policy(path: str | os.PathLike) -> tuple[ExperimentConfig, list[int], dict, dict | None]:
    """A saved policy, read against its schema before anything is built from it.

    Args:
      path: a file written by ``save_policy`` (``biris train --save-policy``).

    Returns:
      ``(config, seeds, actor, env)``: the run's validated config, its seeds, the actors'
      parameters (numpy leaves with a leading seed axis, one actor per seed) and the env
      record of the header (``PolicyEnv.to_json()``; None in a file without one). InputError,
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
    check_version(
        str(path),
        version,
        VERSION,
        "policy file",
        f": read it with a biris that knows version {version}",
        "",
    )
    for key in _HEADER_KEYS:
        if key not in header:
            raise InputError(f"{path}: its header has no {key!r}")
    allowed = (*_HEADER_KEYS, *_OPTIONAL_HEADER_KEYS)
    extra = sorted(set(header) - set(allowed))
    if extra:
        raise InputError(
            f"{path}: its header has unknown keys {extra}; allowed: {', '.join(allowed)}"
        )
    cfg = ExperimentConfig.from_dict(header["config"], f"{path}: its config")
    seeds = _check_seeds(f"{path}: the seeds of its header", header["seeds"], cfg.seeds)
    check_actor(str(path), cfg, len(seeds), data["actor"])
    env = header.get("env")
    if env is not None:
        env = _check_env_record(env, f"{path}: the env record of its header")
    return cfg, seeds, data["actor"], env
