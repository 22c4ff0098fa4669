"""Theorems 1 and 2 on small bandits, by exact enumeration of every buffer.

A bandit is a one-step MDP, so a trajectory is (arm, reward) and the trajectory ratio is
``pi(a) / pi_hat(a)``. ``biris.theory.enumeration`` lists every buffer of size m with
its probability; the expectations below are exact sums, not Monte-Carlo estimates.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.special import softmax

from biris._checks import check_int, check_real
from biris.errors import InputError
from biris.theory.enumeration import Bandit, check_policy, enumerate_buffers


def simplex_grid(n_arms: int, resolution: int) -> np.ndarray:
    """All policies whose probabilities are multiples of ``1/resolution``: a finite class H.

    Args:
      n_arms: K, the number of arms.
      resolution: the grid's denominator (>= 1).

    Returns:
      The policies, shape ``(H, K)``, each row summing to 1.
    """
    n_arms = check_int("n_arms", n_arms, minimum=2)
    resolution = check_int("resolution", resolution, minimum=1)
    rows = [
        c for c in itertools.product(range(resolution + 1), repeat=n_arms) if sum(c) == resolution
    ]
    return np.array(rows, dtype=np.float64) / resolution


def is_estimates(rewarded_counts: np.ndarray, policies: np.ndarray, behavior: np.ndarray, m: int):
    """``J_hat_B(pi) = (1/m) sum_i pi(a_i)/pi_hat(a_i) r_i`` for every buffer x policy.

    The IS estimate (eq. (2) of the paper) of a one-step bandit, from each buffer's counts
    of rewarded draws per arm.

    Args:
      rewarded_counts: rewarded draws of each arm in each buffer, shape ``(B, K)``.
      policies: the policies, shape ``(H, K)``.
      behavior: ``pi_hat``, shape ``(K,)``, every entry > 0.
      m: the buffer size.

    Returns:
      ``J_hat``, shape ``(B, H)``.
    """
    return (rewarded_counts / behavior) @ policies.T / m


@dataclass(frozen=True)
class Theorem1Result:
    """Theorem 1 measured exactly: ``E_B[J_hat_B(O*(B))]`` against ``E_B[J(O*(B))]``.

    Fields: ``m``, the numbers of buffers and of policies enumerated, the two expectations,
    ``best_j`` (the best true return in H) and ``max_is_bias_fixed_policy`` (the largest
    ``|E_B[J_hat_B(pi)] - J(pi)|`` over fixed policies: 0 up to rounding, IS being unbiased
    for a policy that does not depend on the buffer).
    """

    m: int
    n_buffers: int
    n_hypotheses: int
    expected_j_hat: float  # E_B[J_hat_B(O*(B))]
    expected_j: float  # E_B[J(O*(B))]
    best_j: float  # max_{pi in H} J(pi)
    max_is_bias_fixed_policy: float  # max_pi |E_B[J_hat_B(pi)] - J(pi)|: IS unbiased

    @property
    def reuse_bias(self) -> float:
        """``E_B[J_hat(O*)] - E_B[J(O*)]``, >= 0 by Theorem 1."""
        return self.expected_j_hat - self.expected_j

    def rows(self) -> list[dict]:
        """The result as table rows.

        Returns:
          One ``{"quantity": ..., "value": ...}`` dict per figure, for ``biris theory theorem1``.
        """
        return [
            {"quantity": "buffers enumerated", "value": self.n_buffers},
            {"quantity": "|H| (policies)", "value": self.n_hypotheses},
            {"quantity": "E_B[J_hat(O*)]", "value": self.expected_j_hat},
            {"quantity": "E_B[J(O*)]", "value": self.expected_j},
            {"quantity": "reuse bias (gap)", "value": self.reuse_bias},
            {"quantity": "max_H J(pi)", "value": self.best_j},
            {"quantity": "max_H |E_B[J_hat(pi)] - J(pi)|", "value": self.max_is_bias_fixed_policy},
        ]


def theorem1(
    m: int = 5,
    arm_means=(0.2, 0.5, 0.8),
    behavior=None,
    resolution: int = 4,
) -> Theorem1Result:
    """Theorem 1: the buffer-optimal policy O*(B) = argmax_{pi in H} J_hat_B(pi) is overestimated.

    H is the finite class of policies on a simplex grid of the given resolution. Exact:
    every buffer of size m is enumerated with its multinomial probability.

    Args:
      m: buffer size (>= 1).
      arm_means: Bernoulli reward mean of each arm, each in [0, 1].
      behavior: ``pi_hat``, a probability vector with every entry > 0 (None: uniform).
      resolution: H = the policies whose probabilities are multiples of ``1/resolution``.

    Returns:
      A ``Theorem1Result``.
    """
    m = check_int("m", m, minimum=1)
    bandit = Bandit(np.asarray(arm_means, dtype=np.float64))
    k = bandit.n_arms
    behavior = np.full(k, 1.0 / k) if behavior is None else check_policy("behavior", behavior, k)
    if (behavior <= 0).any():
        raise InputError("behavior must give every arm a positive probability")
    policies = simplex_grid(k, resolution)
    counts, probs = enumerate_buffers(bandit.outcome_probs(behavior), m)
    j_hat = is_estimates(counts[:, 1::2], policies, behavior, m)  # (B, H)
    j_true = bandit.true_return(policies)  # (H,)
    chosen = np.argmax(j_hat, axis=1)  # first maximiser on ties
    rows = np.arange(len(chosen))
    return Theorem1Result(
        m=m,
        n_buffers=len(probs),
        n_hypotheses=len(policies),
        expected_j_hat=float(probs @ j_hat[rows, chosen]),
        expected_j=float(probs @ j_true[chosen]),
        best_j=float(j_true.max()),
        max_is_bias_fixed_policy=float(np.max(np.abs(probs @ j_hat - j_true))),
    )


def is_gradient(theta: np.ndarray, weighted: np.ndarray) -> np.ndarray:
    """``grad_theta`` of ``J_hat_B(pi_theta) = weighted @ softmax(theta)``, per buffer row.

    ``d pi_a / d theta = pi_a (e_a - pi)``, so the gradient is ``w * pi - (w . pi) pi``.

    Args:
      theta: softmax logits, shape ``(K,)``.
      weighted: each buffer's ``(1/m) sum_i r_i e_{a_i} / pi_hat(a_i)``, shape ``(B, K)``.

    Returns:
      The gradients, shape ``(B, K)``.
    """
    pi = softmax(theta)
    return weighted * pi - (weighted @ pi)[:, None] * pi


@dataclass(frozen=True)
class Theorem2Row:
    """Theorem 2 at one step size: ``E_B[J_hat_B(pi_theta')]``, ``E_B[J(pi_theta')]`` and the
    first-order term ``eta * (E|g|^2 - |E g|^2)`` of the proof.
    """

    step_size: float
    expected_j_hat: float  # E_B[J_hat_B(pi_theta')]
    expected_j: float  # E_B[J(pi_theta')]
    first_order: float  # step * (E|g|^2 - |E g|^2): the proof's leading term

    @property
    def reuse_bias(self) -> float:
        """``E_B[J_hat(pi_theta')] - E_B[J(pi_theta')]``, > 0 for small eta > 0 by Theorem 2."""
        return self.expected_j_hat - self.expected_j


def theorem2(
    m: int = 4,
    arm_means=(0.2, 0.5, 0.8),
    theta0=None,
    step_sizes=(0.0, 1e-3, 1e-2, 1e-1, 1.0),
) -> tuple[list[Theorem2Row], int]:
    """Theorem 2: one step of off-policy PG, ``theta' = theta + eta grad J_hat_B(pi_theta)``.

    Softmax policy pi_theta over the arms, behaviour pi_hat = pi_theta0 (independent of
    the buffer). Exact over all buffers of size m. The reuse bias is 0 at eta = 0 and, for
    small eta > 0, positive and close to the first-order term ``eta * tr Cov_B(grad J_hat)``.

    Args:
      m: buffer size (>= 1).
      arm_means: Bernoulli reward mean of each arm, each in [0, 1].
      theta0: the initial logits, which are also the behaviour policy's (None: zeros).
      step_sizes: the learning rates eta, each >= 0.

    Returns:
      ``(rows, n_buffers)``: one ``Theorem2Row`` per step size, and the number of buffers
      enumerated.
    """
    m = check_int("m", m, minimum=1)
    bandit = Bandit(np.asarray(arm_means, dtype=np.float64))
    k = bandit.n_arms
    theta0 = np.zeros(k) if theta0 is None else np.asarray(theta0, dtype=np.float64)
    if theta0.shape != (k,) or not np.isfinite(theta0).all():
        raise InputError(f"theta0 must be {k} finite logits, got {np.asarray(theta0).tolist()}")
    steps = [check_real("step size", s, low=0.0) for s in step_sizes]
    if not steps:
        raise InputError("step_sizes must list at least one step size")
    behavior = softmax(theta0)
    counts, probs = enumerate_buffers(bandit.outcome_probs(behavior), m)
    weighted = counts[:, 1::2] / behavior / m  # (B, K): J_hat_B(pi) = weighted @ pi
    grads = is_gradient(theta0, weighted)
    mean_g = probs @ grads
    trace_cov = float(probs @ np.sum(grads**2, axis=1) - mean_g @ mean_g)
    out = []
    for eta in steps:
        pis = softmax(theta0 + eta * grads, axis=1)  # (B, K)
        j_hat = np.sum(weighted * pis, axis=1)
        j_true = bandit.true_return(pis)
        out.append(Theorem2Row(eta, float(probs @ j_hat), float(probs @ j_true), eta * trace_cov))
    return out, len(probs)
