"""A task of one's own: an env factory, gymnasium wrappers, and checkpoints on a task
without MuJoCo snapshots (the learner exact, the episode restarted)."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from biris.agents import Trainer, make_config

SHORT = dict(
    steps=200,
    warmup=64,
    batch_size=32,
    hidden=(16, 16),
    buffer_size=500,
    eval_every=100,
    eval_episodes=2,
    reuse_states=50,
)


def pendulum():
    return gym.make("Pendulum-v1")


def test_an_env_factory_and_wrappers_train_and_evaluate():
    cfg = make_config("sac", env="my-pendulum", **SHORT)
    trainer = Trainer(cfg, env_fn=pendulum, wrappers=[lambda e: gym.wrappers.TimeLimit(e, 25)])
    result = trainer.run()
    assert result.eval_steps == [100, 200] and result.config.env == "my-pendulum"
    # 200 steps of episodes cut at 25 steps by the wrapper: 8 training episodes
    assert len(trainer.train_returns[0]) == 8
    assert np.isfinite(result.curves["return_mean"]).all()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(env_fn=lambda: "not an env"), "must be a gymnasium.Env"),
        (dict(env_fn=3), "env_fn must be a callable"),
        (dict(env_fn=lambda: gym.make("CartPole-v1")), "Box \\(continuous\\) action space"),
        (dict(env_fn=pendulum, wrappers=[None]), "wrappers must be callables"),
    ],
)
def test_a_bad_factory_or_wrapper_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Trainer(make_config("sac", env="mine", **SHORT), **kwargs)


def test_a_checkpoint_of_a_task_without_snapshots_resumes_the_learner_exactly(tmp_path):
    cfg = make_config("td3", env="Pendulum-v1", **SHORT, checkpoint_every=100)
    first = Trainer(cfg, checkpoint_dir=tmp_path)
    first.run(until=150)  # the checkpoint of step 100 is the last one written
    saved = Trainer(cfg, checkpoint_dir=tmp_path)  # the same run again, to step 100 only
    saved.run(until=100)
    resumed = Trainer.resume(tmp_path)
    assert resumed.step == 100 and resumed.updates == saved.updates
    for x, y in zip(jax.tree.leaves(resumed.state), jax.tree.leaves(saved.state)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert len(resumed.buffers[0]) == len(saved.buffers[0]) == 100
    assert resumed.episode_return[0] == 0.0  # its episode starts afresh
    result = resumed.run()
    assert result.eval_steps == [100, 200] and np.isfinite(result.curves["return_mean"]).all()
