"""Checkpoint files that hold data only: reading one can never run code.

A checkpoint is one ``.npz`` archive (``CHECKPOINT_FILE``): the arrays, each a member, and
a JSON header member (``meta.npy``, UTF-8 bytes) with the scalars, lists, RNG states and
the format's name and version. It is read with ``numpy.load(allow_pickle=False)`` and
``json.loads``, neither of which runs code; a pickle, or anything else that is not such an
archive, is refused with a ``ValueError``. Being one file, it is replaced atomically:
written under a temporary name beside it, then renamed over the old one, so that a reader
(a resumed run, a job on another node) sees the old checkpoint or the new one, never half.

The archive's format (``pack``/``unpack``, ``read``/``write``) is ``biris.agents.npz_format``.

What a ``Trainer``'s checkpoint holds is ``TRAINER_ENTRIES``: ``trainer_state`` gathers
it, ``trainer_config`` checks it and reads its config, and ``load_trainer_state`` checks
every entry against the trainer built from that config before it takes any.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import uuid
from pathlib import Path

import numpy as np

from biris._atomic import write_atomically
from biris._locations import filesystem, is_uri, join, remove
from biris._rng_state import rng_state, set_rng_state
from biris.agents.config import ExperimentConfig
from biris.agents.npz_format import read, write
from biris.agents.result import EVAL_FIELDS
from biris.errors import InputError

CHECKPOINT_FILE = "checkpoint.npz"
"""The file of a run's checkpoint inside its folder: ``checkpoint.npz``."""


class CheckpointDir:
    """The folder of one run's checkpoint (``CHECKPOINT_FILE`` in it): a local folder, or
    a URI of any filesystem pyarrow or fsspec knows (``s3://bucket/ckpt/job``)."""

    def __init__(self, where: str | os.PathLike):
        if not isinstance(where, str | os.PathLike):
            raise InputError(
                f"checkpoint_dir must be a folder path or a URI (str or os.PathLike), got "
                f"{type(where).__name__}"
            )
        self.where = where
        self.uri = is_uri(where)
        if self.uri:
            self._fs = None
            self.file = join(where, CHECKPOINT_FILE)
        else:
            self.path = Path(where)
            self.file = self.path / CHECKPOINT_FILE

    def __str__(self) -> str:
        return str(self.file)

    @property
    def fs(self):
        """(pyarrow filesystem, the folder's path on it), for a URI."""
        if self._fs is None:
            self._fs = filesystem(self.where)
        return self._fs

    def exists(self) -> bool:
        """Whether the folder holds a checkpoint file.

        Returns:
          True when ``CHECKPOINT_FILE`` is there.
        """
        if not self.uri:
            return self.file.is_file()
        import pyarrow.fs as pafs

        fs, path = self.fs
        return fs.get_file_info(f"{path}/{CHECKPOINT_FILE}").type == pafs.FileType.File

    def save(self, state: dict) -> None:
        """Write the checkpoint atomically.

        A temporary file beside it, then a rename (on an object store, pyarrow's move: a copy
        of the whole object, then a delete), so that a reader sees the previous checkpoint or
        this one, never a part.

        Args:
          state: the state, a dict for ``pack``.
        """
        if self.uri:
            fs, path = self.fs
            fs.create_dir(path, recursive=True)
            tmp = f"{path}/.{CHECKPOINT_FILE}.{uuid.uuid4().hex}.tmp"
            try:
                with fs.open_output_stream(tmp) as f:
                    write(f, state)
                fs.move(tmp, f"{path}/{CHECKPOINT_FILE}")
            except BaseException:
                with contextlib.suppress(Exception):
                    fs.delete_file(tmp)
                raise
            return
        self.path.mkdir(parents=True, exist_ok=True)
        write_atomically(self.file, lambda f: write(f, state))

    def load(self) -> dict:
        """Read the checkpoint.

        Returns:
          The state written by ``write``.

        Raises:
          InputError: when there is no checkpoint, or it is not one of this format.
        """
        if not self.uri and self.path.exists() and not self.path.is_dir():
            raise InputError(f"the checkpoint folder {str(self.path)!r} is a file, not a folder")
        if not self.uri and self.file.is_dir():
            raise InputError(f"{self.file} is a folder, not a checkpoint file")
        if not self.exists():
            raise InputError(self._missing())
        try:
            if self.uri:
                fs, path = self.fs
                with fs.open_input_file(f"{path}/{CHECKPOINT_FILE}") as f:
                    return read(f, str(self.file))
            with open(self.file, "rb") as f:
                return read(f, str(self.file))
        except OSError as err:
            raise InputError(f"cannot read the checkpoint {self.file}: {err}") from None

    def _missing(self) -> str:
        text = f"no checkpoint to resume: {self.file} does not exist"
        if not self.uri and (self.path / "checkpoint.pkl").exists():
            text += " (checkpoint.pkl files of earlier versions are not read: they could run code)"
        return text

    def remove(self) -> None:
        """Delete the folder and everything in it (the job it served is done)."""
        remove(self.where)


