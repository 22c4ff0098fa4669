"""Definition 2 and Theorems 5-6 (Sec. 4.1, Appendix A.6-A.7), measured exactly on a bandit.

The algorithm is the off-policy stochastic PG of Appendix A.7 with step truncation
(``biris.theory.spg``), computed exactly over every buffer and every sequence of its own
draws. Both Definition 2's ``E_O[p^{O(B)}(tau)]`` and the reuse bias are linear in the
policy, so only the mean policy ``E_O[pi_{theta_T}]`` of each buffer is needed.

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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biris._checks import check_int
from biris._checks import check_png_path as _check_png_path
from biris._plotting import new_figure, save_png
from biris.errors import InputError
from biris.theory.enumeration import Bandit, check_policy, enumerate_buffers
from biris.theory.spg import OffPolicySPG, check_bound, check_step_sizes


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
