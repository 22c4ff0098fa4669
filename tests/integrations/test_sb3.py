"""biris.integrations.sb3: alpha = 0 is exactly SB3, the penalty equals biris.regularizers,
the stored log pi_hat is the behaviour density, and the callback logs for SAC, TD3, DDPG."""

import csv
import dataclasses

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import DDPG, SAC, TD3  # noqa: E402
from stable_baselines3.common.buffers import ReplayBuffer  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.noise import NormalActionNoise  # noqa: E402

from biris import regularizers as jx  # noqa: E402
from biris.agents import networks  # noqa: E402
from biris.agents.sac import sac_biris_log_densities  # noqa: E402
from biris.diagnostics import SCALARS, ReuseErrorSignWarning  # noqa: E402
from biris.integrations.sb3 import (  # noqa: E402
    SACBIRIS,
    TD3BIRIS,
    BehaviorLogProbReplayBuffer,
    ReuseErrorCallback,
)


def small():
    """Small settings, a fresh dict each time (SB3 writes into ``policy_kwargs``)."""
    return dict(
        learning_starts=100,
        batch_size=32,
        buffer_size=2000,
        seed=0,
        policy_kwargs=dict(net_arch=[32, 32]),
    )


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def make_env():
    return gym.make("Pendulum-v1", max_episode_steps=50)


def noise():
    return NormalActionNoise(np.zeros(1), 0.1 * np.ones(1))


