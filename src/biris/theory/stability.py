"""Definition 2 and Theorems 5-6 (Sec. 4.1, Appendix A.6-A.7), measured exactly on a bandit.

Setting: a K-armed Bernoulli bandit (a trajectory is ``tau = (a, r)``), behaviour policy
pi_hat, softmax policy pi_theta started at theta_0 = log pi_hat, and the off-policy
stochastic PG of Appendix A.7: at step k = 0..T-1 draw one buffer trajectory uniformly and
take

    theta_{k+1} = theta_k + alpha_k * grad p^{pi_theta_k}(tau) / p^{pi_hat}(tau) * R(tau).

For a bandit, ``grad p^pi(tau) / p^pi_hat(tau) = pi(a) (e_a - pi) / pi_hat(a)``, and an
unrewarded draw moves nothing. The constraint ``L(pi, B) <= M`` is kept by *step
truncation*: a step that would leave the set is shortened along its own direction to a
fraction lambda in [0, 1] with ``L(pi_{theta + lambda step}, B) <= M`` (lambda = 1 when
the whole step is feasible, else found by bisection). Shortening a step never lengthens
it, so Appendix A.7's argument (``|theta_k - theta'_k|`` grows by at most
``alpha_k (|g| + |g'|)`` per step) holds unchanged for the truncated algorithm.

Everything is exact: every buffer of size m is a count vector with its multinomial
probability (``enumerate_buffers``), and the algorithm's own randomness (the T uniform
draws) is summed over every sequence of outcomes, each with its probability. Both
Definition 2's ``E_O[p^{O(B)}(tau)]`` and the reuse bias are linear in the policy, so
only the mean policy ``E_O[pi_{theta_T}]`` of each buffer is needed.

A note on Theorem 5. Its proof (Appendix A.6) shows the exact identity

    E_B E_O[reuse error] = (1/m) sum_i E_{B without tau_i, tau ~ pi_hat}
        sum_{tau_i} E_O[p^{O(B)}(tau_i) - p^{O(B^{i <- tau})}(tau_i)] R(tau_i),

a sum over the trajectory space, then bounds it by beta. Each summand is at most beta
R(tau_i), so what the argument proves is ``|reuse bias| <= beta * sum_tau R(tau)`` (= K
beta here, R(a, r) = r); the stated ``|reuse bias| <= beta`` follows when
``sum_tau R(tau) <= 1``. Both are reported. The stated form holds on the default setting
of ``biris theory stability`` but not in general: with m = 1, T = 1 and K equal arms of
mean 1/2 the reuse bias is exactly (K - 1) beta (see the tests), and ``--m 3 --steps 3``
on the default bandit already breaks it at M = inf.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biris._checks import check_int, check_real
from biris._checks import check_png_path as _check_png_path
from biris._plotting import new_figure, save_png
from biris.errors import InputError
from biris.theory.enumeration import Bandit, check_policy, enumerate_buffers

# Bisection steps of the step truncation: lambda to within 2**-50.
TRUNCATION_ITERS = 50
"""Bisection steps of ``pg_step``'s truncation: its step fraction to within 2**-50."""
# Above this many (arm-count vector, outcome sequence) pairs the exact computation is refused.
MAX_SEQUENCES = 2_000_000
"""The most (arm-count vector, outcome sequence) pairs computed exactly; more are refused."""


def _softmax(theta: np.ndarray) -> np.ndarray:
    z = theta - theta.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def biris_constraint(pi: np.ndarray, arm_counts: np.ndarray, behavior: np.ndarray, m: int):
    """``L(pi, B) = (1/m) sum_i |1 - pi(a_i)/pi_hat(a_i)|`` for policies (..., K).

    The paper's ``L(pi, B)`` (eq. (13)) of a one-step bandit, where a trajectory is one draw.

    Args:
      pi: the policies, shape ``(..., K)``.
      arm_counts: draws of each arm in B (rewarded or not), shape ``(..., K)``, broadcasting
        with ``pi``.
      behavior: ``pi_hat``, shape ``(K,)``.
      m: the buffer size.

    Returns:
      ``L(pi, B)``, shape ``(...)``.
    """
    return np.sum(arm_counts * np.abs(pi / behavior - 1.0), axis=-1) / m


