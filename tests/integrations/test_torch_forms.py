"""The torch forms of the BIRIS ratios, penalty and densities equal the JAX ones (within 1e-5
on random inputs, the clip's edges and saturated actions included)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from biris import regularizers as jx  # noqa: E402
from biris.agents import networks  # noqa: E402
from biris.agents.sac import sac_biris_log_densities as jax_sac_densities  # noqa: E402
from biris.integrations import torch_forms as th  # noqa: E402


def t(x):
    return torch.as_tensor(np.asarray(x, np.float32))


def close(a, b, **kw):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5, **kw)


@pytest.mark.parametrize("beta", [-1.0, -0.5, -10.0, 0.0])
@pytest.mark.parametrize("clip", [True, False])
def test_sac_log_ratio_with_the_clips_edges(beta, clip):
    rng = np.random.default_rng(0)
    log_pi = rng.normal(0, 2, 64).astype(np.float32)
    edges = [beta, 0.0, beta - 1e-4, beta + 1e-4, -1e-4, 1e-4, beta - 5, 5.0]
    log_pi_hat = np.concatenate([rng.normal(-0.5, 2, 56), edges]).astype(np.float32)
    close(
        th.sac_log_ratio(t(log_pi), t(log_pi_hat), beta=beta, clip=clip),
        jx.sac_log_ratio(log_pi, log_pi_hat, beta=beta, clip=clip),
    )


@pytest.mark.parametrize("sigma", [1.0, 0.1, 2.5])
def test_gaussian_log_ratio(sigma):
    rng = np.random.default_rng(1)
    a, mu, mu_hat = (rng.uniform(-1, 1, (32, 3)).astype(np.float32) for _ in range(3))
    close(
        th.gaussian_log_ratio(t(a), t(mu), t(mu_hat), sigma=sigma),
        jx.gaussian_log_ratio(a, mu, mu_hat, sigma=sigma),
    )


def test_state_biris_penalty_with_and_without_mask():
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1.5, (16, 8)).astype(np.float32)
    mask = rng.random((16, 8)) < 0.6
    close(th.state_biris_penalty(t(x)), jx.state_biris_penalty(x))
    close(th.state_biris_penalty(t(x), mask=mask), jx.state_biris_penalty(x, mask=mask))
    x[~mask] = 500.0  # masked-out overflow changes nothing, also the gradient
    close(th.state_biris_penalty(t(x), mask=mask), jx.state_biris_penalty(x, mask=mask))
    xt = t(x).requires_grad_()
    th.state_biris_penalty(xt, mask=mask).backward()
    assert torch.isfinite(xt.grad).all() and not xt.grad[~torch.as_tensor(mask)].any()
    big = np.array([0.0, 100.0], np.float32)  # exp overflows: +inf in both, not NaN
    assert float(th.state_biris_penalty(t(big))) == float(jx.state_biris_penalty(big)) == np.inf


def test_densities_match_the_agents_including_saturated_actions():
    rng = np.random.default_rng(3)
    mean = rng.normal(0, 1, (40, 2)).astype(np.float32)
    log_std = rng.uniform(-3, 1, (40, 2)).astype(np.float32)
    action = np.tanh(rng.normal(0, 2, (40, 2))).astype(np.float32)
    action[:4] = [[1.0, -1.0], [0.9999999, 0.5], [-0.999999, 0.0], [1 - 1e-6, -1 + 1e-6]]
    close(
        th.tanh_gaussian_log_prob(t(mean), t(log_std), t(action)),
        networks.tanh_gaussian_log_prob(mean, log_std, action),
    )
    close(
        th.pre_tanh_log_prob(t(mean), t(log_std), t(action)),
        networks.pre_tanh_log_prob(mean, log_std, action),
    )
    close(th.tanh_log_det(t(action)), networks.tanh_log_det(action))
    close(
        th.gaussian_log_density(t(action), t(mean), 0.3),
        networks.gaussian_log_density(action, mean, 0.3),
    )
    assert th.uniform_log_density(3) == networks.uniform_log_density(3)
    logp_hat = rng.normal(-1, 1, 40).astype(np.float32)
    for space in ("action", "pre-tanh"):
        ours = th.sac_biris_log_densities(t(mean), t(log_std), t(action), t(logp_hat), space)
        theirs = jax_sac_densities(mean, log_std, action, logp_hat, space)
        for a, b in zip(ours, theirs):
            close(a, b)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: th.sac_log_ratio(t([0.0]), t([0.0]), beta=0.5), r"beta must be in \(-inf, 0\]"),
        (lambda: th.sac_log_ratio(t([0.0]), t([0.0, 1.0])), "log_pi_hat must have the shape"),
        (lambda: th.sac_log_ratio(t([np.nan]), t([0.0])), "log_pi contains NaN"),
        (
            lambda: th.gaussian_log_ratio(t([[0.0]]), t([[0.0]]), t([[0.0]]), sigma=0.0),
            r"sigma must be in \(0, inf\)",
        ),
        (lambda: th.gaussian_log_ratio(t([[0.0]]), t([[0.0, 1.0]]), t([[0.0]])), "one shape"),
        (lambda: th.state_biris_penalty(t(np.zeros(0))), "empty batch"),
        (lambda: th.state_biris_penalty(t([1.0]), mask=[False]), "mask selects no entries"),
        (lambda: th.state_biris_penalty(t([np.nan])), "log_ratio contains NaN"),
        (
            lambda: th.sac_biris_log_densities(t([[0.0]]), t([[0.0]]), t([[0.0]]), t([0.0]), "u"),
            "space must be one of",
        ),
    ],
)
def test_bad_input_is_named_as_in_jax(call, message):
    with pytest.raises(ValueError, match=message):
        call()
