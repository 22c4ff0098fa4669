"""BIRIS terms against hand computation and closed forms."""

import jax
import numpy as np
import pytest
from scipy import stats

from biris.regularizers import (
    biris_loss,
    biris_penalty,
    gaussian_log_ratio,
    sac_log_ratio,
    state_biris_penalty,
)


def test_penalty_zero_when_policies_equal():
    logp = np.log(np.random.default_rng(0).uniform(0.05, 1, (8, 30)))
    assert float(biris_penalty(logp, logp, lengths=np.arange(1, 9))) == 0.0
    assert float(state_biris_penalty(np.zeros(17))) == 0.0


def test_trajectory_penalty_hand_computed():
    target = np.log([[0.4, 0.1], [0.6, 0.9]])
    behavior = np.log([[0.2, 0.2], [0.2, 0.9]])
    # ratios: traj 0 = 2 * 0.5 = 1 -> 0; traj 1 (length 1) = 3 -> 2
    assert float(biris_penalty(target, behavior, lengths=[2, 1])) == pytest.approx(1.0, rel=1e-6)
    assert float(biris_penalty(target, behavior)) == pytest.approx((0 + 2) / 2, rel=1e-6)


def test_state_penalty_hand_computed_and_masked():
    lr = np.log([2.0, 0.5, 1.0, 9.0])
    assert float(state_biris_penalty(lr)) == pytest.approx((1 + 0.5 + 0 + 8) / 4, rel=1e-6)
    mask = [True, True, True, False]
    assert float(state_biris_penalty(lr, mask=mask)) == pytest.approx(0.5, rel=1e-6)


def test_penalty_is_infinite_not_nan_beyond_float_range():
    assert float(biris_penalty(np.full((1, 200), 5.0), np.zeros((1, 200)))) == np.inf
    g = jax.grad(lambda x: state_biris_penalty(x))(np.array([0.3, -0.2]))
    np.testing.assert_allclose(np.asarray(g), [np.exp(0.3) / 2, -np.exp(-0.2) / 2], rtol=1e-5)


def test_sac_log_ratio_clip():
    log_pi = np.array([0.5, -3.0, 1.2])
    log_hat = np.array([0.5, -3.0, -0.4])
    np.testing.assert_allclose(sac_log_ratio(log_pi, log_hat, clip=False), [0, 0, 1.6], rtol=1e-6)
    # clip to [-1, 0]: 0.5 -> 0, -3 -> -1, -0.4 stays
    np.testing.assert_allclose(
        sac_log_ratio(log_pi, log_hat, beta=-1.0), [0.5, -2.0, 1.6], rtol=1e-6
    )
    # with log pi_hat > 0 the clipped "ratio" is pi itself, even when pi == pi_hat
    assert float(np.exp(sac_log_ratio(np.array([2.0]), np.array([2.0])))[0]) == pytest.approx(
        np.exp(2.0), rel=1e-6
    )


@pytest.mark.parametrize("sigma", [1.0, 0.1, 0.37])
def test_gaussian_ratio_matches_density_ratio(sigma):
    rng = np.random.default_rng(1)
    mu, mu_hat = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    a = mu_hat + sigma * rng.normal(size=(5, 3))
    cov = sigma**2 * np.eye(3)
    ref = [
        stats.multivariate_normal(mu[i], cov).logpdf(a[i])
        - stats.multivariate_normal(mu_hat[i], cov).logpdf(a[i])
        for i in range(5)
    ]
    np.testing.assert_allclose(gaussian_log_ratio(a, mu, mu_hat, sigma=sigma), ref, rtol=2e-4)
    assert np.all(np.asarray(gaussian_log_ratio(a, mu_hat, mu_hat, sigma=sigma)) == 0.0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: biris_loss(1.0, 0.5, alpha=-0.1), "alpha must be in"),
        (lambda: sac_log_ratio(np.zeros(2), np.zeros(2), beta=0.5), "beta must be in"),
        (lambda: sac_log_ratio(np.zeros(2), np.zeros(3)), "log_pi_hat must have the shape"),
        (lambda: sac_log_ratio(np.array([np.nan]), np.zeros(1)), "log_pi contains NaN"),
        (
            lambda: gaussian_log_ratio(
                np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), sigma=0.0
            ),
            "sigma must be in",
        ),
        (lambda: gaussian_log_ratio(np.zeros(2), np.zeros(3), np.zeros(2)), "one shape"),
        (lambda: state_biris_penalty(np.zeros(0)), "empty batch"),
        (lambda: state_biris_penalty(np.zeros(2), mask=[False, False]), "selects no entries"),
        (lambda: biris_penalty(np.zeros((2, 2)), np.zeros((3, 2))), "behavior_logp must have"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_biris_loss():
    assert float(biris_loss(1.0, 0.5, alpha=0.1)) == pytest.approx(1.05)
    assert float(biris_loss(1.0, 0.5, alpha=0.0)) == 1.0


def test_penalty_from_weights_matches():
    from biris.regularizers import biris_penalty_from_weights

    target = np.log([[0.4, 0.1], [0.6, 0.9]])
    behavior = np.log([[0.2, 0.2], [0.2, 0.9]])
    log_w = np.log([1.0, 3.0])
    assert float(biris_penalty_from_weights(log_w)) == pytest.approx(
        float(biris_penalty(target, behavior, lengths=[2, 1])), rel=1e-6
    )
    with pytest.raises(ValueError, match="log_weights must have shape"):
        biris_penalty_from_weights(np.zeros((2, 2)))


def test_masked_penalty_gradient_ignores_huge_padding():
    from biris.regularizers import biris_penalty_from_weights

    log_w = np.array([0.1, -0.2, 500.0])
    mask = np.array([True, True, False])
    g = jax.grad(lambda x: biris_penalty_from_weights(x, mask=mask))(log_w)
    assert np.all(np.isfinite(np.asarray(g))) and float(g[2]) == 0.0
    from biris.ope import ordinary_is_from_weights, weighted_is_from_weights

    r = np.array([1.0, 0.5, 0.0])
    for est in (ordinary_is_from_weights, weighted_is_from_weights):
        g = jax.grad(lambda x, est=est: est(x, r, mask=mask))(log_w)
        assert np.all(np.isfinite(np.asarray(g))) and float(g[2]) == 0.0
