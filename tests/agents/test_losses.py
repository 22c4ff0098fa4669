"""SAC and TD3 losses against hand computation on tiny batches, with toy networks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from biris.agents import Batch, make_config, make_sac_losses, make_td3_losses
from biris.agents.networks import (
    gaussian_log_density,
    pre_tanh_log_prob,
    tanh_gaussian_log_prob,
    tanh_gaussian_sample,
    tanh_log_det,
    uniform_log_density,
)
from biris.regularizers import gaussian_log_ratio, sac_log_ratio

B, OBS, ACT = 3, 2, 2
rng = np.random.default_rng(0)
BATCH = Batch(
    obs=rng.normal(size=(B, OBS)).astype(np.float32),
    action=rng.uniform(-0.9, 0.9, (B, ACT)).astype(np.float32),
    reward=np.array([1.0, -0.5, 2.0], np.float32),
    next_obs=rng.normal(size=(B, OBS)).astype(np.float32),
    terminated=np.array([0.0, 1.0, 0.0], np.float32),
    behavior_logp=np.array([-0.3, 0.4, -2.5], np.float32),
    weight=np.array([1.0, 0.5, 0.25], np.float32),
)


def critic_apply(p, obs, act):  # a linear "critic" Q(s, a) = s.w + a.v + b
    return obs @ p["w"] + act @ p["v"] + p["b"]


def q_np(p, obs, act):
    return obs @ np.asarray(p["w"]) + act @ np.asarray(p["v"]) + float(p["b"])


def critic_params(seed):
    r = np.random.default_rng(seed)
    return {
        "w": jnp.asarray(r.normal(size=OBS), jnp.float32),
        "v": jnp.asarray(r.normal(size=ACT), jnp.float32),
        "b": jnp.asarray(r.normal(), jnp.float32),
    }


def twins(a, b):
    return jax.tree.map(lambda x, y: jnp.stack([x, y]), a, b)


def gaussian_actor_apply(p, obs):  # mean = obs @ M, log_std = c (state independent)
    return obs @ p["M"], jnp.broadcast_to(p["c"], (obs.shape[0], ACT))


ACTOR = {"M": jnp.asarray([[0.3, -0.2], [0.1, 0.4]]), "c": jnp.asarray([-0.5, -1.0])}


def np_tanh_gauss_logp(a, mean, log_std):
    """Change of variables with scipy: log N(atanh a) - log(1 - a^2)."""
    u = np.arctanh(a)
    return np.sum(stats.norm.logpdf(u, mean, np.exp(log_std)) - np.log1p(-(a**2)), axis=-1)


def test_tanh_gaussian_sample_density_matches_change_of_variables():
    mean = jnp.asarray([[0.2, -1.0], [1.5, 0.0]])
    log_std = jnp.asarray([[-0.3, 0.1], [-1.0, 0.5]])
    a, logp = tanh_gaussian_sample(mean, log_std, jax.random.key(3))
    expected = np_tanh_gauss_logp(np.asarray(a, np.float64), np.asarray(mean), np.asarray(log_std))
    np.testing.assert_allclose(logp, expected, rtol=1e-4)
    np.testing.assert_allclose(tanh_gaussian_log_prob(mean, log_std, a), logp, rtol=1e-4)
    # the density of u = atanh(a) is the box density plus log |da/du| = sum log(1 - a^2)
    u_logp = stats.norm.logpdf(np.arctanh(np.asarray(a, np.float64)), mean, np.exp(log_std))
    np.testing.assert_allclose(pre_tanh_log_prob(mean, log_std, a), u_logp.sum(-1), rtol=1e-4)
    np.testing.assert_allclose(
        pre_tanh_log_prob(mean, log_std, a) - tanh_log_det(a), logp, rtol=1e-4
    )


def test_sac_critic_loss_hand_computed():
    cfg = make_config("sac", gamma=0.9)
    critic_loss, _, _ = make_sac_losses(
        gaussian_actor_apply, critic_apply, ACT, gamma=cfg.gamma, biris=cfg.biris
    )
    critic = twins(critic_params(1), critic_params(2))
    target = twins(critic_params(3), critic_params(4))
    log_alpha = jnp.log(0.2)
    key = jax.random.key(7)
    loss, aux = critic_loss(critic, target, ACTOR, log_alpha, BATCH, key)

    # by hand: a' = tanh(mean + std * eps) with eps the N(0, 1) draw of this key
    mean = BATCH.next_obs @ np.asarray(ACTOR["M"])
    log_std = np.broadcast_to(np.asarray(ACTOR["c"]), mean.shape)
    eps = np.asarray(jax.random.normal(key, mean.shape))
    u = mean + np.exp(log_std) * eps
    a2 = np.tanh(u)
    logp2 = np.sum(stats.norm.logpdf(u, mean, np.exp(log_std)) - np.log(1 - np.tanh(u) ** 2), -1)
    tp = [jax.tree.map(lambda x, i=i: x[i], target) for i in range(2)]
    cp = [jax.tree.map(lambda x, i=i: x[i], critic) for i in range(2)]
    q_next = np.minimum(q_np(tp[0], BATCH.next_obs, a2), q_np(tp[1], BATCH.next_obs, a2))
    y = BATCH.reward + 0.9 * (1 - BATCH.terminated) * (q_next - 0.2 * logp2)
    td = [q_np(p, BATCH.obs, BATCH.action) - y for p in cp]
    expected = sum(np.mean(BATCH.weight * t**2) for t in td)
    assert float(loss) == pytest.approx(expected, rel=1e-5)
    np.testing.assert_allclose(aux["td_error"], (td[0] + td[1]) / 2, rtol=1e-5, atol=1e-6)
    # the target critics get no gradient
    g = jax.grad(lambda t: critic_loss(critic, t, ACTOR, log_alpha, BATCH, key)[0])(target)
    assert all(float(jnp.abs(x).max()) == 0 for x in jax.tree.leaves(g))


@pytest.mark.parametrize("space", ["action", "pre-tanh"])
@pytest.mark.parametrize("clip", [True, False])
def test_sac_actor_loss_with_biris_hand_computed(clip, space):
    alpha_b, beta = 0.05, -1.0
    cfg = make_config(
        "sac", biris_alpha=alpha_b, biris_beta=beta, biris_clip=clip, biris_space=space
    )
    _, actor_loss, _ = make_sac_losses(
        gaussian_actor_apply, critic_apply, ACT, gamma=cfg.gamma, biris=cfg.biris
    )
    critic = twins(critic_params(1), critic_params(2))
    key = jax.random.key(11)
    loss, aux = actor_loss(ACTOR, critic, jnp.log(0.2), BATCH, key)

    mean = BATCH.obs @ np.asarray(ACTOR["M"])
    log_std = np.broadcast_to(np.asarray(ACTOR["c"]), mean.shape)
    u = mean + np.exp(log_std) * np.asarray(jax.random.normal(key, mean.shape))
    a = np.tanh(u)
    logp = np.sum(stats.norm.logpdf(u, mean, np.exp(log_std)) - np.log(1 - a**2), -1)
    cp = [jax.tree.map(lambda x, i=i: x[i], critic) for i in range(2)]
    q = np.minimum(q_np(cp[0], BATCH.obs, a), q_np(cp[1], BATCH.obs, a))
    nominal = np.mean(0.2 * logp - q)
    stored = BATCH.action.astype(np.float64)
    log_pi_stored = np_tanh_gauss_logp(stored, mean, log_std)
    log_hat = BATCH.behavior_logp.astype(np.float64)
    if space == "pre-tanh":  # both densities of u = atanh(a): add log |da/du| to each
        log_jac = np.sum(np.log(1 - stored**2), -1)
        log_pi_stored, log_hat = log_pi_stored + log_jac, log_hat + log_jac
    log_hat = np.clip(log_hat, beta, 0.0) if clip else log_hat
    penalty = np.mean(np.abs(np.exp(log_pi_stored - log_hat) - 1))
    assert float(aux["biris_penalty"]) == pytest.approx(penalty, rel=1e-4)
    assert float(loss) == pytest.approx(nominal + alpha_b * penalty, rel=1e-4)


def test_pre_tanh_ratio_of_an_edge_action_is_bounded():
    """A stored action at the box's edge, sampled by the policy itself: in action space its
    tanh Jacobian lifts log pi far above the clip's ceiling 0 on log pi_hat, so the clipped
    ratio explodes; for u = atanh(a) the ratio stays under the Gaussian's peak / e^beta."""
    mean, log_std = jnp.asarray([[5.0, 0.0]]), jnp.asarray([[-0.5, -0.5]])
    action = jnp.tanh(mean)  # |a_0| = 0.99991
    log_pi_hat = tanh_gaussian_log_prob(mean, log_std, action)  # stored at sampling time
    in_action = sac_log_ratio(tanh_gaussian_log_prob(mean, log_std, action), log_pi_hat)
    in_u = sac_log_ratio(
        pre_tanh_log_prob(mean, log_std, action), log_pi_hat + tanh_log_det(action)
    )
    assert float(in_action[0]) > 6.0
    peak = float(jnp.sum(-log_std - 0.5 * math.log(2 * math.pi)))
    assert float(in_u[0]) <= peak + 1.0 + 1e-6  # beta = -1


