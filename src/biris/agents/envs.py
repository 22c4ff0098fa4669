"""Gymnasium tasks: validation, action scaling and exact snapshots for checkpoints."""

from __future__ import annotations

import copy
import functools
import sys
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from biris.agents.config import PAPER_TASKS
from biris.errors import InputError


@dataclass(frozen=True)
class TaskSpec:
    env_id: str
    obs_dim: int
    act_dim: int
    low: np.ndarray
    high: np.ndarray

    def to_env(self, action: np.ndarray) -> np.ndarray:
        """Map a normalised action in [-1, 1]^d to the task's bounds (Humanoid: +-0.4)."""
        return self.low + (np.asarray(action, np.float64) + 1.0) * 0.5 * (self.high - self.low)


KNOWN_MODEL_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)
"""MuJoCo warnings about Gymnasium's own model files, dropped: HalfCheetah-v5's XML uses
``settotalmass``, which MuJoCo >= 3.5 deprecates, and MuJoCo's default handler prints that
at every compile and appends it to ``MUJOCO_LOG.TXT`` in the working folder (eleven times a
run: the training env and the test envs)."""


def mujoco_warning(message: str) -> None:
    """MuJoCo's warning handler while biris makes envs: every warning but the known ones
    goes to stderr (and none to a log file in the working folder)."""
    if not message.startswith(KNOWN_MODEL_WARNINGS):
        print(f"WARNING (MuJoCo): {message}", file=sys.stderr)


@functools.cache
def _install_mujoco_warning_handler() -> None:
    import mujoco

    if mujoco.get_mju_user_warning() is None:  # a handler of the caller's own stays
        mujoco.set_mju_user_warning(mujoco_warning)


def make_env(env_id: str) -> gym.Env:
    _install_mujoco_warning_handler()
    try:
        return gym.make(env_id)
    except gym.error.Error as err:
        raise InputError(
            f"env must be a registered Gymnasium task id such as {', '.join(PAPER_TASKS)}; "
            f"got {env_id!r} ({err})"
        ) from None


def task_spec(env_id: str) -> TaskSpec:
    """Check the task exists and has Box observation and action spaces with finite bounds."""
    env = make_env(env_id)
    try:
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
    finally:
        env.close()


def _mujoco_data(env):
    data = getattr(env.unwrapped, "data", None)
    if data is None or not hasattr(env.unwrapped, "model"):
        return None
    return data


def supports_snapshot(env) -> bool:
    return _mujoco_data(env) is not None


def _time_limit(env):
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = env.env
    return None


def snapshot(env) -> dict:
    """Everything a MuJoCo task needs to continue bit for bit: MjData, its RNG, the time limit.

    (qpos/qvel alone are not enough: the tasks read kinematics left by the last mj_step.)
    """
    data = _mujoco_data(env)
    if data is None:
        raise InputError(f"checkpoints support MuJoCo tasks only, not {env.spec.id!r}")
    limit = _time_limit(env)
    return {
        "data": copy.copy(data),
        "rng": copy.deepcopy(env.unwrapped.np_random.bit_generator.state),
        "elapsed": None if limit is None else limit._elapsed_steps,
    }


def restore(env, snap: dict) -> None:
    """Put ``env`` (made by ``make_env`` and reset once) into the snapshot's state."""
    import mujoco

    mujoco.mj_copyData(env.unwrapped.data, env.unwrapped.model, snap["data"])
    env.unwrapped.np_random.bit_generator.state = snap["rng"]
    limit = _time_limit(env)
    if limit is not None:
        limit._elapsed_steps = snap["elapsed"]
