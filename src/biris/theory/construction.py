"""Theorem 3's environment and Appendix E's example, built and measured.

Theorem 3 (proof in Appendix B.3): for any buffer size n, M >= 1 and eps in (0, 1) there
is a one-step environment with M1 rewarding and M2 unrewarding actions where the
buffer-optimal algorithm O* has E[J(O*)] <= eps while E[J_hat(O*)] >= M.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy import integrate, stats

from biris._checks import check_int, check_real
from biris.ope import ordinary_is


@dataclass(frozen=True)
class Theorem3Environment:
    """The proof's integers: a < b with a/b >= (1-eps)^(1/(n+1)), x, M1 = (b-a)x, M2 = ax."""

    n: int
    M: float
    eps: float
    a: int
    b: int
    x: int

    @property
    def m1(self) -> int:  # actions with reward 1
        """M1 = (b - a) x, the actions with reward 1."""
        return (self.b - self.a) * self.x

    @property
    def m2(self) -> int:  # actions with reward 0
        """M2 = a x, the actions with reward 0."""
        return self.a * self.x

    @property
    def n_actions(self) -> int:
        """M1 + M2."""
        return self.m1 + self.m2

    @property
    def p(self) -> float:  # probability that a uniform action is unrewarded
        """a / b, the probability that a uniform action is unrewarded."""
        return self.a / self.b

    def expected_j(self) -> float:
        """``E_B[J(O*(B))] = 1 - p^(n+1)``: J = 1 if the buffer holds a reward, else J(pi_0).

        Returns:
          The expectation.
        """
        return 1.0 - self.p ** (self.n + 1)

    def expected_j_hat_paper(self) -> float:
        """The proof's closed form ``(1 - p^n)(M1 + M2)/n``.

        It assumes the rewarded buffer entries are distinct actions; a repeated rewarded action
        lets O* score higher, so this is a lower bound (tight as x grows).

        Returns:
          The lower bound on ``E_B[J_hat(O*(B))]``.
        """
        return (1.0 - self.p**self.n) * self.n_actions / self.n

    def expected_max_count(self) -> float:
        """``E[c_max]``: the largest multiplicity of a rewarded action in the buffer (exact).

        Returns:
          The expectation.
        """
        n, m1, big_n = self.n, self.m1, self.n_actions
        q = m1 / big_n  # P(an action is rewarded)
        # P(j rewarded draws): binomial; given j, the draws are uniform over the M1 actions,
        # and P(every count <= k) = j! [x^j] (sum_{i<=k} (x/M1)^i / i!)^M1.
        binom = stats.binom.pmf(np.arange(n + 1), n, q)
        expected = 0.0
        for k in range(n):
            base = np.array([(1.0 / m1) ** i / math.factorial(i) for i in range(k + 1)])
            power = _truncated_power(base, m1, n)
            p_le = sum(binom[j] * min(1.0, math.factorial(j) * power[j]) for j in range(n + 1))
            expected += 1.0 - p_le
        return expected

    def expected_j_hat(self) -> float:
        """Exact ``E_B[J_hat(O*(B))] = (M1 + M2)/n * E[c_max]``.

        Returns:
          The expectation.
        """
        return self.n_actions / self.n * self.expected_max_count()


def _truncated_power(base: np.ndarray, exponent: int, degree: int) -> np.ndarray:
    """Coefficients 0..degree of base(x)^exponent, by squaring with truncation."""
    result = np.zeros(degree + 1)
    result[0] = 1.0
    term = np.zeros(degree + 1)
    term[: min(len(base), degree + 1)] = base[: degree + 1]
    while exponent:
        if exponent & 1:
            result = np.convolve(result, term)[: degree + 1]
        term = np.convolve(term, term)[: degree + 1]
        exponent >>= 1
    return result


def theorem3_environment(n: int, M: float, eps: float) -> Theorem3Environment:
    """Theorem 3's environment with the smallest integers of its proof.

    b = max(2, ceil(1/(1-r))) with r = (1-eps)^(1/(n+1)), a = b - 1, x minimal.

    Args:
      n: buffer size (>= 1).
      M: the target for ``E[J_hat(O*)]`` (>= 1).
      eps: the target for ``E[J(O*)]``, in (0, 1).

    Returns:
      The ``Theorem3Environment``.
    """
    n = check_int("n", n, minimum=1)
    M = check_real("M", M, low=1.0)
    eps = check_real("eps", eps, low=0.0, high=1.0, low_open=True, high_open=True)
    r = (1.0 - eps) ** (1.0 / (n + 1))
    b = max(2, math.ceil(1.0 / (1.0 - r)))
    while (b - 1) / b < r:  # guard against rounding in the ceiling
        b += 1
    a = b - 1
    x = max(1, math.ceil(M * n / (b * (1.0 - (a / b) ** n))))
    return Theorem3Environment(n=n, M=M, eps=eps, a=a, b=b, x=x)