def pg_step(theta, arm, alpha, arm_counts, behavior, m, M):
    """One step of Appendix A.7's off-policy PG, truncated to keep ``L(pi, B) <= M``.

    The step is ``alpha * pi(a) (e_a - pi) / pi_hat(a)`` for a rewarded draw of arm ``a``;
    where it would break the bound, the largest fraction of it that keeps ``L <= M`` is
    taken (by bisection).

    Args:
      theta: logits of N runs, shape ``(N, K)``.
      arm: the rewarded arm drawn by each run, or -1 for an unrewarded draw (no update),
        shape ``(N,)``.
      alpha: the step size, > 0.
      arm_counts: draws of each arm in the buffer, shape ``(K,)`` or ``(N, K)``.
      behavior: ``pi_hat``, shape ``(K,)``.
      m: the buffer size.
      M: the bound on ``L(pi, B)`` (inf: unconstrained).

    Returns:
      The new logits, shape ``(N, K)``.
    """
    theta = np.asarray(theta, dtype=np.float64)
    n, k = theta.shape
    pi = _softmax(theta)
    rewarded = arm >= 0
    a = np.where(rewarded, arm, 0)
    pi_a = pi[np.arange(n), a][:, None]
    onehot = np.eye(k)[a]
    # grad p^theta(a, 1) / p^pi_hat(a, 1) * R = pi(a) (e_a - pi) / pi_hat(a)
    step = (alpha * rewarded / behavior[a])[:, None] * pi_a * (onehot - pi)
    cand = theta + step
    if math.isinf(M):
        return cand
    counts = np.broadcast_to(arm_counts, theta.shape)
    bad = np.flatnonzero(biris_constraint(_softmax(cand), counts, behavior, m) > M)
    if bad.size == 0:
        return cand
    # bisection on lambda for the infeasible ones, keeping L(lo) <= M < L(hi)
    th, st, c = theta[bad], step[bad], counts[bad]
    lo = np.zeros(bad.size)
    hi = np.ones(bad.size)
    for _ in range(TRUNCATION_ITERS):
        mid = 0.5 * (lo + hi)
        feas = biris_constraint(_softmax(th + mid[:, None] * st), c, behavior, m) <= M
        lo = np.where(feas, mid, lo)
        hi = np.where(feas, hi, mid)
    cand[bad] = th + lo[:, None] * st
    return cand


def check_step_sizes(step_sizes, steps: int) -> np.ndarray:
    """alpha_0..alpha_{T-1}: one value (constant) or T values, each > 0.

    Args:
      step_sizes: one step size, or T of them.
      steps: T (>= 1).

    Returns:
      The T step sizes, float64.
    """
    steps = check_int("steps", steps, minimum=1)
    alphas = [
        check_real("step size", a, low=0.0, low_open=True, high_open=True) for a in step_sizes
    ]
    if len(alphas) == 1:
        alphas = alphas * steps
    if len(alphas) != steps:
        raise InputError(
            f"step_sizes must list 1 or steps = {steps} values (alpha_0..alpha_T-1), "
            f"got {len(alphas)}"
        )
    return np.asarray(alphas, dtype=np.float64)


def check_bound(M) -> float:
    """M >= 0: L(pi, B) >= 0 for every policy and L(pi_hat, B) = 0, so M < 0 is unreachable.

    Args:
      M: the candidate bound (inf allowed).

    Returns:
      M as a float.
    """
    try:
        return check_real("M", M, low=0.0, finite=False)
    except ValueError as err:
        reason = "L(pi, B) >= 0 for every policy, so no policy reaches M < 0"
        raise InputError(f"{err} ({reason})") from None


