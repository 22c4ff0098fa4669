"""A trained actor saved as data: flax's msgpack of the parameters and a JSON header,
never pickle, so loading a file cannot run code.

The file holds the run's config (which says the algorithm, task and network sizes), its
seeds, one actor per seed and a record of its env (``biris.agents.policy.PolicyEnv``: the
task id or factory path that makes it again, its sizes and action bounds). ``Policy.load``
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

from biris.agents.config import ExperimentConfig
from biris.errors import InputError

FORMAT = "biris-policy"
VERSION = 1


def save_policy(
    path: str | os.PathLike, cfg: ExperimentConfig, seeds, actor, *, env: dict | None = None
) -> Path:
    """Write the actors (a pytree whose leaves have a leading seed axis) atomically.

    ``env``: the record of the env the actors were trained on, ``PolicyEnv.to_json()``
    (default: the task ``cfg.env``, its sizes and bounds left to be read from it)."""
    path = Path(path)
    header = {
        "format": FORMAT,
        "version": VERSION,
        "config": dataclasses.asdict(cfg),
        "seeds": [int(s) for s in seeds],
        "env": {"name": cfg.env, "id": cfg.env} if env is None else env,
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
    """(config, seeds, actor parameters with a leading seed axis) of a saved policy."""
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
