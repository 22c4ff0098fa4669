"""Gymnasium tasks: validation, action scaling and exact snapshots for checkpoints."""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from biris._rng_state import rng_state, set_rng_state
from biris.agents.config import PAPER_TASKS
from biris.errors import InputError


@dataclass(frozen=True)
class TaskSpec:
    """A task's id, observation and action dimensions, and action bounds."""

    env_id: str
    obs_dim: int
    act_dim: int
    low: np.ndarray
    high: np.ndarray

    def to_env(self, action: np.ndarray) -> np.ndarray:
        """Map a normalised action in [-1, 1]^d to the task's bounds (Humanoid: +-0.4).

        Args:
          action: the normalised action, shape ``(..., d)``.

        Returns:
          The action in the env's box, float64.
        """
        return self.low + (np.asarray(action, np.float64) + 1.0) * 0.5 * (self.high - self.low)


KNOWN_MODEL_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)
"""MuJoCo warnings about Gymnasium's own model files, dropped: HalfCheetah-v5's XML uses
``settotalmass``, which MuJoCo >= 3.5 deprecates, and MuJoCo's default handler prints that
at every compile and appends it to ``MUJOCO_LOG.TXT`` in the working folder (eleven times a
run: the training env and the test envs)."""


def mujoco_warning(message: str) -> None:
    """MuJoCo's warning handler while biris makes envs.

    Every warning but the known ones goes to stderr (and none to a log file in the working
    folder).

    Args:
      message: MuJoCo's warning.
    """
    if not message.startswith(KNOWN_MODEL_WARNINGS):
        print(f"WARNING (MuJoCo): {message}", file=sys.stderr)


@functools.cache
def _install_mujoco_warning_handler() -> None:
    import mujoco

    if mujoco.get_mju_user_warning() is None:  # a handler of the caller's own stays
        mujoco.set_mju_user_warning(mujoco_warning)


def make_env(env_id: str) -> gym.Env:
    """``gymnasium.make(env_id)``, with MuJoCo's known warnings kept quiet.

    Args:
      env_id: a registered Gymnasium task id.

    Returns:
      The env.

    Raises:
      InputError: for an id Gymnasium does not know.
    """
    if not isinstance(env_id, str) or not env_id:
        raise InputError(
            f"env must be a registered Gymnasium task id (a str) such as "
            f"{', '.join(PAPER_TASKS)}; got {env_id!r}"
        )
    _install_mujoco_warning_handler()
    try:
        return gym.make(env_id)
    except gym.error.Error as err:
        raise InputError(
            f"env must be a registered Gymnasium task id such as {', '.join(PAPER_TASKS)}; "
            f"got {env_id!r} ({err})"
        ) from None


def build_env(env_id: str, env_fn=None, wrappers=()) -> gym.Env:
    """A training or test env: ``env_fn()`` or the registered ``env_id``, then each wrapper.

    Args:
      env_id: a registered Gymnasium task id (used when ``env_fn`` is None).
      env_fn: a factory of one's own env, or None.
      wrappers: callables ``env -> env`` (e.g. gymnasium's), applied in order.

    Returns:
      The env.
    """
    if env_fn is None:
        env = make_env(env_id)
    else:
        if not callable(env_fn):
            raise InputError(f"env_fn must be a callable returning a gymnasium.Env, got {env_fn!r}")
        env = env_fn()
    for wrap in wrappers:
        if not callable(wrap):
            raise InputError(f"wrappers must be callables env -> env, got {wrap!r}")
        env = wrap(env)
    if not isinstance(env, gym.Env):
        raise InputError(f"the env of {env_id!r} must be a gymnasium.Env, got {type(env).__name__}")
    return env


def task_spec(env_id: str) -> TaskSpec:
    """Check the task exists and has Box observation and action spaces with finite bounds.

    Args:
      env_id: a registered Gymnasium task id.

    Returns:
      Its ``TaskSpec``.
    """
    env = make_env(env_id)
    try:
        return env_spec(env, env_id)
    finally:
        env.close()


def env_spec(env: gym.Env, env_id: str) -> TaskSpec:
    """The dimensions and action bounds of ``env``.

    Args:
      env: an env with a 1-D Box observation space and a bounded 1-D Box action space.
      env_id: names it in errors.

    Returns:
      Its ``TaskSpec``.
    """
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(act_space, gym.spaces.Box):
        raise InputError(
            f"env {env_id!r} must have a Box (continuous) action space, "
            f"got {type(act_space).__name__}"
        )
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise InputError(f"env {env_id!r} must have a 1-D Box observation space")
    low, high = act_space.low.astype(np.float64), act_space.high.astype(np.float64)
    if len(act_space.shape) != 1 or not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise InputError(f"env {env_id!r} must have a 1-D action box with finite bounds")
    return TaskSpec(env_id, obs_space.shape[0], act_space.shape[0], low, high)


