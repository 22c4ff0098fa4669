"""The agents through their public functions: stored densities, BIRIS ratio at pi == pi_hat."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biris.agents import Batch, make_config, make_sac, make_td3
from biris.agents.common import jit
from biris.agents.networks import GaussianActor, tanh_gaussian_log_prob
from biris.regularizers import sac_log_ratio, state_biris_penalty

OBS, ACT, N = 4, 2, 64


def jitted(agent):
    """The agent's functions compiled (eager op-by-op dispatch is far slower to run)."""
    return agent._replace(
        init=jit(agent.init),
        update=jit(agent.update, static_argnums=3),
        explore=jit(agent.explore),
        greedy=jit(agent.greedy),
    )


def obs_batch(seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(N, OBS)), jnp.float32)


def test_stored_tanh_gaussian_log_density_equals_the_sampling_one():
    cfg = make_config("sac", hidden=(16, 16))
    agent = jitted(make_sac(cfg, OBS, ACT))
    state = agent.init(jax.random.key(0))
    obs = obs_batch()
    action, logp_sampled = agent.explore(state, obs, jax.random.key(1))
    stored = np.asarray(action, np.float32)  # what the buffer keeps
    mean, log_std = jit(GaussianActor(cfg.hidden, ACT).apply)(state.actor, obs)
    recomputed = tanh_gaussian_log_prob(mean, log_std, stored)
    assert np.abs(stored).max() < 0.999  # unsaturated, so atanh is well conditioned
    np.testing.assert_allclose(recomputed, logp_sampled, rtol=1e-4, atol=1e-4)


def test_sac_biris_ratio_is_one_when_pi_equals_pi_hat():
    cfg = make_config("sac", hidden=(16, 16))
    agent = jitted(make_sac(cfg, OBS, ACT))
    state = agent.init(jax.random.key(2))
    obs = obs_batch(1)
    action, logp = agent.explore(state, obs, jax.random.key(3))
    mean, log_std = jit(GaussianActor(cfg.hidden, ACT).apply)(state.actor, obs)
    log_pi = tanh_gaussian_log_prob(mean, log_std, action)
    log_ratio = sac_log_ratio(log_pi, logp, clip=False)
    np.testing.assert_allclose(np.exp(log_ratio), 1.0, atol=1e-3)
    assert float(state_biris_penalty(log_ratio)) < 1e-3
    # the paper's [beta, 0] clip: where log pi_hat > 0 the "ratio" is pi(a|s) itself
    clipped = sac_log_ratio(log_pi, logp, beta=-1.0)
    pos = np.asarray(logp) > 0
    np.testing.assert_allclose(np.asarray(clipped)[pos], np.asarray(log_pi)[pos], rtol=1e-6)


@pytest.mark.parametrize("sigma", [1.0, 0.1])
def test_td3_biris_penalty_is_zero_when_pi_equals_pi_hat(sigma):
    cfg = make_config("td3", biris_alpha=0.1, biris_sigma=sigma, hidden=(16, 16))
    agent = jitted(make_td3(cfg, OBS, ACT))
    state = agent.init(jax.random.key(4))
    obs = obs_batch(2)
    action, logp = agent.explore(state, obs, jax.random.key(5))
    batch = Batch(obs, action, jnp.zeros(N), obs, jnp.zeros(N), logp, jnp.ones(N))
    # the penalty at pi == pi_hat, read off the update's metrics (before any step is taken)
    _, metrics = agent.update(state, batch, jax.random.key(6), True)
    assert float(metrics["biris_penalty"]) < 1e-4


def test_exploration_actions_in_bounds_and_td3_delay():
    for make, algo in ((make_sac, "sac"), (make_td3, "td3")):
        agent = jitted(make(make_config(algo, hidden=(8,)), OBS, ACT))
        state = agent.init(jax.random.key(0))
        a, _ = agent.explore(state, obs_batch(), jax.random.key(1))
        assert a.shape == (N, ACT) and float(jnp.abs(a).max()) <= 1.0
        assert np.asarray(agent.greedy(state, obs_batch())).shape == (N, ACT)
    td3 = make_td3(make_config("td3", actor_delay=3), OBS, ACT)
    assert [td3.is_actor_step(i) for i in range(6)] == [True, False, False, True, False, False]


def test_known_mujoco_model_warnings_are_dropped_and_others_kept(tmp_path, capsys):
    code = (
        "from biris.agents.envs import make_env\n"
        "make_env('HalfCheetah-v5')\n"
        "from biris.agents.envs import mujoco_warning\n"
        "mujoco_warning('Nan, Inf or huge value in QACC at DOF 0')\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout + proc.stderr
    assert "settotalmass" not in out
    assert "WARNING (MuJoCo): Nan, Inf or huge value in QACC" in proc.stderr
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
