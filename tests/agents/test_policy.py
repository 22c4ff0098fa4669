"""Policies as objects: act, save, load and evaluate (Stable-Baselines3's names and
shapes), the env a policy records, `biris evaluate --env module:factory`, the name of a
run on an env of one's own, and the guide's example of all of it."""

import math
import re
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from biris.agents import Policy, Trainer, evaluate_policy, make_config, run_training
from biris.cli import main

ROOT = Path(__file__).resolve().parents[2]
MODULE = "biris_test_point_mass"
SOURCE = '''
import gymnasium as gym
import numpy as np


class PointMass(gym.Env):
    """A point on a line, pushed by the action, paid -x^2 a step; 30 steps an episode."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.v, self.t = float(self.np_random.uniform(-1, 1)), 0.0, 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.x, self.v], np.float32)

    def step(self, action):
        self.v = 0.9 * self.v + 0.1 * float(action[0])
        self.x += self.v
        self.t += 1
        return self._obs(), -self.x**2, False, self.t >= 30, {}


def make():
    return PointMass()


gym.register("BirisTestPointMass-v0", entry_point=PointMass)
'''
SHORT = dict(
    steps=150,
    warmup=100,
    batch_size=32,
    hidden=(8, 8),
    buffer_size=200,
    eval_every=150,
    eval_episodes=1,
    reuse_states=50,
)


@pytest.fixture(scope="module")
def point_mass(tmp_path_factory):
    """The module of an env of one's own, importable (on sys.path) as another process
    would import it."""
    folder = tmp_path_factory.mktemp("own_env")
    (folder / f"{MODULE}.py").write_text(SOURCE)
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(folder))
        mp.setenv("PYTHONPATH", str(folder), prepend=":")
        import importlib

        yield importlib.import_module(MODULE)
    sys.modules.pop(MODULE, None)


@pytest.fixture(scope="module")
def run(point_mass):
    """Two seeds of SAC on the point mass, through the driver."""
    return run_training(make_config("sac", seeds=2, **SHORT), env_fn=point_mass.make)


def test_run_training_returns_each_seeds_policy(run, point_mass):
    assert run.config.env == "PointMass"  # named by its class, not the default task
    policy = run.policy
    assert isinstance(policy, Policy) and policy.seeds == [0, 1]
    assert policy.env.factory == f"{MODULE}:make" and policy.env.id is None
    assert (policy.env.obs_dim, policy.env.act_dim) == (2, 1)
    assert policy.env.action_low == (-2.0,) and policy.env.action_high == (2.0,)
    per_seed = run.per_seed()
    assert [s.seed for s in per_seed] == [0, 1]
    for i, s in enumerate(per_seed):
        assert s.policy.seeds == [s.seed] and s.diverged is None
        assert s.eval_steps == [150] and s.curves["return_mean"].shape == (1,)
        assert s.curves["return_mean"][0] == run.curves["return_mean"][i, 0]
        assert s.best == run.best()[i]


def test_act_on_one_observation_and_on_a_batch(run, point_mass):
    policy = run.policy.for_seed(1)
    env = point_mass.make()
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    one = policy.act(obs[0])
    batch = policy.act(obs)
    assert one.shape == (1,) and batch.shape == (5, 1)
    assert np.all(np.abs(batch) <= 2.0)  # the env's bounds, not the actor's [-1, 1]
    np.testing.assert_allclose(batch[0], one, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(policy.act(obs), batch)  # deterministic: repeats
    # seed 0's actor acts otherwise
    assert not np.allclose(run.policy.for_seed(0).act(obs), batch)
    # sampled actions: drawn anew each call, repeated with the same key
    import jax

    a, b = policy.act(obs, deterministic=False), policy.act(obs, deterministic=False)
    assert not np.allclose(a, b)
    k = jax.random.key(7)
    np.testing.assert_array_equal(
        policy.act(obs, deterministic=False, key=k), policy.act(obs, deterministic=False, key=k)
    )


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p, o: p.act(o), r"holds seeds \[0, 1\]: take one with policy.for_seed"),
        (lambda p, o: p.for_seed(0).act(o[:1]), r"obs must have shape \(2,\) or \(batch, 2\)"),
        (lambda p, o: p.for_seed(0).act(np.zeros((1, 1, 2))), "obs must have shape"),
        (lambda p, o: p.for_seed(0).act(o, deterministic=1), "deterministic must be True"),
        (lambda p, o: p.for_seed(5), r"seed must be one of \[0, 1\], got 5"),
    ],
)
def test_bad_use_of_a_policy_is_refused(run, call, match):
    with pytest.raises(ValueError, match=match):
        call(run.policy, np.zeros(2, np.float32))


