"""The off-policy stochastic PG of Appendix A.7 on a bandit, exactly and by sampling.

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
draws) is summed over every sequence of outcomes, each with its probability.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from biris._checks import check_int, check_real
from biris.errors import InputError
from biris.theory.enumeration import Bandit, check_policy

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
