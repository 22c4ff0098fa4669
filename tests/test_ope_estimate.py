"""biris.ope.estimate: the estimators' values, a bootstrap over episodes that covers the
exact value about as often as it claims, every input form, and bootstrap_ci's contract."""

import jax.numpy as jnp
import numpy as np
import pytest

from biris.data import from_episodes
from biris.ope import (
    ESTIMATORS,
    bootstrap_ci,
    effective_sample_size,
    estimate,
    ordinary_is,
    per_decision_is,
    trajectory_log_weights,
    weighted_is,
    weighted_per_decision_is,
)
from biris.ope.estimate import _resampled

FUNCTIONS = dict(
    zip(ESTIMATORS, [ordinary_is, weighted_is, per_decision_is, weighted_per_decision_is])
)
N_DATASETS = 200

# -- a 3-armed bandit: uniform behaviour, Bernoulli rewards -----------------------------
ARM_MEANS = np.array([0.2, 0.5, 0.8])
BANDIT_PI = np.array([0.2, 0.3, 0.5])
BANDIT_TRUTH = float(BANDIT_PI @ ARM_MEANS)


def bandit_datasets(n, seed=0):
    """``N_DATASETS`` data sets of ``n`` one-step episodes, shape (D, n, 1) each."""
    rng = np.random.default_rng(seed)
    arms = rng.integers(0, 3, (N_DATASETS, n, 1))
    rewards = (rng.random(arms.shape) < ARM_MEANS[arms]).astype(np.float64)
    return np.log(BANDIT_PI[arms]), np.full(arms.shape, np.log(1 / 3)), rewards


# -- a 2-state, 2-action MDP over 4 steps: exact J by a forward pass -------------------
SWITCH = 0.8  # action 1 moves to the other state with this probability, action 0 stays
REWARD = np.array([[0.0, 1.0], [2.0, -1.0]])  # r(s, a)
MDP_PI = np.array([[0.3, 0.7], [0.6, 0.4]])  # pi(a | s)
MDP_PI_HAT = np.array([[0.5, 0.5], [0.5, 0.5]])
HORIZON, GAMMA = 4, 0.9


def transition():
    p = np.zeros((2, 2, 2))  # p[s, a, s']
    for s in range(2):
        p[s, 0, s] = 1.0
        p[s, 1, 1 - s], p[s, 1, s] = SWITCH, 1 - SWITCH
    return p


def mdp_truth() -> float:
    dist, total = np.array([1.0, 0.0]), 0.0
    p = transition()
    for t in range(HORIZON):
        joint = dist[:, None] * MDP_PI  # (s, a)
        total += GAMMA**t * float(np.sum(joint * REWARD))
        dist = np.einsum("sa,sax->x", joint, p)
    return total


def mdp_datasets(n, seed=1):
    """``N_DATASETS`` data sets of ``n`` episodes of pi_hat, shape (D, n, HORIZON) each."""
    rng = np.random.default_rng(seed)
    shape = (N_DATASETS, n)
    s = np.zeros(shape, np.int64)
    target, behavior, rewards = (np.zeros((*shape, HORIZON)) for _ in range(3))
    for t in range(HORIZON):
        a = (rng.random(shape) < MDP_PI_HAT[s, 1]).astype(np.int64)
        target[..., t] = np.log(MDP_PI[s, a])
        behavior[..., t] = np.log(MDP_PI_HAT[s, a])
        rewards[..., t] = REWARD[s, a]
        moves = (a == 1) & (rng.random(shape) < SWITCH)
        s = np.where(moves, 1 - s, s)
    return target, behavior, rewards


def coverage(datasets, truth, estimator, gamma):
    hits = [
        est.ci_low <= truth <= est.ci_high
        for est in (
            estimate(t, b, r, estimator=estimator, gamma=gamma, seed=k)
            for k, (t, b, r) in enumerate(zip(*datasets))
        )
    ]
    return float(np.mean(hits))


@pytest.mark.parametrize("estimator", ["is", "wis"])
def test_bandit_ci_covers_the_truth_about_95_percent(estimator):
    cov = coverage(bandit_datasets(200), BANDIT_TRUTH, estimator, 1.0)
    assert 0.90 <= cov <= 0.99, cov


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_mdp_ci_covers_the_exact_value_about_95_percent(estimator):
    cov = coverage(mdp_datasets(200), mdp_truth(), estimator, GAMMA)
    assert 0.90 <= cov <= 0.99, cov