def params(model):
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize(
    "ours, theirs, extra",
    [(SACBIRIS, SAC, {}), (TD3BIRIS, TD3, {"action_noise": "normal"})],
    ids=["sac", "td3"],
)
def test_alpha_zero_is_exactly_sb3(ours, theirs, extra):
    def kwargs():
        return {**small(), **{k: noise() for k in extra}}

    a = ours("MlpPolicy", make_env(), biris_alpha=0.0, **kwargs()).learn(300)
    b = theirs("MlpPolicy", make_env(), **kwargs()).learn(300)
    pa, pb = params(a), params(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k
    n = a.replay_buffer.size()
    np.testing.assert_array_equal(a.replay_buffer.actions[:n], b.replay_buffer.actions[:n])
    assert a._n_updates == b._n_updates > 0


def jax_penalty(model, samples, logp):
    obs = samples.observations
    act = samples.actions.numpy()
    with torch.no_grad():
        if isinstance(model, SACBIRIS):
            mean, log_std, _ = model.actor.get_action_dist_params(obs)
            log_pi, log_pi_hat = sac_biris_log_densities(
                mean.numpy(), log_std.numpy(), act, logp.numpy(), model.biris_space
            )
            ratio = jx.sac_log_ratio(
                log_pi, log_pi_hat, beta=model.biris_beta, clip=model.biris_clip
            )
        else:
            mu = model.actor(obs).numpy()
            ratio = networks.gaussian_log_density(act, mu, model.biris_sigma) - logp.numpy()
    return float(jx.state_biris_penalty(ratio))


@pytest.mark.parametrize(
    "make",
    [
        lambda: SACBIRIS("MlpPolicy", make_env(), **small()),
        lambda: SACBIRIS(
            "MlpPolicy", make_env(), biris_space="pre-tanh", biris_beta=-2.0, **small()
        ),
        lambda: SACBIRIS("MlpPolicy", make_env(), biris_clip=False, **small()),
        lambda: TD3BIRIS("MlpPolicy", make_env(), action_noise=noise(), **small()),
        lambda: TD3BIRIS("MlpPolicy", make_env(), action_noise=noise(), biris_sigma=0.1, **small()),
    ],
    ids=["sac", "sac-pre-tanh", "sac-no-clip", "td3", "td3-sigma-0.1"],
)
def test_penalty_on_a_batch_equals_biris_regularizers_and_enters_the_actor_step(make):
    model = make().learn(250)
    samples = model.replay_buffer.sample(64)
    logp = model.replay_buffer.last_behavior_logp
    ours = model.biris_penalty(samples, logp)
    ours = float(ours.detach())
    assert ours == pytest.approx(jax_penalty(model, samples, logp), rel=1e-5, abs=1e-6)
    assert ours > 0
    # the hook adds exactly alpha * grad L_BR to the gradients SB3's actor loss left (here 0)
    opt = model.actor.optimizer
    actor_params = [p for g in opt.param_groups for p in g["params"]]
    seen = {}

    def record(optimizer, args, kwargs):  # runs after the BIRIS hook
        seen["grads"] = [p.grad.clone() for p in actor_params]

    handle = opt.register_step_pre_hook(record)
    before = [p.detach().clone() for p in actor_params]
    for p in actor_params:
        p.grad = torch.zeros_like(p)
    model.replay_buffer.sample(64)
    batch, logp = model.replay_buffer.last_sample, model.replay_buffer.last_behavior_logp
    opt.step()
    handle.remove()
    with torch.no_grad():  # undo the step: it is not the point here
        for p, b in zip(actor_params, before):
            p.copy_(b)
    penalty = model.biris_penalty(batch, logp)
    expect = torch.autograd.grad(model.biris_alpha * penalty, actor_params, allow_unused=True)
    assert any(e is not None and e.abs().sum() > 0 for e in expect)
    for got, e in zip(seen["grads"], expect):
        torch.testing.assert_close(
            got, torch.zeros_like(got) if e is None else e, rtol=1e-5, atol=1e-7
        )


@pytest.mark.parametrize("cls", [SACBIRIS, TD3BIRIS])
def test_stored_log_density_is_the_behaviour_policys(cls):
    """With no gradient step the actor stays the behaviour policy: every stored log pi_hat
    after the warm-up is its density of the stored action; the warm-up's is uniform."""
    kw = {**small(), "gradient_steps": 0}
    if cls is TD3BIRIS:
        kw["action_noise"] = noise()
    model = cls("MlpPolicy", make_env(), **kw).learn(160)
    rb = model.replay_buffer
    logp = rb.behavior_logp[:160, 0]
    np.testing.assert_array_equal(logp[:100], np.float32(networks.uniform_log_density(1)))
    obs = torch.as_tensor(rb.observations[100:160, 0])
    act = rb.actions[100:160, 0]
    with torch.no_grad():
        if cls is SACBIRIS:
            mean, log_std, _ = model.actor.get_action_dist_params(obs)
            expect = networks.tanh_gaussian_log_prob(mean.numpy(), log_std.numpy(), act)
        else:
            expect = networks.gaussian_log_density(act, model.actor(obs).numpy(), 1.0)
    np.testing.assert_allclose(logp[100:], expect, rtol=1e-5, atol=1e-5)


def test_buffer_sample_is_sb3s_and_its_log_densities_line_up():
    env = make_env()
    kw = dict(device="cpu", n_envs=2)
    ours = BehaviorLogProbReplayBuffer(50, env.observation_space, env.action_space, **kw)
    theirs = ReplayBuffer(50, env.observation_space, env.action_space, **kw)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, nxt = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
        act = rng.uniform(-1, 1, (2, 1))
        args = (obs, nxt, act, rng.normal(size=2), np.zeros(2), [{}, {}])
        ours.pending_behavior_logp = act[:, 0] * 10.0
        ours.add(*args)
        theirs.add(*args)
    np.random.seed(3)  # noqa: NPY002 (SB3 samples from numpy's global generator)
    a = ours.sample(16)
    np.random.seed(3)  # noqa: NPY002 (SB3 samples from numpy's global generator)
    b = theirs.sample(16)
    for x, y in zip(a, b):
        if x is not None:
            assert torch.equal(x, y)
    torch.testing.assert_close(ours.last_behavior_logp, a.actions[:, 0] * 10.0)
    # from the step infos when no agent sets it; neither: a named error
    ours.add(*args[:5], [{"behavior_logp": -1.0}, {"behavior_logp": -2.0}])
    np.testing.assert_array_equal(ours.behavior_logp[ours.pos - 1], [-1.0, -2.0])
    with pytest.raises(ValueError, match="needs log pi_hat"):
        ours.add(*args)


def read_csv(folder):
    with open(folder / "progress.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    "make",
    [
        lambda: SAC("MlpPolicy", make_env(), **small()),
        lambda: TD3("MlpPolicy", make_env(), action_noise=noise(), **small()),
        lambda: DDPG("MlpPolicy", make_env(), action_noise=noise(), **small()),
    ],
    ids=["sac", "td3", "ddpg"],
)
def test_callback_logs_the_reuse_error_for_sb3s_own_agents(make, tmp_path):
    model = make()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    cb = ReuseErrorCallback(make_env, every=100, episodes=2, max_states=200)
    model.learn(300, callback=cb)
    assert [t for t, _ in cb.history] == [100, 200, 300]
    rows = [r for r in read_csv(tmp_path) if r.get("reuse/error")]
    assert [int(r["time/total_timesteps"]) for r in rows] == [100, 200, 300]
    for (t, est), row in zip(cb.history, rows):
        assert set(SCALARS) | {"time/total_timesteps"} == {k for k, v in row.items() if v}
        assert float(row["reuse/error"]) == pytest.approx(est.reuse_error, rel=1e-5)
        assert est.reuse_error == pytest.approx(est.q_buffer - est.mc_return)
        assert est.ci_low <= est.reuse_error <= est.ci_high
        # the callback runs after the env step, before SB3 stores its transition
        assert est.n_states == min(200, t - 1) and est.n_episodes == 2
        for name, field in SCALARS.items():
            assert float(row[name]) == pytest.approx(getattr(est, field), rel=1e-5), name


def sb3_rows(rows):
    """SB3's own rows, without the columns that hold wall time."""
    return [
        {k: v for k, v in r.items() if v and k not in ("time/fps", "time/time_elapsed")}
        for r in rows
        if not r.get("reuse/error")
    ]


def test_callback_rows_carry_the_step_and_leave_sb3s_rows_alone(tmp_path):
    """Every row of progress.csv has its timestep; SB3's rows (train/*, rollout/*) are
    those of the same run without the callback, as many and with the same values."""

    def run(folder, callback):
        model = SAC("MlpPolicy", make_env(), **small())
        model.set_logger(configure(str(folder), ["csv"]))
        model.learn(400, log_interval=1, callback=callback)
        return read_csv(folder)

    cb = ReuseErrorCallback(make_env, every=75, episodes=2, max_states=100)
    rows = run(tmp_path / "with", cb)
    plain = run(tmp_path / "without", None)
    assert all(r["time/total_timesteps"] for r in rows)
    assert [int(r["time/total_timesteps"]) for r in rows if r["reuse/error"]] == [
        75,
        150,
        225,
        300,
        375,
        400,
    ]
    ours = sb3_rows(rows)
    assert ours == sb3_rows(plain)
    assert sum(1 for r in ours if r.get("train/actor_loss")) == 6  # one per episode after 100


def test_callback_warns_once_when_the_two_figures_disagree_in_sign(monkeypatch):
    from biris.integrations import sb3 as integration

    real = integration.actor_critic_reuse_error

    def disagreeing(*args, **kwargs):
        est = real(*args, **kwargs)
        return dataclasses.replace(
            est,
            reuse_error=-abs(est.reuse_error) - 1.0,
            reuse_error_init=abs(est.reuse_error_init) + 1.0,
        )

    monkeypatch.setattr(integration, "actor_critic_reuse_error", disagreeing)
    model = SAC("MlpPolicy", make_env(), **small())
    cb = ReuseErrorCallback(make_env, every=60, episodes=2, max_states=50)
    with pytest.warns(ReuseErrorSignWarning, match="timestep 60: reuse error -") as caught:
        model.learn(150, callback=cb)
    assert len(cb.history) == 3
    assert len([w for w in caught if w.category is ReuseErrorSignWarning]) == 1


@pytest.mark.parametrize(
    "make",
    [
        lambda: SACBIRIS("MlpPolicy", make_env(), **small()),
        lambda: TD3BIRIS("MlpPolicy", make_env(), action_noise=noise(), **small()),
    ],
    ids=["sac", "td3"],
)
def test_a_short_biris_run_trains_and_logs(make, tmp_path):
    model = make()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    start = params(model)
    model.learn(300, log_interval=1, callback=ReuseErrorCallback(make_env, every=150, episodes=2))
    rows = read_csv(tmp_path)
    penalty = [float(r["train/biris_penalty"]) for r in rows if r.get("train/biris_penalty")]
    assert len(penalty) >= 3 and all(np.isfinite(penalty)) and all(p > 0 for p in penalty)
    assert any(r.get("reuse/error") for r in rows)
    assert any(not torch.equal(start[k], v) for k, v in params(model).items())


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: SACBIRIS("MlpPolicy", make_env(), biris_alpha=-1.0), "biris_alpha must be"),
        (lambda: SACBIRIS("MlpPolicy", make_env(), biris_beta=0.5), "biris_beta must be"),
        (lambda: SACBIRIS("MlpPolicy", make_env(), biris_space="u"), "biris_space must be"),
        (lambda: SACBIRIS("MlpPolicy", make_env(), action_noise=noise()), "action_noise"),
        (lambda: SACBIRIS("MlpPolicy", make_env(), use_sde=True), "use_sde"),
        (
            lambda: SACBIRIS("MlpPolicy", make_env(), replay_buffer_class=ReplayBuffer),
            "replay_buffer_class must be BehaviorLogProbReplayBuffer",
        ),
        (lambda: TD3BIRIS("MlpPolicy", make_env(), biris_sigma=0.0), "biris_sigma must be"),
        (lambda: ReuseErrorCallback(make_env, q="max"), "q must be one of"),
        (lambda: ReuseErrorCallback(make_env, every=0), "every must be an integer >= 1"),
        (lambda: ReuseErrorCallback(make_env, episodes=1), "episodes must be an integer >= 2"),
    ],
)
def test_bad_input_is_named(call, message):
    with pytest.raises(ValueError, match=message):
        call()
