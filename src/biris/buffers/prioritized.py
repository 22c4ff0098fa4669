"""Proportional prioritized replay (Schaul et al., 2016) on a sum tree.

``P(i) = p_i / sum_j p_j`` with ``p_i = (|delta_i| + eps)^alpha``; a new transition gets the
largest priority seen so far. The importance weight of a sampled ``i`` is
``w_i = (N P(i))^-beta / max_j (N P(j))^-beta = (p_i / min_j p_j)^-beta`` (N = stored
transitions), so the largest possible weight is 1. Sampling and updates are O(log N)
and vectorised over the batch; a min tree alongside gives ``min_j p_j``.
"""

from __future__ import annotations

import numpy as np

from biris._checks import check_int, check_real
from biris.buffers.uniform import ReplayBuffer, Transition
from biris.errors import InputError


class SumTree:
    """A binary tree over ``capacity`` leaves whose nodes hold the sum (and min) below them.

    Leaves beyond the filled part hold 0 (sum) and +inf (min). ``find(u)`` returns the
    first leaf whose cumulative sum exceeds ``u``: a leaf of priority 0 is never returned.
    """

    def __init__(self, capacity: int):
        self.capacity = check_int("capacity", capacity, minimum=1)
        self.n_leaves = 1 << max(0, (capacity - 1).bit_length())
        self.sums = np.zeros(2 * self.n_leaves, np.float64)
        self.mins = np.full(2 * self.n_leaves, np.inf, np.float64)

    @property
    def total(self) -> float:
        """The sum of every leaf: the normaliser of ``P(i)``."""
        return float(self.sums[1])

    @property
    def min(self) -> float:
        """The smallest leaf: the largest importance weight's denominator."""
        return float(self.mins[1])

    def __getitem__(self, indices) -> np.ndarray:
        return self.sums[self.n_leaves + np.asarray(indices)]

    def update(self, indices, values) -> None:
        """Set leaves ``indices`` to ``values`` (each >= 0) and refresh their ancestors.

        Args:
          indices: leaf indices.
          values: their new values, each >= 0.
        """
        node = self.n_leaves + np.asarray(indices, np.int64).reshape(-1)
        values = np.asarray(values, np.float64).reshape(-1)
        if node.size == 0:
            return
        if (values < 0).any() or not np.isfinite(values).all():
            raise ValueError("priorities must be finite and >= 0")
        self.sums[node] = values
        self.mins[node] = values
        while node[0] > 1:
            node = node >> 1
            self.sums[node] = self.sums[2 * node] + self.sums[2 * node + 1]
            self.mins[node] = np.minimum(self.mins[2 * node], self.mins[2 * node + 1])

    def leaves(self, n: int) -> np.ndarray:
        """The first ``n`` leaves (the priorities of the stored transitions).

        Args:
          n: how many.

        Returns:
          The leaves, shape ``(n,)``.
        """
        return self.sums[self.n_leaves : self.n_leaves + n].copy()

    def set_leaves(self, values) -> None:
        """Reset the tree to these first leaves (the rest unset) and rebuild every node above them.

        The result equals, bit for bit, the tree that ``update`` left with those leaves (each
        set at least once, as a buffer's stored transitions are): every node holds the sum
        (min) of its two children, whatever the order of the updates.

        Args:
          values: the first leaves, each >= 0.
        """
        values = np.asarray(values, np.float64).reshape(-1)
        if values.size > self.capacity:
            raise ValueError(f"at most {self.capacity} leaves, got {values.size}")
        if (values < 0).any() or not np.isfinite(values).all():
            raise ValueError("priorities must be finite and >= 0")
        n = self.n_leaves
        self.sums[:] = 0.0
        self.mins[:] = np.inf
        self.sums[n : n + values.size] = values
        self.mins[n : n + values.size] = values
        while n > 1:
            n >>= 1
            node = np.arange(n, 2 * n)
            self.sums[node] = self.sums[2 * node] + self.sums[2 * node + 1]
            self.mins[node] = np.minimum(self.mins[2 * node], self.mins[2 * node + 1])

    def find(self, u) -> np.ndarray:
        """Leaf index for each prefix-sum query ``u`` in ``[0, total)``.

        Args:
          u: the queries.

        Returns:
          The leaf of each, an integer array shaped as ``u``.
        """
        u = np.array(u, np.float64).reshape(-1)
        node = np.ones(u.shape, np.int64)
        while node[0] < self.n_leaves:
            left = self.sums[2 * node]
            right = u >= left
            u = np.where(right, u - left, u)
            node = 2 * node + right
        return node - self.n_leaves


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional PER: ``sample`` draws i with probability ``p_i / sum p`` (i.i.d.).

    ``alpha`` is the priority exponent; ``beta`` the importance-weight exponent, which
    the training loop anneals (set the attribute); ``eps`` keeps priorities positive.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        rng: np.random.Generator,
        *,
        alpha: float = 0.6,
        beta: float = 0.4,
        eps: float = 1e-6,
    ):
        super().__init__(capacity, obs_dim, act_dim, rng)
        self.alpha = check_real("alpha", alpha, low=0.0)
        self.beta = check_real("beta", beta, low=0.0, high=1.0)
        self.eps = check_real("eps", eps, low=0.0, low_open=True)
        self.tree = SumTree(capacity)
        self.max_priority = 1.0

    def add(self, obs, action, reward, next_obs, terminated, behavior_logp) -> int:
        """Store one transition with the largest priority seen so far (so it is sampled soon).

        Args:
          obs: the observation the action was taken in.
          action: the action.
          reward: the reward.
          next_obs: the next observation.
          terminated: whether the episode ended in a terminal state (not a truncation).
          behavior_logp: ``log pi_hat(a|s)`` of the action, when it was taken.

        Returns:
          The slot it went to.
        """
        i = super().add(obs, action, reward, next_obs, terminated, behavior_logp)
        self.tree.update([i], [self.max_priority])
        return i

    def probabilities(self) -> np.ndarray:
        """``P(i)`` of every stored transition (for tests and diagnostics).

        Returns:
          The probabilities, shape ``(size,)``, summing to 1.
        """
        p = self.tree[np.arange(self.size)]
        return p / p.sum()

    def sample(self, batch_size: int) -> tuple[Transition, np.ndarray, np.ndarray]:
        """``(batch, indices, weights)`` with ``weights = (p_i / min_j p_j)^-beta``.

        Args:
          batch_size: transitions to draw (with replacement, proportionally to priority).

        Returns:
          The ``Transition`` batch, its slots and its importance weights (float32).
        """
        batch_size = self._check_batch(batch_size)
        u = self.rng.random(batch_size) * self.tree.total
        idx = np.minimum(self.tree.find(u), self.size - 1)
        weights = (self.tree[idx] / self.tree.min) ** (-self.beta)
        return self.gather(idx), idx, weights.astype(np.float32)

    def state_dict(self) -> dict:
        """The uniform buffer's state, with the priorities of the stored transitions (the sum
        tree's leaves), ``max_priority`` and the exponents.

        Returns:
          The state, arrays and JSON-able scalars.
        """
        return {
            **super().state_dict(),
            "priorities": self.tree.leaves(self.size),
            "max_priority": self.max_priority,
            "alpha": self.alpha,
            "beta": self.beta,
            "eps": self.eps,
        }

    def load_state_dict(self, state: dict) -> None:
        """Put back a state of ``state_dict``, priorities and exponents included.

        Args:
          state: what ``state_dict`` returned (checked before anything is changed).
        """
        super().load_state_dict(state)  # checks the priorities and exponents too
        self.tree.set_leaves(state["priorities"])
        for name in ("alpha", "beta", "eps", "max_priority"):
            setattr(self, name, float(state[name]))

    def _check_state(self, state) -> None:
        super()._check_state(state)
        what = "the prioritized replay buffer's state"
        priorities = state.get("priorities")
        if not (
            isinstance(priorities, np.ndarray)
            and priorities.dtype == np.float64
            and priorities.shape == (state["size"],)
            and np.isfinite(priorities).all()
            and (priorities >= 0).all()
        ):
            raise InputError(
                f"{what}: priorities must be a float64 array, finite and >= 0, "
                "of one per stored transition"
            )
        for name, check in (
            ("alpha", dict(low=0.0)),
            ("beta", dict(low=0.0, high=1.0)),
            ("eps", dict(low=0.0, low_open=True)),
            ("max_priority", dict(low=0.0, low_open=True)),
        ):
            check_real(f"{what}: {name}", state.get(name), **check)

    def update_priorities(self, indices, td_errors) -> None:
        """``p_i = (|delta_i| + eps)^alpha`` for the sampled ``indices``.

        Args:
          indices: the slots ``sample`` returned.
          td_errors: their TD errors ``delta_i``.
        """
        td = np.abs(np.asarray(td_errors, np.float64)).reshape(-1)
        if not np.isfinite(td).all():
            raise ValueError("td_errors contain non-finite entries")
        p = (td + self.eps) ** self.alpha
        self.tree.update(indices, p)
        self.max_priority = max(self.max_priority, float(p.max()))