# ---- what a Trainer's checkpoint holds ---------------------------------------------------
# JAX and the envs (gymnasium) are imported where a trainer is packed or restored, so
# that reading this module needs neither.

TRAINER_ENTRIES = {
    "config": dict,
    "state": list,
    "keys": np.ndarray,
    "envs": list,
    "buffers": list,
    "warmup_rngs": list,
    "pending": list | None,
    "obs": np.ndarray,
    "episode_return": np.ndarray,
    "stopped": np.ndarray,
    "step": int,
    "updates": int,
    "wall_s": int | float,
    "train_returns": list,
    "eval_steps": list,
    "curves": dict,
    "diverged": list,
}
"""What a trainer's checkpoint holds (``trainer_state``), each entry's type."""


def config_to_json(cfg: ExperimentConfig) -> dict:
    """A config as the JSON of a checkpoint (``ExperimentConfig.from_dict`` reads it back).

    Args:
      cfg: the config.

    Returns:
      Its fields, ``hidden`` as a list.
    """
    return {**dataclasses.asdict(cfg), "hidden": list(cfg.hidden)}


def trainer_state(trainer, wall_s: float) -> dict:
    """A ``Trainer``'s checkpoint: its config, parameters, optimiser states, buffers, every
    RNG, the envs' exact MuJoCo state, the curves, the divergences and ``wall_s``.

    Args:
      trainer: the ``biris.agents.training.Trainer``.
      wall_s: the seconds of training so far.

    Returns:
      The entries of ``TRAINER_ENTRIES``, for ``CheckpointDir.save``.
    """
    import jax

    from biris.agents.envs import snapshot, supports_snapshot

    t = trainer
    curves = {k: (np.stack(v) if v else np.zeros((0, t.cfg.seeds))) for k, v in t.curves.items()}
    return {
        "config": config_to_json(t.cfg),
        "state": [np.asarray(x) for x in jax.tree.leaves(jax.device_get(t.state))],
        "keys": np.asarray(jax.random.key_data(t.keys)),
        # a task without a snapshot restarts its episode on resume (None here)
        "envs": [snapshot(env) if supports_snapshot(env) else None for env in t.envs],
        "buffers": [buf.state_dict() for buf in t.buffers],
        "warmup_rngs": [rng_state(rng) for rng in t.warmup_rngs],
        "pending": None if t.pending is None else [np.asarray(x) for x in t.pending],
        "obs": np.asarray(t.obs),
        "episode_return": np.asarray(t.episode_return, np.float64),
        "stopped": np.asarray(t.stopped, np.bool_),
        "step": t.step,
        "updates": t.updates,
        "wall_s": wall_s,
        "train_returns": t.train_returns,
        "eval_steps": [int(s) for s in t.eval_steps],
        "curves": curves,
        "diverged": t.diverged,
    }


def trainer_config(ck, where) -> ExperimentConfig:
    """The config of a trainer's checkpoint, once its entries are checked: every one of
    ``TRAINER_ENTRIES`` there, of its type, and no other; the per-seed ones one per seed.

    Args:
      ck: the checkpoint's state (``CheckpointDir.load``).
      where: names the checkpoint in errors.

    Returns:
      The config.

    Raises:
      InputError: if the checkpoint is damaged.
    """
    if not isinstance(ck, dict):
        raise InputError(f"{where} is a damaged checkpoint: its state is not a table")
    missing = [k for k in TRAINER_ENTRIES if k not in ck]
    if missing:
        raise InputError(f"{where} is a damaged checkpoint: it lacks {', '.join(missing)}")
    unknown = sorted(set(ck) - set(TRAINER_ENTRIES))
    if unknown:
        raise InputError(f"{where} is a damaged checkpoint: unknown entries {', '.join(unknown)}")
    for key, kind in TRAINER_ENTRIES.items():
        if not isinstance(ck[key], kind) or isinstance(ck[key], bool):  # no entry is a bool
            raise InputError(
                f"{where} is a damaged checkpoint: {key} is a {type(ck[key]).__name__}"
            )
    cfg = ExperimentConfig.from_dict(ck["config"], f"{where}: its config")
    for name in ("keys", "obs", "episode_return", "stopped", "envs", "buffers"):
        x = ck[name]
        held = len(x) if isinstance(x, list) else (x.shape[:1] or (0,))[0]
        if held != cfg.seeds:  # before the trainer of cfg.seeds seeds is built
            raise InputError(
                f"{where}: its config trains {cfg.seeds} seed(s), and its {name} holds "
                f"{held}; it must hold one per seed"
            )
    return cfg


def load_trainer_state(trainer, ck: dict, where) -> None:
    """Put a checkpoint's state into a ``Trainer`` built from its config
    (``trainer_config``): every entry is checked against the trainer's before any is taken.

    Args:
      trainer: the ``biris.agents.training.Trainer``, changed in place.
      ck: the checkpoint's state.
      where: names the checkpoint in errors.

    Raises:
      InputError: if an entry is damaged or does not fit the trainer.
    """
    try:
        _load_trainer_state(trainer, ck)
    except (KeyError, TypeError, IndexError) as err:
        raise InputError(f"{where} is a damaged checkpoint ({type(err).__name__}: {err})") from None
    except ValueError as err:
        raise InputError(f"{where}: {err}") from None