@dataclass(frozen=True)
class Theorem3Simulation:
    """Monte-Carlo means of ``J(O*)`` and ``J_hat(O*)`` over ``n_buffers`` buffers, with their
    standard errors.
    """

    n_buffers: int
    mean_j: float
    se_j: float
    mean_j_hat: float
    se_j_hat: float


def simulate_theorem3(env: Theorem3Environment, n_buffers: int = 20_000, seed: int = 0):
    """Sample buffers from the uniform behaviour policy and run O* on each.

    O* maximises J_hat_B over all policies: with no rewarded action in B every policy has
    J_hat = 0 and O* keeps pi_0 (uniform); otherwise it puts all its mass on the rewarded
    action seen most often. J_hat is computed with ``biris.ope.ordinary_is``.

    Args:
      env: the environment (``theorem3_environment``).
      n_buffers: buffers to sample (>= 2).
      seed: seed of the sampling.

    Returns:
      A ``Theorem3Simulation``.
    """
    n_buffers = check_int("n_buffers", n_buffers, minimum=2)
    rng = np.random.default_rng(seed)
    n, big_n = env.n, env.n_actions
    actions = rng.integers(0, big_n, size=(n_buffers, n))
    rewards = (actions < env.m1).astype(np.float64)
    same = actions[:, :, None] == actions[:, None, :]
    multiplicity = np.where(rewards > 0, same.sum(-1), 0)  # per buffer entry
    best = np.argmax(multiplicity, axis=1)
    found = rewards.any(axis=1)
    chosen = actions[np.arange(n_buffers), best]
    # log pi(a_i) of O*(B): 0 on the chosen action, -inf elsewhere; pi_0 where nothing found.
    log_uniform = -math.log(big_n)
    target = np.where(actions == chosen[:, None], 0.0, -np.inf)
    target = np.where(found[:, None], target, log_uniform)
    behavior = np.full((n_buffers, n), log_uniform)
    estimate = jax.vmap(ordinary_is)(
        jnp.asarray(target[..., None]),
        jnp.asarray(behavior[..., None]),
        jnp.asarray(rewards[..., None]),
    )
    j_hat = np.asarray(estimate, dtype=np.float64)
    j_true = np.where(found, 1.0, env.m1 / big_n)
    se = lambda v: float(v.std(ddof=1) / math.sqrt(len(v)))  # noqa: E731
    return Theorem3Simulation(
        n_buffers, float(j_true.mean()), se(j_true), float(j_hat.mean()), se(j_hat)
    )


@dataclass(frozen=True)
class ExampleRow:
    """Appendix E at one buffer size m: ``J(O(B))``, ``J_hat(O(B))``."""

    m: int
    j: float
    j_hat: float

    @property
    def reuse_error(self) -> float:
        """``J_hat - J``: -1 at every m."""
        return self.j_hat - self.j


def appendix_e_example(buffer_sizes=(1, 10, 100, 1000, 10000), seed: int = 0) -> list[ExampleRow]:
    """Appendix E: every action earns 1; O(B) zeroes pi_hat's density at the buffer's actions.

    pi_hat = N(0, 1) on the real line. The trained density differs from pi_hat only on
    a null set, so J = 1 (integrated numerically), yet every buffer ratio is 0 and
    J_hat = 0: |reuse error| = 1 for every buffer size.

    Args:
      buffer_sizes: the sizes m to try, each >= 1.
      seed: seed of the buffer sampling.

    Returns:
      One ``ExampleRow`` per buffer size.
    """
    sizes = [check_int("buffer size", s, minimum=1) for s in buffer_sizes]
    rng = np.random.default_rng(seed)
    rows = []
    for m in sizes:
        actions = rng.standard_normal(m)
        buffer = set(actions.tolist())

        def trained_density(a: float, _buffer=buffer) -> float:
            return 0.0 if a in _buffer else float(stats.norm.pdf(a))

        j = integrate.quad(trained_density, -np.inf, np.inf)[0]  # reward 1 everywhere
        target = np.array([[-np.inf if a in buffer else stats.norm.logpdf(a)] for a in actions])
        behavior = stats.norm.logpdf(actions)[:, None]
        j_hat = float(ordinary_is(target, behavior, np.ones((m, 1))))
        rows.append(ExampleRow(m, float(j), j_hat))
    return rows