@dataclass(frozen=True)
class OffPolicySPG:
    """Appendix A.7's off-policy stochastic PG with ``L(pi, B) <= M`` kept by step truncation.

    ``mean_policies(counts)`` gives ``E_O[pi_{theta_T}]`` exactly for each buffer (count
    vectors over the outcomes (a, r) in arm-major order), summing over every sequence of
    draws; ``sample_policies`` simulates the draws instead.
    """

    bandit: Bandit
    behavior: np.ndarray
    m: int
    step_sizes: np.ndarray
    M: float = math.inf

    def __post_init__(self):
        k = self.bandit.n_arms
        behavior = check_policy("behavior", self.behavior, k)
        if (behavior <= 0).any():
            raise InputError("behavior must give every arm a positive probability")
        object.__setattr__(self, "behavior", behavior)
        object.__setattr__(self, "m", check_int("m", self.m, minimum=1))
        alphas = np.asarray(self.step_sizes, dtype=np.float64).ravel()
        object.__setattr__(self, "step_sizes", check_step_sizes(alphas, max(alphas.size, 1)))
        object.__setattr__(self, "M", check_bound(self.M))

    @property
    def steps(self) -> int:
        """T, the number of SPG steps."""
        return self.step_sizes.size

    def n_sequences(self) -> int:
        """Distinct outcome sequences per buffer: (K + 1)^T (K rewarded arms, or no update).

        Returns:
          Their number.
        """
        return (self.bandit.n_arms + 1) ** self.steps

    def mean_policies(self, counts: np.ndarray) -> np.ndarray:
        """``E_O[pi_{theta_T}]`` for each buffer, exact.

        Args:
          counts: the buffers as count vectors, shape ``(B, 2K)``.

        Returns:
          The mean policies, shape ``(B, K)``.
        """
        return self.run_exact(counts)[0]

    def run_exact(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mean final policy of each buffer and the largest ``L`` reached, exact.

        Each step draws an unrewarded trajectory (no update) with probability
        ``#unrewarded / m`` or a rewarded one of arm a with probability ``#(a, 1) / m``. Buffers
        with the same arm counts share every theta of the recursion (the step and the
        constraint depend on B only through them), so the tree of outcome sequences is grown
        once per arm-count vector, carrying each buffer's probability of every node; nodes with
        bit-identical theta (e.g. an unrewarded draw before or after the same update under a
        constant step size) are merged.

        Args:
          counts: the buffers as count vectors, shape ``(B, 2K)``.

        Returns:
          ``(E_O[pi_{theta_T}]`` of shape ``(B, K)``, ``max L(pi_{theta_k}, B)`` over k < T and
          draws, shape ``(B,))``.
        """
        counts = np.asarray(counts, dtype=np.int64)
        k = self.bandit.n_arms
        if counts.ndim != 2 or counts.shape[1] != 2 * k or (counts.sum(1) != self.m).any():
            raise InputError(f"counts must have shape (B, {2 * k}) with rows summing to m")
        arm_counts = counts[:, 0::2] + counts[:, 1::2]
        groups, group_of = np.unique(arm_counts, axis=0, return_inverse=True)
        if len(groups) * self.n_sequences() > MAX_SEQUENCES:
            raise InputError(
                f"{len(groups)} arm-count vectors x {self.n_sequences()} draw sequences is more "
                f"than the {MAX_SEQUENCES} that can be enumerated: lower steps, m or the "
                "number of arms"
            )
        # branch 0: an unrewarded draw; branch 1 + a: rewarded arm a
        branch_p = np.concatenate([counts[:, 0::2].sum(1, keepdims=True), counts[:, 1::2]], 1)
        branch_p = branch_p / self.m  # (B, K + 1)
        mean_pi = np.empty((counts.shape[0], k))
        max_l = np.zeros(counts.shape[0])
        for g, n_arm in enumerate(groups):
            members = np.flatnonzero(group_of.ravel() == g)
            p = branch_p[members]  # (G, K + 1)
            branches = [j for j in range(k + 1) if p[:, j].any()]
            theta = np.log(self.behavior)[None, :]
            weight = np.ones((1, members.size))  # (nodes, G)
            for alpha in self.step_sizes:
                level_l = biris_constraint(_softmax(theta), n_arm, self.behavior, self.m)
                reached = np.where(weight > 0, level_l[:, None], 0.0).max(0)
                max_l[members] = np.maximum(max_l[members], reached)
                new_theta, new_weight = [], []
                for j in branches:
                    if j == 0:
                        new_theta.append(theta)
                    else:
                        arm = np.full(theta.shape[0], j - 1)
                        new_theta.append(
                            pg_step(theta, arm, alpha, n_arm, self.behavior, self.m, self.M)
                        )
                    new_weight.append(weight * p[None, :, j])
                theta, inverse = np.unique(np.concatenate(new_theta), axis=0, return_inverse=True)
                weight_all = np.concatenate(new_weight)
                weight = np.zeros((theta.shape[0], members.size))
                np.add.at(weight, inverse.ravel(), weight_all)
            mean_pi[members] = weight.T @ _softmax(theta)
        return mean_pi, max_l

    def sample_policies(self, buffer: Sequence[int], n_runs: int, rng: np.random.Generator):
        """``pi_{theta_T}`` of ``n_runs`` independent runs on one buffer.

        Args:
          buffer: the m trajectories as outcome indices ``o = 2a + r``.
          n_runs: the runs (>= 1).
          rng: the generator of the draws.

        Returns:
          The final policies, shape ``(n_runs, K)``.
        """
        buffer = self._check_buffers(np.asarray(buffer, dtype=np.int64)[None, :])
        n_runs = check_int("n_runs", n_runs, minimum=1)
        return self.run_sampled(np.repeat(buffer, n_runs, axis=0), rng)

    def run_sampled(self, buffers: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One run per buffer, each with its own uniform draws.

        Args:
          buffers: outcome indices, shape ``(R, m)``.
          rng: the generator of the draws.

        Returns:
          ``pi_{theta_T}`` of each run, shape ``(R, K)``.
        """
        buffers = self._check_buffers(buffers)
        k = self.bandit.n_arms
        n = buffers.shape[0]
        arm_counts = np.stack([np.sum(buffers // 2 == a, axis=1) for a in range(k)], axis=1)
        theta = np.broadcast_to(np.log(self.behavior), (n, k)).copy()
        rows = np.arange(n)
        for alpha in self.step_sizes:
            drawn = buffers[rows, rng.integers(0, self.m, n)]
            arm = np.where(drawn % 2 == 1, drawn // 2, -1)
            theta = pg_step(theta, arm, alpha, arm_counts, self.behavior, self.m, self.M)
        return _softmax(theta)

    def _check_buffers(self, buffers: np.ndarray) -> np.ndarray:
        buffers = np.asarray(buffers)
        k = self.bandit.n_arms
        if (
            buffers.ndim != 2
            or buffers.shape[1] != self.m
            or not np.issubdtype(buffers.dtype, np.integer)
            or (buffers < 0).any()
            or (buffers >= 2 * k).any()
        ):
            raise InputError(
                f"a buffer must list m = {self.m} outcome indices o = 2a + r in [0, {2 * k})"
            )
        return buffers.astype(np.int64)


def simulate_reuse_error(
    algo: OffPolicySPG, n_runs: int, rng: np.random.Generator
) -> tuple[float, float]:
    """Monte-Carlo reuse bias E_B E_O[J_hat_B(O(B)) - J(O(B))] with its standard error.

    Each run samples a fresh buffer of m trajectories from pi_hat and fresh draws of the
    algorithm; the runs are i.i.d., so the s.e. is std / sqrt(n_runs).

    Args:
      algo: the algorithm O.
      n_runs: independent runs (>= 2).
      rng: the generator of the buffers and draws.

    Returns:
      ``(mean reuse error, its standard error)``.
    """
    n_runs = check_int("n_runs", n_runs, minimum=2)
    bandit, m = algo.bandit, algo.m
    buffers = rng.choice(2 * bandit.n_arms, size=(n_runs, m), p=bandit.outcome_probs(algo.behavior))
    pis = algo.run_sampled(buffers, rng)
    arms, rewards = buffers // 2, buffers % 2
    ratio = np.take_along_axis(pis, arms, axis=1) / algo.behavior[arms]
    errors = np.mean(ratio * rewards, axis=1) - bandit.true_return(pis)
    return float(errors.mean()), float(errors.std(ddof=1) / math.sqrt(n_runs))


def neighbour_pairs(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (b, b') of buffers (count vectors) that differ in exactly one trajectory.

    B' = B - e_o + e_o' for an outcome o present in B and o' != o; ordered pairs, both ways.
    These are the pairs of Definition 2 (uniform stability).

    Args:
      counts: the count vectors of every buffer of one size, shape ``(B, n_outcomes)``.

    Returns:
      ``(b, b_prime)``, two integer index arrays of equal length.
    """
    counts = np.asarray(counts, dtype=np.int64)
    index = {tuple(c): i for i, c in enumerate(counts.tolist())}
    k = counts.shape[1]
    left, right = [], []
    for i, c in enumerate(counts.tolist()):
        for o in range(k):
            if c[o] == 0:
                continue
            for o2 in range(k):
                if o2 == o:
                    continue
                d = list(c)
                d[o] -= 1
                d[o2] += 1
                j = index.get(tuple(d))
                if j is None:
                    raise InputError(
                        "counts must list every buffer of its size (a neighbour is missing)"
                    )
                left.append(i)
                right.append(j)
    return np.asarray(left, dtype=np.int64), np.asarray(right, dtype=np.int64)


def trajectory_probs(bandit: Bandit, policies: np.ndarray) -> np.ndarray:
    """``p^pi(tau)`` for tau = (a, r) in arm-major order, for policies (..., K).

    Args:
      bandit: the bandit.
      policies: the policies, shape ``(..., K)``.

    Returns:
      The trajectory probabilities, shape ``(..., 2K)``.
    """
    mu = bandit.arm_means
    return np.stack([policies * (1 - mu), policies * mu], axis=-1).reshape(*policies.shape[:-1], -1)


def stability_constant(bandit: Bandit, counts: np.ndarray, mean_policies: np.ndarray) -> float:
    """Empirical beta of Definition 2 (uniform stability).

    The max over neighbouring B, B' and over tau of ``E_O[p^{O(B)}(tau)] - E_O[p^{O(B')}(tau)]``,
    from each buffer's mean policy E_O[pi].

    Args:
      bandit: the bandit.
      counts: every buffer of one size as count vectors, shape ``(B, 2K)``.
      mean_policies: ``E_O[pi_{O(B)}]`` of each buffer, shape ``(B, K)``.

    Returns:
      beta_emp, >= 0.
    """
    left, right = neighbour_pairs(counts)
    if left.size == 0:
        return 0.0
    p = trajectory_probs(bandit, np.asarray(mean_policies, dtype=np.float64))
    return float(np.max(p[left] - p[right]))


def reuse_bias_exact(
    bandit: Bandit, behavior: np.ndarray, counts: np.ndarray, probs: np.ndarray, mean_policies
) -> tuple[float, float]:
    """``(E_B E_O[J_hat_B(O(B))], E_B E_O[J(O(B))])``; J_hat is trajectory IS on B itself.

    Args:
      bandit: the bandit.
      behavior: ``pi_hat``, shape ``(K,)``.
      counts: every buffer of one size as count vectors, shape ``(B, 2K)``.
      probs: each buffer's probability under ``pi_hat``, shape ``(B,)``.
      mean_policies: ``E_O[pi_{O(B)}]`` of each buffer, shape ``(B, K)``.

    Returns:
      The two expectations; their difference is the reuse bias (Definition 1).
    """
    counts = np.asarray(counts, dtype=np.float64)
    m = counts[0].sum()
    mean_policies = np.asarray(mean_policies, dtype=np.float64)
    j_hat = np.sum(counts[:, 1::2] / behavior * mean_policies, axis=1) / m
    j_true = bandit.true_return(mean_policies)
    return float(probs @ j_hat), float(probs @ j_true)


def theorem6_constants(bandit: Bandit) -> tuple[float, float]:
    """(L1, L2) of Theorem 6 for the softmax bandit, as suprema over theta and tau.

    L1 = sup |grad log p^theta(a, r)| = sup |e_a - pi| = sqrt(2) (pi concentrating on
    another arm). L2 = sup |grad p^theta(a, r)| = sup P(r|a) pi_a |e_a - pi|, and
    ``|e_a - pi|^2 = (1 - pi_a)^2 + sum_{b != a} pi_b^2 <= 2 (1 - pi_a)^2``, so
    L2 = max_{a, r} P(r|a) * max_p sqrt(2) p (1 - p) = max_{a, r} P(r|a) * sqrt(2) / 4.
    Both are approached (K > 2) or attained (K = 2), so neither can be lowered.

    Args:
      bandit: the bandit.

    Returns:
      ``(L1, L2)``.
    """
    mu = bandit.arm_means
    return math.sqrt(2.0), float(np.max(np.maximum(mu, 1 - mu))) * math.sqrt(2.0) / 4.0


def theorem6_bound(step_sizes, M: float, l1: float, l2: float) -> float:
    """Theorem 6 (Appendix A.7): beta = (sum_k alpha_k) (2 + 2M) L1 L2.

    Args:
      step_sizes: alpha_0..alpha_{T-1}.
      M: the bound on ``L(pi, B)`` (finite).
      l1: L1 of ``theorem6_constants``.
      l2: L2 of ``theorem6_constants``.

    Returns:
      The bound on the stability constant beta.
    """
    return float(np.sum(step_sizes)) * (2.0 + 2.0 * M) * l1 * l2


def measure(
    bandit: Bandit,
    behavior: np.ndarray,
    m: int,
    algorithm: Callable[[np.ndarray], np.ndarray],
) -> tuple[float, float, float]:
    """``(beta_emp, E_B E_O[J_hat], E_B E_O[J])`` of any algorithm, exact over buffers of size m.

    Args:
      bandit: the bandit.
      behavior: ``pi_hat``, shape ``(K,)``.
      m: the buffer size.
      algorithm: maps count vectors ``(B, 2K)`` to mean policies ``E_O[pi_{O(B)}]``,
        shape ``(B, K)``.

    Returns:
      Definition 2's beta measured, and the two expectations of Theorem 5.
    """
    with np.errstate(invalid="ignore", divide="ignore"):  # arms with mean 0 or 1
        counts, probs = enumerate_buffers(bandit.outcome_probs(behavior), m)
    mean_pi = np.asarray(algorithm(counts), dtype=np.float64)
    beta = stability_constant(bandit, counts, mean_pi)
    j_hat, j = reuse_bias_exact(bandit, behavior, counts, probs, mean_pi)
    return beta, j_hat, j


@dataclass(frozen=True)
class StabilityRow:
    """``biris theory stability`` at one bound M: the largest ``L`` reached, beta_emp, the two
    expectations, and Theorem 6's bound with ``M_eff = min(M, max_l)``.
    """

    M: float  # the constraint L(pi_theta_k, B) <= M
    max_l: float  # the largest L(pi_theta_k, B) reached (k < T, any buffer, any draws)
    beta_emp: float  # Definition 2's beta, measured
    expected_j_hat: float  # E_B E_O[J_hat_B(O(B))]
    expected_j: float  # E_B E_O[J(O(B))]
    theorem6: float  # (sum alpha)(2 + 2 M_eff) L1 L2 with M_eff = min(M, max_l)

    @property
    def reuse_bias(self) -> float:
        """``E_B E_O[J_hat] - E_B E_O[J]``."""
        return self.expected_j_hat - self.expected_j


# Slack for comparing exact sums that should tie (e.g. 0 vs 1e-17 at M = 0).
TOL = 1e-12
"""Slack for comparing exact sums that should tie (e.g. 0 against 1e-17 at M = 0)."""


@dataclass(frozen=True)
class StabilityResult:
    """Definition 2 and Theorems 5-6 measured for off-policy SPG: the set-up (bandit, behaviour,
    m, step sizes), what was enumerated, L1 and L2, and one ``StabilityRow`` per M.
    """

    bandit: Bandit
    behavior: np.ndarray
    m: int
    step_sizes: np.ndarray
    n_buffers: int
    n_sequences: int  # (K + 1)^T outcome sequences per buffer (m^T index sequences)
    l1: float
    l2: float
    reward_mass: float  # sum_tau R(tau) = K: Theorem 5's proof gives |RB| <= beta * this
    rows: list[StabilityRow]

    def theorem5_as_stated(self) -> list[bool]:
        """``|reuse bias| <= beta_emp``, per row (the paper's statement of Theorem 5).

        Returns:
          One verdict per row.
        """
        return [abs(r.reuse_bias) <= r.beta_emp + TOL for r in self.rows]

    def theorem5_as_proved(self) -> list[bool]:
        """``|reuse bias| <= beta_emp * sum_tau R(tau)``, per row (what Appendix A.6 proves).

        Returns:
          One verdict per row.
        """
        return [abs(r.reuse_bias) <= self.reward_mass * r.beta_emp + TOL for r in self.rows]

    def theorem6_holds(self) -> list[bool]:
        """``beta_emp <= (sum alpha)(2 + 2 M_eff) L1 L2``, per row (Theorem 6).

        Returns:
          One verdict per row.
        """
        return [r.beta_emp <= r.theorem6 + TOL for r in self.rows]

    def falls_with_M(self) -> bool:
        """Whether beta_emp and |reuse bias| never grow as M falls (rows taken in order of M).

        Returns:
          True when neither grows.
        """
        rows = sorted(self.rows, key=lambda r: r.M)
        beta = [r.beta_emp for r in rows]
        bias = [abs(r.reuse_bias) for r in rows]
        return all(a <= b + TOL for a, b in zip(beta, beta[1:])) and all(
            a <= b + TOL for a, b in zip(bias, bias[1:])
        )


DEFAULT_M_VALUES = (0.0, 0.1, 0.2, 0.4, 0.8, 1.6, math.inf)
"""The bounds M of ``biris theory stability``: 0 (pi stays pi_hat on B) ... inf (no bound)."""


def stability(
    m: int = 5,
    arm_means=(0.2, 0.5, 0.8),
    behavior=None,
    step_sizes=(1.0,),
    steps: int = 8,
    M_values=DEFAULT_M_VALUES,
) -> StabilityResult:
    """Definition 2, Theorem 5 and Theorem 6 measured for off-policy SPG, one row per M.

    K-armed Bernoulli bandit, behaviour = the initial softmax policy, T SPG steps,
    ``L(pi_theta_k, B) <= M`` kept by step truncation (M = inf: unconstrained). Exact over
    every buffer of size m and every sequence of the T draws.

    Args:
      m: buffer size (>= 1).
      arm_means: Bernoulli reward mean of each arm, each in [0, 1].
      behavior: ``pi_hat``, every entry > 0 (None: uniform).
      step_sizes: alpha_k: one value for every step, or T values.
      steps: T (>= 1).
      M_values: the bounds M >= 0 (inf allowed).

    Returns:
      A ``StabilityResult``.
    """
    bandit = Bandit(np.asarray(arm_means, dtype=np.float64))
    k = bandit.n_arms
    m = check_int("m", m, minimum=1)
    behavior = np.full(k, 1.0 / k) if behavior is None else check_policy("behavior", behavior, k)
    alphas = check_step_sizes(step_sizes, steps)
    bounds = [check_bound(M) for M in M_values]
    if not bounds:
        raise InputError("M_values must list at least one bound M >= 0")
    algos = [OffPolicySPG(bandit, behavior, m, alphas, M) for M in bounds]
    with np.errstate(invalid="ignore", divide="ignore"):  # arms with mean 0 or 1
        counts, probs = enumerate_buffers(bandit.outcome_probs(behavior), m)
    l1, l2 = theorem6_constants(bandit)
    rows = []
    for algo in algos:
        mean_pi, max_l = algo.run_exact(counts)
        beta = stability_constant(bandit, counts, mean_pi)
        j_hat, j = reuse_bias_exact(bandit, behavior, counts, probs, mean_pi)
        reached = float(max_l.max())
        bound6 = theorem6_bound(alphas, min(algo.M, reached), l1, l2)
        rows.append(StabilityRow(algo.M, reached, beta, j_hat, j, bound6))
    return StabilityResult(
        bandit=bandit,
        behavior=behavior,
        m=m,
        step_sizes=alphas,
        n_buffers=len(probs),
        n_sequences=(k + 1) ** len(alphas),
        l1=l1,
        l2=l2,
        reward_mass=float(k),
        rows=rows,
    )


def _m_label(M: float) -> str:
    return "inf" if math.isinf(M) else f"{M:g}"


def plot_stability(result: StabilityResult, path) -> Path:
    """Write a PNG: reuse bias and beta_emp against M (left), Theorem 6's bound (right).

    Uses matplotlib's Agg canvas directly (no pyplot, no global backend change). The
    folder of ``path`` is created.

    Args:
      result: what ``stability`` returned.
      path: the .png file to write.

    Returns:
      The path written.
    """
    path = check_png_path(path, create=True)
    rows = result.rows
    x = np.arange(len(rows))
    labels = [_m_label(r.M) for r in rows]
    fig, axes = new_figure(1, 2, figsize=(10, 4), layout="constrained")
    left, right = axes[0]
    left.plot(x, [abs(r.reuse_bias) for r in rows], "o-", label="|reuse bias| (exact)")
    left.plot(x, [r.beta_emp for r in rows], "s-", label="beta_emp (Definition 2)")
    left.plot(
        x,
        [result.reward_mass * r.beta_emp for r in rows],
        "^--",
        label=f"{result.reward_mass:g} x beta_emp (Theorem 5's proof)",
    )
    left.set(xlabel="M in L(pi, B) <= M", ylabel="value", title="Theorem 5")
    right.semilogy(x, [r.theorem6 for r in rows], "d-", color="C3", label="Theorem 6 bound")
    # log scale: a beta_emp of 0 (M = 0) is left out of this panel
    positive = [r.beta_emp if r.beta_emp > 0 else np.nan for r in rows]
    right.semilogy(x, positive, "s-", color="C1", label="beta_emp (0 not shown)")
    right.set(xlabel="M in L(pi, B) <= M", title="Theorem 6: (sum alpha)(2 + 2M) L1 L2")
    for ax in (left, right):
        ax.set_xticks(x, labels)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    k = result.bandit.n_arms
    fig.suptitle(
        f"Off-policy SPG on a {k}-armed bandit, m = {result.m}, T = {result.step_sizes.size}: "
        "exact over every buffer and every draw sequence",
        fontsize=10,
    )
    return save_png(fig, path, dpi=120)


def check_png_path(path, create: bool = False) -> Path:
    """A .png file path that can be written.

    Args:
      path: the candidate path.
      create: make its folder (parents too) if missing.

    Returns:
      The path, as a ``Path``.

    Raises:
      InputError: when it does not end in .png, or cannot be written.
    """
    path = _check_png_path(path, option="plot")
    if create:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(
                f"plot: cannot create the folder {str(path.parent)!r} ({err})"
            ) from err
    return path
