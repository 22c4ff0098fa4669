"""Estimators against hand computation, identities, exact enumeration and extreme inputs."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp as np_logsumexp

from biris.ope import (
    effective_sample_size,
    log_ordinary_is,
    log_per_decision_is,
    ordinary_is,
    per_decision_is,
    trajectory_log_weights,
    weighted_is,
    weighted_per_decision_is,
)

ESTIMATORS = [ordinary_is, weighted_is, per_decision_is, weighted_per_decision_is]


def hand_case():
    # Two trajectories; the second has length 1 (padded). Ratios: traj 0: 2, 0.5; traj 1: 3.
    target = np.log([[0.4, 0.1], [0.6, 0.9]])
    behavior = np.log([[0.2, 0.2], [0.2, 0.9]])
    rewards = np.array([[1.0, 2.0], [4.0, 99.0]])
    lengths = np.array([2, 1])
    return target, behavior, rewards, lengths


def test_hand_computed_values_with_discount():
    t, b, r, lengths = hand_case()
    g = 0.5
    # R_0 = 1 + 0.5*2 = 2, w_0 = 1; R_1 = 4, w_1 = 3
    assert float(ordinary_is(t, b, r, lengths=lengths, discount=g)) == pytest.approx((2 + 12) / 2)
    assert float(weighted_is(t, b, r, lengths=lengths, discount=g)) == pytest.approx(14 / 4)
    # PDIS: traj 0: 2*1 + 0.5 * (2*0.5)*2 = 3; traj 1: 3*4 = 12
    assert float(per_decision_is(t, b, r, lengths=lengths, discount=g)) == pytest.approx(7.5)
    # WPDIS: t=0: (2*1 + 3*4)/(2+3) = 2.8; t=1: 0.5 * (1*2 + 3*0)/(1 + 3) = 0.25
    value = float(weighted_per_decision_is(t, b, r, lengths=lengths, discount=g))
    assert value == pytest.approx(3.05, rel=1e-6)


def test_mask_equals_lengths_and_padding_is_ignored():
    t, b, r, lengths = hand_case()
    mask = np.arange(2)[None, :] < lengths[:, None]
    t2, b2, r2 = t.copy(), b.copy(), r.copy()
    t2[1, 1], b2[1, 1], r2[1, 1] = np.nan, np.inf, np.nan  # garbage in padding
    for est in ESTIMATORS:
        a = float(est(t, b, r, lengths=lengths))
        assert float(est(t2, b2, r2, mask=mask)) == pytest.approx(a, rel=1e-6)


def test_all_ratios_one_gives_on_policy_mean():
    rng = np.random.default_rng(0)
    logp = np.log(rng.uniform(0.1, 1.0, (7, 5)))
    r = rng.uniform(0, 1, (7, 5))
    lengths = rng.integers(1, 6, 7)
    mask = np.arange(5)[None, :] < lengths[:, None]
    mean_return = (r * mask).sum(1).mean()
    for est in ESTIMATORS:
        assert float(est(logp, logp, r, lengths=lengths)) == pytest.approx(mean_return, rel=1e-5)
    assert float(effective_sample_size(trajectory_log_weights(logp, logp))) == pytest.approx(7)


def small_mdp_trajectories():
    """All trajectories of a 2-state episodic MDP (horizon 3, action 1 in state 1 ends it).

    Returns per-trajectory arrays padded to length 3 plus each trajectory's probability
    under the behaviour policy; the target policy differs from the behaviour.
    """
    behavior = np.array([[0.3, 0.7], [0.6, 0.4]])
    target = np.array([[0.8, 0.2], [0.1, 0.9]])
    reward = np.array([[0.0, 1.0], [0.5, 2.0]])
    step = lambda s, a: (s + a) % 2  # noqa: E731
    trajs = []
    for actions in itertools.product([0, 1], repeat=3):
        s, states, acts = 0, [], []
        for a in actions:
            states.append(s)
            acts.append(a)
            if s == 1 and a == 1:
                break
            s = step(s, a)
        key = tuple(zip(states, acts))
        if key not in [tr for tr, _ in trajs]:
            trajs.append((key, len(states)))
    rows = []
    for key, n in trajs:
        sa = list(key) + [(0, 0)] * (3 - n)
        lt = [np.log(target[s, a]) for s, a in sa]
        lb = [np.log(behavior[s, a]) for s, a in sa]
        rw = [reward[s, a] for s, a in sa]
        p_hat = np.prod([behavior[s, a] for s, a in key])
        p_pi = np.prod([target[s, a] for s, a in key])
        rows.append((lt, lb, rw, n, p_hat, p_pi))
    lt, lb, rw, n, p_hat, p_pi = map(np.array, zip(*rows))
    return lt, lb, rw, n, p_hat, p_pi


@pytest.mark.parametrize("discount", [1.0, 0.9])
def test_is_and_pdis_unbiased_by_enumeration(discount):
    lt, lb, rw, n, p_hat, p_pi = small_mdp_trajectories()
    assert p_hat.sum() == pytest.approx(1.0) and p_pi.sum() == pytest.approx(1.0)
    gammas = discount ** np.arange(3)
    mask = np.arange(3)[None, :] < n[:, None]
    true_j = float(p_pi @ (rw * mask * gammas).sum(1))
    for est in (ordinary_is, per_decision_is):

        def one(a, b, c, k, est=est):
            return est(a[None], b[None], c[None], lengths=k[None], discount=discount)

        single = jax.vmap(one)
        values = np.asarray(single(lt, lb, rw, n), dtype=np.float64)
        assert float(p_hat @ values) == pytest.approx(true_j, rel=1e-5)


def test_extreme_log_ratios_50_by_1024():
    rng = np.random.default_rng(1)
    n, horizon = 50, 1024
    log_ratio = rng.uniform(-5, 5, (n, horizon))
    target, behavior = log_ratio, np.zeros((n, horizon))
    rewards = rng.uniform(0, 1, (n, horizon))
    lengths = rng.integers(1, horizon + 1, n)
    mask = np.arange(horizon)[None, :] < lengths[:, None]
    lr = np.where(mask, log_ratio, 0.0)
    rw = np.where(mask, rewards, 0.0)
    # float64 references written independently
    lw = lr.sum(1)
    w = np.exp(lw - lw.max())
    wis_ref = (w / w.sum()) @ rw.sum(1)
    cum = np.cumsum(lr, axis=1)
    wn = np.exp(cum - cum.max(0))
    wpdis_ref = ((wn / wn.sum(0)) * rw).sum()
    ess_ref = np.exp(2 * np_logsumexp(lw) - np_logsumexp(2 * lw))
    log_is_ref = np_logsumexp(lw, b=rw.sum(1)) - np.log(n)
    log_pdis_ref = np_logsumexp(cum, b=rw) - np.log(n)

    wis = float(weighted_is(target, behavior, rewards, lengths=lengths))
    wpdis = float(weighted_per_decision_is(target, behavior, rewards, lengths=lengths))
    ess = float(effective_sample_size(trajectory_log_weights(target, behavior, lengths=lengths)))
    for v in (wis, wpdis, ess):
        assert np.isfinite(v)
    assert wis == pytest.approx(wis_ref, rel=1e-4)
    assert wpdis == pytest.approx(wpdis_ref, rel=1e-3)
    assert ess == pytest.approx(ess_ref, rel=1e-3)
    log_abs, sign = log_ordinary_is(target, behavior, rewards, lengths=lengths)
    assert float(sign) == 1.0 and float(log_abs) == pytest.approx(log_is_ref, rel=1e-5)
    log_abs, sign = log_per_decision_is(target, behavior, rewards, lengths=lengths)
    assert float(sign) == 1.0 and float(log_abs) == pytest.approx(log_pdis_ref, rel=1e-5)
    assert log_is_ref > 100  # beyond float32 range: the plain estimate is inf, never NaN
    plain = float(ordinary_is(target, behavior, rewards, lengths=lengths))
    assert plain == np.inf


def test_negative_returns_give_signed_log_result():
    t = np.array([[3.0], [0.0]])
    b = np.zeros((2, 1))
    r = np.array([[-1.0], [0.5]])
    log_abs, sign = log_ordinary_is(t, b, r)
    expected = (np.exp(3.0) * -1 + 0.5) / 2
    assert float(sign) == -1.0
    assert float(log_abs) == pytest.approx(np.log(-expected), rel=1e-6)
    assert float(ordinary_is(t, b, r)) == pytest.approx(expected, rel=1e-6)


def test_zero_target_probability_is_a_zero_weight():
    t = np.array([[-np.inf], [0.0]])
    b = np.log([[0.5], [0.5]])
    r = np.array([[10.0], [1.0]])
    assert float(weighted_is(t, b, r)) == pytest.approx(1.0)
    assert float(ordinary_is(t, b, r)) == pytest.approx(1.0)  # (0*10 + 2*1)/2
    all_zero = np.full((2, 1), -np.inf)
    assert float(weighted_is(all_zero, b, r)) == 0.0
    assert float(effective_sample_size(trajectory_log_weights(all_zero, b))) == 0.0


def test_gradients_match_finite_differences():
    rng = np.random.default_rng(2)
    behavior = np.log(np.full((6, 4), 0.5))
    rewards = rng.uniform(0, 1, (6, 4))
    lengths = np.array([4, 3, 2, 4, 1, 4])

    def objective(theta, est):
        logp = jax.nn.log_sigmoid(theta)
        return est(logp, behavior, rewards, lengths=lengths)

    theta = jnp.asarray(rng.normal(size=(6, 4)), dtype=jnp.float32)
    direction = jnp.asarray(rng.normal(size=(6, 4)), dtype=jnp.float32)
    for est in ESTIMATORS:
        grad = jax.grad(objective)(theta, est)
        assert bool(jnp.all(jnp.isfinite(grad)))
        h = 1e-2
        fd = (objective(theta + h * direction, est) - objective(theta - h * direction, est)) / (
            2 * h
        )
        assert float(jnp.sum(grad * direction)) == pytest.approx(float(fd), rel=2e-2, abs=1e-4)


def test_jit_and_vmap():
    rng = np.random.default_rng(3)
    t = jnp.asarray(rng.normal(size=(5, 3, 4)))
    b = jnp.zeros((5, 3, 4))
    r = jnp.ones((5, 3, 4))
    batched = jax.jit(jax.vmap(lambda x, y, z: weighted_is(x, y, z)))(t, b, r)
    assert batched.shape == (5,)
    assert float(batched[0]) == pytest.approx(float(weighted_is(t[0], b[0], r[0])), rel=1e-6)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 6),
    horizon=st.sampled_from([1, 4, 9]),
    scale=st.sampled_from([0.1, 5.0, 60.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_properties_shapes_masks_extremes(n, horizon, scale, seed):
    rng = np.random.default_rng(seed)
    t = rng.uniform(-scale, scale, (n, horizon))
    b = np.zeros((n, horizon))
    r = rng.uniform(0, 1, (n, horizon))
    lengths = rng.integers(1, horizon + 1, n)
    mask = np.arange(horizon)[None, :] < lengths[:, None]
    returns = (r * mask).sum(1)
    wis = float(weighted_is(t, b, r, lengths=lengths))
    assert returns.min() - 1e-4 <= wis <= returns.max() + 1e-4  # a convex combination
    wpdis = float(weighted_per_decision_is(t, b, r, lengths=lengths))
    assert np.isfinite(wpdis) and 0 <= wpdis <= horizon + 1e-4
    ess = float(effective_sample_size(trajectory_log_weights(t, b, lengths=lengths)))
    assert 1 - 1e-4 <= ess <= n + 1e-4
    for log_est in (log_ordinary_is, log_per_decision_is):
        log_abs, sign = log_est(t, b, r, lengths=lengths)
        assert np.isfinite(float(log_abs)) and float(sign) == 1.0
    for est in (ordinary_is, per_decision_is):
        assert not np.isnan(float(est(t, b, r, lengths=lengths)))
    # masked entries are ignored: the same value as a float64 reference on the valid steps
    log_w = np.where(mask, t, 0.0).sum(1)
    log_ref = np_logsumexp(log_w, b=returns) - np.log(n)
    assert float(log_ordinary_is(t, b, r, mask=mask)[0]) == pytest.approx(
        log_ref, rel=1e-4, abs=1e-4
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(behavior_logp=np.zeros((2, 4))), "behavior_logp must have the shape"),
        (dict(rewards=np.zeros((3, 3))), "rewards must have the shape"),
        (dict(target_logp=np.zeros(3)), "target_logp must have shape"),
        (
            dict(
                target_logp=np.zeros((0, 3)),
                behavior_logp=np.zeros((0, 3)),
                rewards=np.zeros((0, 3)),
            ),
            "empty batch",
        ),
        (dict(target_logp=np.array([[np.nan, 0, 0]] * 2)), "target_logp contains NaN"),
        (dict(rewards=np.array([[np.nan, 0, 0]] * 2)), "rewards contains NaN"),
        (dict(behavior_logp=np.array([[-np.inf, 0, 0]] * 2)), "behavior_logp contains -inf"),
        (dict(discount=0.0), "discount must be in"),
        (dict(discount=1.5), "discount must be in"),
        (dict(lengths=np.array([1, 4])), "lengths must lie in"),
        (dict(lengths=np.array([1, 2, 3])), "lengths must have shape"),
        (dict(lengths=np.array([1, 2]), mask=np.ones((2, 3))), "either mask or lengths"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(
        target_logp=np.zeros((2, 3)), behavior_logp=np.zeros((2, 3)), rewards=np.ones((2, 3))
    )
    args.update(kwargs)
    for est in ESTIMATORS:
        with pytest.raises(ValueError, match=match):
            est(**args)


def test_ess_bad_input():
    with pytest.raises(ValueError, match="empty batch"):
        effective_sample_size(np.zeros(0))
    with pytest.raises(ValueError, match="shape"):
        effective_sample_size(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="NaN"):
        effective_sample_size(np.array([0.0, np.nan]))


def test_from_weights_forms_agree_with_per_step_forms():
    from biris.ope import (
        log_ordinary_is_from_weights,
        ordinary_is_from_weights,
        weighted_is_from_weights,
    )

    t, b, r, lengths = hand_case()
    log_w = trajectory_log_weights(t, b, lengths=lengths)
    returns = (r * (np.arange(2)[None, :] < lengths[:, None])).sum(1)
    assert float(ordinary_is_from_weights(log_w, returns)) == pytest.approx(
        float(ordinary_is(t, b, r, lengths=lengths)), rel=1e-6
    )
    assert float(weighted_is_from_weights(log_w, returns)) == pytest.approx(
        float(weighted_is(t, b, r, lengths=lengths)), rel=1e-6
    )
    la, sg = log_ordinary_is_from_weights(log_w, returns)
    assert float(sg) == 1.0
    with pytest.raises(ValueError, match="returns must have the shape"):
        ordinary_is_from_weights(log_w, returns[:1])
    with pytest.raises(ValueError, match="returns contains NaN"):
        weighted_is_from_weights(log_w, np.array([np.nan, 1.0]))


def test_masked_from_weights_equal_the_subset():
    from biris.ope import ordinary_is_from_weights, weighted_is_from_weights
    from biris.regularizers import biris_penalty_from_weights

    rng = np.random.default_rng(5)
    log_w = rng.normal(0, 2, 8)
    returns = rng.uniform(0, 1, 8)
    mask = np.array([True] * 5 + [False] * 3)
    garbage_w, garbage_r = log_w.copy(), returns.copy()
    garbage_w[5:], garbage_r[5:] = np.nan, np.nan  # padding may hold anything
    for fn in (ordinary_is_from_weights, weighted_is_from_weights):
        assert float(fn(garbage_w, garbage_r, mask=mask)) == pytest.approx(
            float(fn(log_w[:5], returns[:5])), rel=1e-5
        )
    assert float(biris_penalty_from_weights(garbage_w, mask=mask)) == pytest.approx(
        float(biris_penalty_from_weights(log_w[:5])), rel=1e-5
    )
    with pytest.raises(ValueError, match="mask selects no trajectory"):
        ordinary_is_from_weights(log_w, returns, mask=np.zeros(8, bool))
    with pytest.raises(ValueError, match="mask must have the shape"):
        weighted_is_from_weights(log_w, returns, mask=mask[:3])