def test_save_and_load_give_the_same_actions(run, point_mass, tmp_path):
    obs = np.stack([point_mass.make().reset(seed=s)[0] for s in range(4)])
    path = run.policy.save(tmp_path / "sub" / "pm.msgpack")
    loaded = Policy.load(path)
    assert loaded.seeds == [0, 1] and loaded.env == run.policy.env
    assert loaded.config == run.policy.config
    for s in (0, 1):
        np.testing.assert_allclose(
            Policy.load(path, seed=s).act(obs), run.policy.for_seed(s).act(obs), rtol=1e-6
        )
    one = tmp_path / "one.msgpack"
    run.policy.for_seed(1).save(one)
    assert Policy.load(one).seeds == [1]


def test_trainer_policy_is_a_copy_for_every_or_one_seed(point_mass):
    trainer = Trainer(make_config("sac", seeds=2, **SHORT), env_fn=point_mass.make)
    before = trainer.policy(seed=1)
    obs = np.zeros((1, 2), np.float32)
    first = before.act(obs)
    trainer.run(until=120)  # 20 updates change the actor, not the copy taken before
    np.testing.assert_array_equal(before.act(obs), first)
    assert not np.allclose(trainer.policy(1).act(obs), first)
    assert trainer.policy().seeds == [0, 1] and trainer.policy(seed=0).seeds == [0]


def test_evaluate_policy_takes_an_env_an_id_or_a_factory(run, point_mass):
    policy = run.policy.for_seed(0)
    forms = [
        point_mass.make(),  # an env
        point_mass.make,  # a factory
        f"{MODULE}:make",  # a dotted path to a factory
        f"{MODULE}:PointMass",  # ... or to an env class
        f"{MODULE}:BirisTestPointMass-v0",  # gymnasium's module:id
        "BirisTestPointMass-v0",  # a registered id
        None,  # the factory the policy records
    ]
    results = [evaluate_policy(policy, env, 3, return_episode_rewards=True) for env in forms]
    rewards, lengths = results[0]
    assert isinstance(rewards, list) and len(rewards) == 3 and lengths == [30, 30, 30]
    assert all(isinstance(r, float) for r in rewards) and all(type(n) is int for n in lengths)
    for other, _ in results[1:]:
        np.testing.assert_allclose(other, rewards, rtol=1e-12)
    mean, std = evaluate_policy(policy, point_mass.make, n_eval_episodes=3)
    assert isinstance(mean, float) and isinstance(std, float)
    assert math.isclose(mean, float(np.mean(rewards)), rel_tol=1e-12)
    assert math.isclose(std, float(np.std(rewards)), rel_tol=1e-9)
    # every seed's actor on the same starts: rewards seed by seed
    both, _ = evaluate_policy(run.policy, None, 3, return_episode_rewards=True)
    assert len(both) == 6
    np.testing.assert_allclose(both[:3], rewards, rtol=1e-12)
    # sampled actions, seeded: they repeat
    a = evaluate_policy(policy, point_mass.make, 2, deterministic=False, seed=3)
    assert a == evaluate_policy(policy, point_mass.make, 2, deterministic=False, seed=3)


@pytest.mark.parametrize(
    "env, match",
    [
        ("NoSuchTask-v9", "env must be a registered Gymnasium task id"),
        ("no_such_module_x:make", "cannot import module 'no_such_module_x'"),
        (f"{MODULE}:nothing", "has no factory 'nothing', and it is no registered task id"),
        ("Pendulum-v1", "does not fit 'Pendulum-v1'"),
        (3, "env must be a gymnasium.Env, a registered task id, a dotted path"),
    ],
)
def test_evaluate_policy_refuses_a_bad_env(run, env, match):
    with pytest.raises(ValueError, match=match):
        evaluate_policy(run.policy.for_seed(0), env, 1)


