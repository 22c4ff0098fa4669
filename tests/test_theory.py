"""Bounds and theorems against closed forms, brute force and independent computations."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biris.ope import ordinary_is
from biris.theory import (
    Bandit,
    appendix_e_example,
    enumerate_buffers,
    finite_class_bound,
    is_gradient,
    n_buffers,
    simplex_grid,
    simulate_theorem3,
    theorem1,
    theorem2,
    theorem3_environment,
    theorem4_bound,
)


def test_theorem4_bound_closed_form():
    m, e1, e2, d = 30, 0.2, 0.1, 0.05
    expected = math.sqrt((m * e1 + math.log(m**2 / d)) / (m - 1)) + e2
    assert theorem4_bound(m, e1, e2, d) == pytest.approx(expected)
    # m -> infinity: converges to sqrt(eps1) + eps2, not 0
    assert theorem4_bound(10**9, 0.25, 0.1) == pytest.approx(0.6, abs=1e-3)


def test_finite_class_bound_closed_form():
    assert finite_class_bound(50, 2.0, 10, 0.1) == pytest.approx(math.sqrt(4 / 100 * math.log(200)))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: theorem4_bound(1, 0.1, 0.1), "m must be an integer >= 2"),
        (lambda: theorem4_bound(10, -0.1, 0.1), "eps1 must be in"),
        (lambda: theorem4_bound(10, 0.1, 0.1, delta=1.0), "delta must be in"),
        (lambda: theorem4_bound(10, 0.1, 0.1, delta=0.0), "delta must be in"),
        (lambda: finite_class_bound(10, 1.0, 0), "n_hypotheses must be"),
        (lambda: theorem3_environment(0, 2, 0.1), "n must be an integer"),
        (lambda: theorem3_environment(3, 0.5, 0.1), "M must be in"),
        (lambda: theorem3_environment(3, 2, 1.0), "eps must be in"),
        (lambda: theorem1(m=0), "m must be"),
        (lambda: theorem1(arm_means=(0.5, 1.5)), "arm_means must each lie"),
        (lambda: theorem2(step_sizes=(-0.1,)), "step size must be in"),
        (lambda: enumerate_buffers(np.full(60, 1 / 60), 40), "more than"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_enumerate_buffers_is_the_multinomial():
    p = np.array([0.1, 0.2, 0.3, 0.4])
    counts, probs = enumerate_buffers(p, 5)
    assert len(probs) == n_buffers(5, 4) == math.comb(8, 3)
    assert probs.sum() == pytest.approx(1.0)
    assert (counts.sum(1) == 5).all()
    np.testing.assert_allclose(probs @ counts, 5 * p)
    # brute force over ordered sequences
    brute = {}
    for seq in itertools.product(range(4), repeat=5):
        key = tuple(np.bincount(seq, minlength=4))
        brute[key] = brute.get(key, 0.0) + np.prod(p[list(seq)])
    for c, q in zip(counts, probs):
        assert q == pytest.approx(brute[tuple(c)])


def test_theorem1_overestimates_and_is_is_unbiased_for_fixed_policies():
    r = theorem1()
    assert r.reuse_bias > 0.05
    assert r.expected_j <= r.best_j + 1e-12
    assert r.max_is_bias_fixed_policy < 1e-12
    assert r.n_hypotheses == len(simplex_grid(3, 4)) == 15


def test_theorem1_against_brute_force_over_sequences():
    means = np.array([0.3, 0.6])
    m = 3
    r = theorem1(m=m, arm_means=means, resolution=2)
    policies = simplex_grid(2, 2)
    outcomes = [(a, rew) for a in range(2) for rew in (0, 1)]
    e_hat = e_true = 0.0
    for seq in itertools.product(outcomes, repeat=m):
        prob = np.prod([0.5 * (means[a] if rew else 1 - means[a]) for a, rew in seq])
        est = [np.mean([pi[a] / 0.5 * rew for a, rew in seq]) for pi in policies]
        k = int(np.argmax(est))
        e_hat += prob * est[k]
        e_true += prob * float(policies[k] @ means)
    assert r.expected_j_hat == pytest.approx(e_hat)
    assert r.expected_j == pytest.approx(e_true)
    assert r.reuse_bias > 0


def test_theorem2_zero_at_zero_positive_and_first_order():
    rows, nb = theorem2(step_sizes=(0.0, 1e-4, 1e-3, 1e-2))
    assert nb == n_buffers(4, 6)
    assert rows[0].reuse_bias == pytest.approx(0.0, abs=1e-15)
    for row in rows[1:]:
        assert row.reuse_bias > 0
        assert row.reuse_bias == pytest.approx(row.first_order, rel=0.01)


def test_theorem2_gradient_matches_jax_grad_of_the_estimator():
    # One buffer: recompute theta' with jax.grad through biris.ope.ordinary_is.
    means = (0.2, 0.5, 0.8)
    bandit = Bandit(np.array(means))
    theta0 = jnp.array([0.1, -0.3, 0.2])
    actions = np.array([0, 2, 2, 1])
    rewards = np.array([1.0, 1.0, 0.0, 1.0])
    behavior = jax.nn.log_softmax(theta0)

    def j_hat(theta):
        logp = jax.nn.log_softmax(theta)[actions][:, None]
        return ordinary_is(logp, behavior[actions][:, None], rewards[:, None])

    grad = jax.grad(j_hat)(theta0)
    weighted = np.zeros((1, 3))
    for a, r in zip(actions, rewards):
        weighted[0, a] += r / float(jnp.exp(behavior[a])) / len(actions)
    np.testing.assert_allclose(is_gradient(np.asarray(theta0), weighted)[0], grad, rtol=1e-5)
    assert float(j_hat(theta0)) == pytest.approx(float(weighted[0] @ jax.nn.softmax(theta0)))
    assert bandit.true_return(np.ones(3) / 3) == pytest.approx(0.5)


@pytest.mark.parametrize("n, M, eps", [(1, 1, 0.5), (5, 10, 0.1), (10, 3, 0.05), (30, 2, 0.2)])
def test_theorem3_construction_meets_its_targets(n, M, eps):
    env = theorem3_environment(n, M, eps)
    assert 0 < env.a < env.b and env.p >= (1 - eps) ** (1 / (n + 1)) - 1e-12
    assert env.expected_j() <= eps + 1e-12
    assert env.expected_j_hat_paper() >= M - 1e-9
    assert env.expected_j_hat() >= env.expected_j_hat_paper() - 1e-12


def test_theorem3_simulation_agrees_with_closed_forms():
    env = theorem3_environment(5, 10, 0.1)  # M1 = 11: repeats matter
    sim = simulate_theorem3(env, n_buffers=40_000, seed=1)
    assert abs(sim.mean_j - env.expected_j()) < 4 * sim.se_j
    assert abs(sim.mean_j_hat - env.expected_j_hat()) < 4 * sim.se_j_hat
    assert sim.mean_j <= 0.1 + 4 * sim.se_j and sim.mean_j_hat >= 10 - 4 * sim.se_j_hat


def test_theorem3_max_count_against_brute_force():
    env = theorem3_environment(3, 1, 0.5)
    n, big_n, m1 = env.n, env.n_actions, env.m1
    if big_n**n > 2_000_000:
        pytest.skip("too many sequences")
    total = 0
    for seq in itertools.product(range(big_n), repeat=n):
        rewarded = [a for a in seq if a < m1]
        total += max((rewarded.count(a) for a in rewarded), default=0)
    assert env.expected_max_count() == pytest.approx(total / big_n**n)


def test_appendix_e_example():
    for row in appendix_e_example((1, 10, 1000)):
        assert row.j == pytest.approx(1.0, abs=1e-9)
        assert row.j_hat == 0.0
        assert abs(row.reuse_error) == pytest.approx(1.0, abs=1e-9)