def test_mdp_truth_is_the_mean_of_many_on_policy_returns():
    """The exact value the coverage is judged against: pi's own episodes (ratio 1)."""
    rng = np.random.default_rng(2)
    n, total = 200_000, np.zeros(200_000)
    s, p = np.zeros(n, np.int64), transition()
    for t in range(HORIZON):
        a = (rng.random(n) < MDP_PI[s, 1]).astype(np.int64)
        total += GAMMA**t * REWARD[s, a]
        s = np.where(rng.random(n) < p[s, a, 1 - s], 1 - s, s)
    assert abs(total.mean() - mdp_truth()) < 4 * total.std() / np.sqrt(n)


def hand_data():
    rng = np.random.default_rng(5)
    lengths = np.array([3, 1, 4, 2, 4])
    target = np.log(rng.uniform(0.1, 0.9, (5, 4)))
    behavior = np.log(rng.uniform(0.1, 0.9, (5, 4)))
    rewards = rng.normal(size=(5, 4))
    return target, behavior, rewards, lengths


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_value_and_ess_are_the_estimators(estimator):
    t, b, r, lengths = hand_data()
    est = estimate(t, b, r, lengths, estimator=estimator, gamma=0.9, ci=None)
    want = float(FUNCTIONS[estimator](t, b, r, lengths=lengths, discount=0.9))
    assert est.value == want
    assert est.ess == float(effective_sample_size(trajectory_log_weights(t, b, lengths=lengths)))
    assert est.n_episodes == 5 and est.estimator == estimator and est.confidence is None
    assert np.isnan(est.ci_low) and np.isnan(est.ci_high)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_a_resample_is_the_estimator_on_the_episodes_it_drew(estimator):
    t, b, r, lengths = hand_data()
    draws = np.array([[0, 0, 2, 4, 4], [3, 3, 3, 3, 3], [0, 1, 2, 3, 4]], np.int32)
    mask = np.arange(4)[None, :] < lengths[:, None]
    data = (x.astype(np.float32) for x in (t, b, r))
    got = _resampled(draws, *data, mask, estimator=estimator, discount=0.9, batch=2)
    for idx, value in zip(draws, np.asarray(got)):
        want = FUNCTIONS[estimator](t[idx], b[idx], r[idx], lengths=lengths[idx], discount=0.9)
        assert value == pytest.approx(float(want), rel=1e-5, abs=1e-6)


def test_every_input_form_gives_the_same_estimate():
    t, b, r, lengths = hand_data()
    ragged = [[x[i, :n] for i, n in enumerate(lengths)] for x in (t, b, r)]
    episodes = from_episodes(
        [
            {
                "observations": np.zeros((n, 1)),
                "actions": np.zeros((n, 1)),
                "rewards": rr,
                "behavior_logp": bb,
            }
            for n, bb, rr in zip(lengths, ragged[1], ragged[2])
        ]
    )
    target = episodes.log_prob(lambda o, a: np.concatenate(ragged[0]))
    ref = estimate(t, b, r, lengths)
    forms = [
        estimate(*ragged),  # lists of episodes
        estimate(*(list(map(list, x)) for x in ragged)),  # lists of lists
        estimate(*(jnp.asarray(x) for x in (t, b, r)), jnp.asarray(lengths)),  # JAX
        estimate(ragged[0], b, r, lengths),  # a list beside padded arrays
        estimate(target, episodes.behavior_logp, episodes.rewards, episodes.lengths),
    ]
    for est in forms:
        assert est.n_episodes == 5
        assert est.value == pytest.approx(ref.value, rel=1e-6)
        assert est.ci == pytest.approx(ref.ci, rel=1e-5)
    full = estimate(t, b, r)  # no lengths: every episode has the whole horizon
    assert full.value == pytest.approx(float(weighted_is(t, b, r)), rel=1e-6)


