"""High-probability bounds on the reuse error (Theorem 4 and Appendix C)."""

from __future__ import annotations

import math

from biris._checks import check_int, check_real


def theorem4_bound(m: int, eps1: float, eps2: float, delta: float = 0.05) -> float:
    """Theorem 4: with probability >= 1 - delta over a buffer of m i.i.d. trajectories,

    ``|eps_RE| <= sqrt((m eps1 + log(m^2 / delta)) / (m - 1)) + eps2``

    (eq. (11) of the paper) where ``eps1 = KL[p^{O(B)} || p^{pi_hat}]`` (the trajectory KL of
    the trained policy) and ``eps2 = mean_i |1 - p^{O(B)}(tau_i) / p^{pi_hat}(tau_i)|`` over
    the buffer (``biris.regularizers.biris_penalty``). Needs returns in [0, 1].

    Args:
      m: buffer size (trajectories, >= 2).
      eps1: the trajectory KL, >= 0.
      eps2: the buffer term, >= 0.
      delta: failure probability, in (0, 1).

    Returns:
      The bound on ``|eps_RE|``.
    """
    m = check_int("m", m, minimum=2)
    eps1 = check_real("eps1", eps1, low=0.0)
    eps2 = check_real("eps2", eps2, low=0.0)
    delta = check_real("delta", delta, low=0.0, high=1.0, low_open=True, high_open=True)
    return math.sqrt((m * eps1 + math.log(m * m / delta)) / (m - 1)) + eps2


def finite_class_bound(m: int, max_ratio: float, n_hypotheses: int, delta: float = 0.05) -> float:
    """Appendix C (finite hypothesis class, Hoeffding + union bound): with prob. >= 1 - delta,

    ``|eps_RE| <= sqrt(max_ratio^2 / (2 m) * log(2 |H| / delta))``

    where ``max_ratio = max_{pi in H, tau} p^pi(tau) / p^{pi_hat}(tau)``.

    Args:
      m: buffer size (trajectories, >= 1).
      max_ratio: the largest trajectory ratio over H and trajectories (> 0).
      n_hypotheses: ``|H|`` (>= 1).
      delta: failure probability, in (0, 1).

    Returns:
      The bound on ``|eps_RE|``.
    """
    m = check_int("m", m, minimum=1)
    max_ratio = check_real("max_ratio", max_ratio, low=0.0, low_open=True)
    n_hypotheses = check_int("n_hypotheses", n_hypotheses, minimum=1)
    delta = check_real("delta", delta, low=0.0, high=1.0, low_open=True, high_open=True)
    return math.sqrt(max_ratio**2 / (2 * m) * math.log(2 * n_hypotheses / delta))