def _check_array(name: str, x, shape, dtype) -> None:
    if not isinstance(x, np.ndarray) or x.shape != tuple(shape) or x.dtype != np.dtype(dtype):
        got = f"{x.dtype}{list(x.shape)}" if isinstance(x, np.ndarray) else type(x).__name__
        raise InputError(
            f"{name} must be a {np.dtype(dtype)} array of shape {list(shape)}, got {got}"
        )


def _checked_entries(t, ck: dict) -> dict:
    """The entries of ``ck`` that are not taken as they are, once each fits trainer ``t``."""
    import jax

    n = t.cfg.seeds
    leaves, treedef = jax.tree.flatten(t.state)
    saved = ck["state"]
    if len(saved) != len(leaves):
        raise InputError(f"its network state has {len(saved)} arrays, this config's {len(leaves)}")
    for i, (x, ref) in enumerate(zip(saved, leaves)):
        _check_array(f"network state array {i}", x, ref.shape, ref.dtype)
    keys = jax.random.key_data(t.keys)
    _check_array("keys", ck["keys"], keys.shape, keys.dtype)
    _check_array("obs", ck["obs"], t.obs.shape, t.obs.dtype)
    _check_array("episode_return", ck["episode_return"], (n,), np.float64)
    _check_array("stopped", ck["stopped"], (n,), np.bool_)
    for name in ("envs", "buffers", "warmup_rngs", "train_returns"):
        if not isinstance(ck[name], list) or len(ck[name]) != n:
            raise InputError(f"{name} must be a list of one per seed ({n})")
    eval_steps = ck["eval_steps"]
    if not (isinstance(eval_steps, list) and all(type(s) is int for s in eval_steps)):
        raise InputError("eval_steps must be a list of steps")
    curves = {}
    for name in EVAL_FIELDS:
        c = ck["curves"][name]
        if not (isinstance(c, np.ndarray) and c.shape == (len(eval_steps), n)):
            raise InputError(f"curve {name} must be an array of shape {(len(eval_steps), n)}")
        curves[name] = list(c)
    pending = ck["pending"]
    if pending is not None:
        _check_array("pending action", pending[0], (n, t.spec.act_dim), np.float32)
        _check_array("pending log-density", pending[1], (n,), np.float32)
        pending = (pending[0], pending[1])
    for name in ("step", "updates"):
        if type(ck[name]) is not int or ck[name] < 0:
            raise InputError(f"{name} must be an integer >= 0")
    if not (isinstance(ck["diverged"], list) and all(isinstance(d, dict) for d in ck["diverged"])):
        raise InputError("diverged must be a list of records")
    wall_s = ck["wall_s"]
    if not (isinstance(wall_s, int | float) and math.isfinite(wall_s) and wall_s >= 0):
        raise InputError(f"wall_s must be a time >= 0, got {wall_s!r}")
    return {"treedef": treedef, "eval_steps": eval_steps, "curves": curves, "pending": pending}


def _load_trainer_state(t, ck: dict) -> None:
    import jax
    import jax.numpy as jnp

    from biris.agents.envs import restore, supports_snapshot

    checked = _checked_entries(t, ck)
    # every check passed: take the state
    t.state = jax.tree.unflatten(checked["treedef"], [jnp.asarray(x) for x in ck["state"]])
    t.keys = jax.random.wrap_key_data(jnp.asarray(ck["keys"]))
    restarted = []
    for i, (env, snap) in enumerate(zip(t.envs, ck["envs"])):
        if snap is None:  # no simulator state: this seed's episode starts afresh
            seed = int(np.random.SeedSequence([t.seeds[i], 3, ck["step"]]).generate_state(1)[0])
            restarted.append((i, env.reset(seed=seed)[0]))
        elif not supports_snapshot(env):
            raise InputError("it holds a MuJoCo state, and this task has none")
        else:
            restore(env, snap)
    for buf, state in zip(t.buffers, ck["buffers"]):
        buf.load_state_dict(state)
    for i, (rng, state) in enumerate(zip(t.warmup_rngs, ck["warmup_rngs"])):
        set_rng_state(rng, state, f"warm-up generator {i}")
    t.obs = ck["obs"]
    t.episode_return = ck["episode_return"]
    for i, obs in restarted:
        t.obs[i], t.episode_return[i] = obs, 0.0
    t.stopped = ck["stopped"]
    t.step, t.updates, t.wall_s = ck["step"], ck["updates"], float(ck["wall_s"])
    t.train_returns = [[float(r) for r in rs] for rs in ck["train_returns"]]
    t.eval_steps, t.curves, t.pending = checked["eval_steps"], checked["curves"], checked["pending"]
    t.diverged = list(ck["diverged"])