def test_the_same_seed_repeats_and_another_differs():
    t, b, r, lengths = hand_data()
    a = estimate(t, b, r, lengths, seed=3)
    assert estimate(t, b, r, lengths, seed=3) == a
    assert estimate(t, b, r, lengths, seed=4).ci != a.ci
    assert a.ci_low <= a.value <= a.ci_high
    wide = estimate(t, b, r, lengths, seed=3, ci=0.99)
    assert wide.ci_low <= a.ci_low and a.ci_high <= wide.ci_high


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"estimator": "dr"}, "estimator must be one of is, wis, pdis, wpdis, got 'dr'"),
        ({"gamma": 0.0}, r"gamma must be in \(0, 1\], got 0"),
        ({"ci": 1.0}, r"ci must be in \(0, 1\), got 1"),
        ({"n_boot": 0}, "n_boot must be an integer >= 1"),
        ({"seed": -1}, "seed must be an integer >= 0"),
        ({"lengths": [3, 1, 4, 2]}, r"lengths must be 5 integers .* shape \(4,\)"),
        ({"lengths": [3, 0, 4, 2, 4]}, r"lengths must lie in \[1, 4\]"),
        ({"lengths": [3.0, 1, 4, 2, 4]}, "lengths must be 5 integers"),
        ({"rewards": np.zeros((4, 4))}, "must hold as many episodes"),
        ({"rewards": np.zeros((5, 3))}, "must have one horizon T"),
        ({"rewards": np.zeros(5)}, r"rewards must be an \(n_episodes, horizon\) array"),
        ({"rewards": []}, "rewards must hold at least one episode"),
        (
            {
                "target_logp": np.zeros((0, 4)),
                "behavior_logp": np.zeros((0, 4)),
                "rewards": np.zeros((0, 4)),
                "lengths": None,
            },
            "hold no episode",
        ),
        ({"rewards": [np.zeros((2, 2))] * 5}, "one 1-D sequence per episode, got episode 0"),
        ({"target_logp": [[0.0]] * 5, "lengths": None}, "episode 0 has 1 steps in target_logp"),
        ({"behavior_logp": np.full((5, 4), np.nan)}, "behavior_logp contains NaN"),
    ],
)
def test_bad_input_is_named(kwargs, match):
    t, b, r, lengths = hand_data()
    args = {"target_logp": t, "behavior_logp": b, "rewards": r, "lengths": lengths, **kwargs}
    if isinstance(args["target_logp"], list):
        args["behavior_logp"] = [row[:3] for row in b]
    with pytest.raises(ValueError, match=match):
        estimate(**args)


def test_one_episode_has_a_value_but_no_ci():
    with pytest.raises(ValueError, match="at least 2 episodes, got 1; pass ci=None"):
        estimate([[0.0, 0.1]], [[0.0, 0.0]], [[1.0, 2.0]])
    assert estimate([[0.0]], [[0.0]], [[1.5]], ci=None).value == 1.5


def test_bootstrap_ci_takes_plain_and_vectorised_statistics():
    rng = np.random.default_rng(0)
    w, x = rng.uniform(0.1, 2.0, 40), rng.normal(size=40)
    vectorised = bootstrap_ci(lambda a, axis=-1: np.mean(a, axis=axis), x, n_resamples=999)
    assert bootstrap_ci(lambda a: float(np.mean(a)), x, n_resamples=999) == vectorised
    assert bootstrap_ci(np.mean, x, n_resamples=999) == vectorised
    lo, hi = bootstrap_ci(lambda w, r: np.sum(w * r) / np.sum(w), w, x, n_resamples=999)
    assert lo < np.sum(w * x) / np.sum(w) < hi


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda x: bootstrap_ci(lambda a: a, x), r"statistic\(\*samples\) -> one number; .*"),
        (
            lambda x: bootstrap_ci(lambda a, axis: float(np.mean(a)), x),
            r"statistic\(\*samples, axis\) reducing along axis .* returned shape \(\)",
        ),
        (lambda x: bootstrap_ci(lambda a, b: a, x), "calling it failed: TypeError"),
        (lambda x: bootstrap_ci(3.0, x), "statistic must be a function"),
        (lambda x: bootstrap_ci(np.mean), "at least one sample"),
        (lambda x: bootstrap_ci(np.mean, x[:, None]), r"sample 0 must be a 1-D array"),
        (lambda x: bootstrap_ci(np.mean, x, x[:5]), r"one length .* \[10, 5\]"),
        (lambda x: bootstrap_ci(np.mean, x[:1]), "at least 2 runs, got 1"),
        (lambda x: bootstrap_ci(np.mean, np.full(3, np.nan)), "sample 0 contains NaN"),
    ],
)
def test_bootstrap_ci_names_a_statistic_of_the_wrong_form(call, match):
    with pytest.raises(ValueError, match=match):
        call(np.arange(10.0))