def test_evaluate_policy_bad_arguments(run, point_mass):
    p = run.policy.for_seed(0)
    for kwargs, match in [
        (dict(n_eval_episodes=0), "n_eval_episodes must be an integer >= 1"),
        (dict(deterministic="yes"), "deterministic must be True or False"),
        (dict(return_episode_rewards=1), "return_episode_rewards must be True or False"),
        (dict(seed=-1), "seed must be an integer >= 0"),
    ]:
        with pytest.raises(ValueError, match=match):
            evaluate_policy(p, point_mass.make, **kwargs)
    with pytest.raises(ValueError, match="policy must be a Policy or a saved policy's path"):
        evaluate_policy(object(), point_mass.make)


def test_a_policy_without_a_way_to_remake_its_env_asks_for_one(point_mass, tmp_path):
    trainer = Trainer(make_config("sac", **SHORT), env_fn=lambda: point_mass.PointMass())
    policy = trainer.policy()
    assert policy.env.factory is None and policy.env.name == "PointMass"
    with pytest.raises(ValueError, match="records no env to make again"):
        evaluate_policy(policy)
    mean, _ = evaluate_policy(policy, point_mass.make, 1)  # given one, it runs
    assert math.isfinite(mean)
    wrapped = Trainer(
        make_config("sac", **SHORT),
        env_fn=point_mass.make,
        wrappers=[lambda e: gym.wrappers.TimeLimit(e, 20)],
    )
    assert wrapped.policy().env.source() is None  # wrappers are code: not recorded


@pytest.mark.parametrize(
    "factory, label",
    [
        (lambda: gym.make("BirisTestPointMass-v0"), "BirisTestPointMass-v0"),  # its spec's id
        ("PointMass", "PointMass"),  # an unregistered env: its class
        ("wrapped", "PointMass"),  # ... under a wrapper
    ],
)
def test_a_run_with_env_fn_is_named_after_its_env(point_mass, factory, label):
    if factory == "PointMass":
        factory = point_mass.PointMass
    elif factory == "wrapped":
        factory = lambda: gym.wrappers.TimeLimit(point_mass.PointMass(), 10)  # noqa: E731
    trainer = Trainer(make_config("sac", **SHORT), env_fn=factory)
    assert trainer.cfg.env == label and trainer.spec.env_id == label
    named = Trainer(make_config("sac", env="my-task", **SHORT), env_fn=factory)
    assert named.cfg.env == "my-task"  # a name given stays


def test_cli_evaluate_with_env_module_factory(run, point_mass, tmp_path, capsys):
    path = run.policy.save(tmp_path / "pm.msgpack")
    assert main(["evaluate", str(path), "--env", f"{MODULE}:make", "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert f"sac on {MODULE}:make, 2 episodes per seed" in out
    rows = re.findall(r"^\| (\d) +\| (\S+) +\|", out, flags=re.M)
    expect, _ = evaluate_policy(run.policy, point_mass.make, 2, return_episode_rewards=True)
    assert [int(s) for s, _ in rows] == [0, 1]
    for (_, shown), want in zip(rows, (np.mean(expect[:2]), np.mean(expect[2:]))):
        assert float(shown) == pytest.approx(want, abs=0.006)
    # without --env: the factory the file records
    assert main(["evaluate", str(path), "--episodes", "2"]) == 0
    assert "sac on PointMass, 2 episodes per seed" in capsys.readouterr().out
    assert main(["evaluate", str(path), "--env", "no_such_module_x:make"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("biris: error: env 'no_such_module_x:make': cannot import module")
    assert main(["evaluate", str(path), "--episodes", "0"]) == 2
    assert "episodes must be an integer >= 1" in capsys.readouterr().err


def _guide_example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "guide.md").read_text(), re.S)
    (code,) = [b for b in blocks if "env_fn=" in b and "evaluate_policy" in b]
    return code


def test_the_guides_own_env_example_runs(tmp_path, monkeypatch, capsys):
    code = _guide_example()
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(tmp_path)
    exec(compile(textwrap.dedent(code), "docs/guide.md", "exec"), {"__name__": "__doc__"})
    out = capsys.readouterr().out.split()
    assert len(out) >= 2 and all(math.isfinite(float(x.strip("(),[]"))) for x in out[-2:])
    assert any(p.suffix == ".msgpack" for p in tmp_path.iterdir())