def test_sac_alpha_loss_sign():
    cfg = make_config("sac", auto_entropy=True)
    _, _, alpha_loss = make_sac_losses(
        gaussian_actor_apply, critic_apply, ACT, gamma=cfg.gamma, biris=cfg.biris
    )
    logp = jnp.asarray([1.0, 3.0])  # entropy -2 < target -ACT = -2? mean(logp + target) = 0
    assert float(jax.grad(alpha_loss)(0.0, logp)) == pytest.approx(0.0, abs=1e-7)
    # entropy too low (logp high) -> gradient descent raises log_alpha
    assert float(jax.grad(alpha_loss)(0.0, logp + 1)) < 0


def _sac(cfg):
    return make_sac_losses(
        gaussian_actor_apply, critic_apply, ACT, gamma=cfg.gamma, biris=cfg.biris
    )


def _td3(cfg):
    return dict(
        gamma=cfg.gamma, policy_noise=cfg.policy_noise, noise_clip=cfg.noise_clip, biris=cfg.biris
    )


def det_actor_apply(p, obs):
    return jnp.tanh(obs @ p["M"])


def test_td3_critic_loss_hand_computed_and_noise_clip():
    cfg = make_config("td3", gamma=0.95, policy_noise=0.0)
    critic_loss, _ = make_td3_losses(det_actor_apply, critic_apply, **_td3(cfg))
    critic = twins(critic_params(5), critic_params(6))
    target = twins(critic_params(7), critic_params(8))
    key = jax.random.key(2)
    loss, aux = critic_loss(critic, target, ACTOR, BATCH, key)
    a2 = np.tanh(BATCH.next_obs @ np.asarray(ACTOR["M"]))
    tp = [jax.tree.map(lambda x, i=i: x[i], target) for i in range(2)]
    cp = [jax.tree.map(lambda x, i=i: x[i], critic) for i in range(2)]
    q_next = np.minimum(q_np(tp[0], BATCH.next_obs, a2), q_np(tp[1], BATCH.next_obs, a2))
    y = BATCH.reward + 0.95 * (1 - BATCH.terminated) * q_next
    td = [q_np(p, BATCH.obs, BATCH.action) - y for p in cp]
    assert float(loss) == pytest.approx(sum(np.mean(BATCH.weight * t**2) for t in td), rel=1e-5)

    # huge smoothing noise clipped at +-0.5, then the action clipped to [-1, 1]
    cfg = make_config("td3", gamma=0.95, policy_noise=100.0, noise_clip=0.5)
    critic_loss, _ = make_td3_losses(det_actor_apply, critic_apply, **_td3(cfg))
    loss, _ = critic_loss(critic, target, ACTOR, BATCH, key)
    eps = np.sign(np.asarray(jax.random.normal(key, BATCH.action.shape)))
    a2 = np.clip(np.tanh(BATCH.next_obs @ np.asarray(ACTOR["M"])) + 0.5 * eps, -1, 1)
    q_next = np.minimum(q_np(tp[0], BATCH.next_obs, a2), q_np(tp[1], BATCH.next_obs, a2))
    y = BATCH.reward + 0.95 * (1 - BATCH.terminated) * q_next
    td = [q_np(p, BATCH.obs, BATCH.action) - y for p in cp]
    assert float(loss) == pytest.approx(sum(np.mean(BATCH.weight * t**2) for t in td), rel=1e-5)