def _mujoco_data(env):
    data = getattr(env.unwrapped, "data", None)
    if data is None or not hasattr(env.unwrapped, "model"):
        return None
    return data


def supports_snapshot(env) -> bool:
    """Whether ``snapshot`` can save ``env``'s state (a MuJoCo task).

    Args:
      env: the env.

    Returns:
      True for an env with MuJoCo data.
    """
    return _mujoco_data(env) is not None


def _time_limit(env):
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = env.env
    return None


# MjData scalars restored with its arrays (the sleep bookkeeping and the clock); the
# counts of the arena (contacts, constraints) are not: the next mj_step rebuilds the arena
_SCALARS = ("time", "nbody_awake", "ntree_awake", "nv_awake", "nparent_awake")
# arrays never restored from a file: plugin instance pointers
_NOT_RESTORED = ("plugin_data",)


def _array_fields(data) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(data):
        if name.startswith("_") or name in _NOT_RESTORED:
            continue
        try:
            value = getattr(data, name)
        except Exception:  # an attribute MuJoCo cannot give for this model
            continue
        if isinstance(value, np.ndarray) and value.flags.writeable:
            out[name] = value
    return out


def snapshot(env) -> dict:
    """Everything a MuJoCo task needs to continue bit for bit, as arrays and scalars.

    Every MjData array whose size the model fixes (qpos, qvel, the warm start, and the
    kinematics left by the last mj_step, which the tasks read: qpos/qvel alone are not
    enough), the task's RNG state and the time limit's step count. The arena (contacts,
    constraint rows) is left out: every mj_step rebuilds it.

    Args:
      env: a MuJoCo env made by ``make_env``.

    Returns:
      The snapshot, a dict of arrays and scalars.
    """
    import mujoco

    data = _mujoco_data(env)
    if data is None:
        raise InputError(f"checkpoints support MuJoCo tasks only, not {env.spec.id!r}")
    fresh = _array_fields(mujoco.MjData(env.unwrapped.model))
    arrays = {
        name: value.copy()
        for name, value in _array_fields(data).items()
        if name in fresh and fresh[name].shape == value.shape
    }
    limit = _time_limit(env)
    return {
        "mujoco": mujoco.__version__,
        "arrays": arrays,
        "scalars": {name: getattr(data, name) for name in _SCALARS if hasattr(data, name)},
        "rng": rng_state(env.unwrapped.np_random),
        "elapsed": None if limit is None else limit._elapsed_steps,
    }


def restore(env, snap: dict) -> None:
    """Put ``env`` (made by ``make_env`` and reset once) into the snapshot's state.

    Args:
      env: the env.
      snap: what ``snapshot`` returned.

    Raises:
      ValueError: if the snapshot does not fit the task (another task, another MuJoCo).
    """
    import mujoco

    if snap.get("mujoco") != mujoco.__version__:
        raise InputError(
            f"the checkpoint's environment state was saved by MuJoCo {snap.get('mujoco')}, "
            f"this is MuJoCo {mujoco.__version__}: it does not carry across versions"
        )
    if not (
        isinstance(snap.get("arrays"), dict)
        and isinstance(snap.get("scalars"), dict)
        and (snap.get("elapsed") is None or type(snap.get("elapsed")) is int)
    ):
        raise InputError(f"the checkpoint's environment state of {env.spec.id} is damaged")
    model, data = env.unwrapped.model, env.unwrapped.data
    mujoco.mj_resetData(model, data)  # an empty arena, array sizes those of the model
    fields = _array_fields(data)
    for name, value in snap["arrays"].items():
        target = fields.get(name)
        if not isinstance(value, np.ndarray):
            raise InputError(f"the checkpoint's environment state has no array MjData.{name}")
        if target is None or target.shape != value.shape or target.dtype != value.dtype:
            raise InputError(
                f"the checkpoint's environment state does not fit {env.spec.id}: MjData.{name} "
                f"is {value.dtype}{list(value.shape)}"
                + ("" if target is None else f", the task's {target.dtype}{list(target.shape)}")
            )
        target[...] = value
    for name, value in snap["scalars"].items():
        if name not in _SCALARS or not hasattr(data, name) or not isinstance(value, int | float):
            raise InputError(
                f"the checkpoint's environment state has an unknown field {name!r} = {value!r}"
            )
        setattr(data, name, type(getattr(data, name))(value))
    set_rng_state(env.unwrapped.np_random, snap["rng"], f"the checkpoint of {env.spec.id}")
    limit = _time_limit(env)
    if limit is not None:
        limit._elapsed_steps = snap["elapsed"]
