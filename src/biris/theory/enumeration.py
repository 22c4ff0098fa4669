"""Exact expectations over every possible replay buffer of a one-step (bandit) task.

A buffer of m i.i.d. one-step trajectories is, for importance sampling, fully described
by how many times each outcome (action, reward) occurs: a count vector with a multinomial
probability. Enumerating all ``C(m + k - 1, k - 1)`` count vectors gives expectations over
buffers with no sampling error.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from biris._checks import check_int
from biris.errors import InputError

# Above this many buffers, enumeration is refused (memory and time grow with it).
MAX_BUFFERS = 5_000_000
"""The most buffers ``enumerate_buffers`` enumerates; more are refused (memory and time)."""


@dataclass(frozen=True)
class Bandit:
    """A K-armed bandit with Bernoulli rewards; outcome o = (arm, reward) in arm-major order."""

    arm_means: np.ndarray  # (K,), each in [0, 1]

    def __post_init__(self):
        means = np.asarray(self.arm_means, dtype=np.float64)
        if means.ndim != 1 or means.size < 2:
            raise InputError(f"arm_means must list at least 2 arms, got {means.tolist()}")
        if np.isnan(means).any() or (means < 0).any() or (means > 1).any():
            raise InputError(f"arm_means must each lie in [0, 1], got {means.tolist()}")
        object.__setattr__(self, "arm_means", means)

    @property
    def n_arms(self) -> int:
        """K, the number of arms."""
        return self.arm_means.size

    def outcome_probs(self, policy: np.ndarray) -> np.ndarray:
        """P(arm, reward) under ``policy``, entries (a, r=0), (a, r=1), ...

        Args:
          policy: a probability vector over the arms, shape ``(K,)``.

        Returns:
          The outcome probabilities, shape ``(2K,)``.
        """
        policy = check_policy("policy", policy, self.n_arms)
        return np.stack([policy * (1 - self.arm_means), policy * self.arm_means], -1).ravel()

    def true_return(self, policies: np.ndarray) -> np.ndarray:
        """``J(pi) = sum_a pi(a) mu_a``, for one policy or a batch.

        Args:
          policies: shape ``(K,)`` or ``(..., K)``.

        Returns:
          ``J``, shape ``()`` or ``(...)``.
        """
        return np.asarray(policies) @ self.arm_means


def check_policy(name: str, policy, n_arms: int) -> np.ndarray:
    """Check that ``policy`` is a probability vector over ``n_arms`` arms.

    Args:
      name: the argument's name, for the error message.
      policy: the candidate, array-like.
      n_arms: K.

    Returns:
      The policy as a float64 array of shape ``(K,)``.

    Raises:
      InputError: on another shape, NaN, a negative entry or a sum other than 1.
    """
    policy = np.asarray(policy, dtype=np.float64)
    if policy.shape != (n_arms,):
        raise InputError(f"{name} must have shape ({n_arms},), got {policy.shape}")
    if np.isnan(policy).any() or (policy < 0).any() or abs(policy.sum() - 1) > 1e-9:
        raise InputError(f"{name} must be a probability vector, got {policy.tolist()}")
    return policy


def n_buffers(m: int, n_outcomes: int) -> int:
    """Number of distinct count vectors of m draws over n_outcomes outcomes.

    Args:
      m: draws (the buffer size).
      n_outcomes: outcomes per draw.

    Returns:
      ``C(m + n_outcomes - 1, n_outcomes - 1)``.
    """
    return math.comb(m + n_outcomes - 1, n_outcomes - 1)


def enumerate_buffers(outcome_probs, m: int) -> tuple[np.ndarray, np.ndarray]:
    """All count vectors of m i.i.d. draws and their multinomial probabilities.

    Args:
      outcome_probs: the probability of each outcome of one draw, shape ``(k,)``.
      m: draws (the buffer size).

    Returns:
      ``(counts, probs)``: ``counts`` of shape ``(B, k)`` and ``probs`` of shape ``(B,)``,
      summing to 1.

    Raises:
      InputError: when there would be more than ``MAX_BUFFERS`` buffers.
    """
    from scipy.special import gammaln  # here: `biris --help` imports this module

    m = check_int("m", m, minimum=1)
    p = np.asarray(outcome_probs, dtype=np.float64)
    k = p.size
    total = n_buffers(m, k)
    if total > MAX_BUFFERS:
        raise InputError(
            f"{total} buffers (m={m}, {k} outcomes) is more than the {MAX_BUFFERS} that can be "
            "enumerated: lower m or the number of arms"
        )
    combos = np.array(list(itertools.combinations_with_replacement(range(k), m)), dtype=np.int64)
    counts = np.zeros((total, k), dtype=np.int64)
    np.add.at(counts, (np.repeat(np.arange(total), m), combos.ravel()), 1)
    with np.errstate(divide="ignore"):
        log_p = np.log(p)
    log_terms = np.where(counts > 0, counts * log_p, 0.0)
    log_prob = gammaln(m + 1) - gammaln(counts + 1).sum(1) + log_terms.sum(1)
    return counts, np.exp(log_prob)