@pytest.mark.parametrize("sigma", [1.0, 0.1])
def test_td3_actor_loss_with_biris_is_the_gaussian_ratio(sigma):
    cfg = make_config("td3", biris_alpha=0.1, biris_sigma=sigma)
    _, actor_loss = make_td3_losses(det_actor_apply, critic_apply, **_td3(cfg))
    critic = twins(critic_params(5), critic_params(6))
    mu_hat = np.tanh(BATCH.obs @ np.array([[0.2, -0.1], [0.3, 0.3]], np.float32))
    stored = gaussian_log_density(BATCH.action, mu_hat, sigma)  # what explore() stores
    batch = BATCH._replace(behavior_logp=np.asarray(stored))
    loss, aux = actor_loss(ACTOR, critic, batch)
    mu = np.tanh(BATCH.obs @ np.asarray(ACTOR["M"]))
    log_ratio = gaussian_log_ratio(BATCH.action, mu, mu_hat, sigma=sigma)  # the paper's formula
    penalty = np.mean(np.abs(np.expm1(np.asarray(log_ratio, np.float64))))
    q1 = q_np(jax.tree.map(lambda x: x[0], critic), BATCH.obs, mu)
    assert float(aux["biris_penalty"]) == pytest.approx(penalty, rel=2e-4)
    assert float(loss) == pytest.approx(-np.mean(q1) + 0.1 * penalty, rel=2e-4)


def test_gaussian_and_uniform_densities():
    a = np.array([[0.3, -0.2]])
    mean = np.array([[0.1, 0.0]])
    expected = np.sum(stats.norm.logpdf(a, mean, 0.1))
    assert float(gaussian_log_density(a, mean, 0.1)[0]) == pytest.approx(expected, rel=1e-5)
    assert uniform_log_density(3) == pytest.approx(3 * math.log(0.5))
