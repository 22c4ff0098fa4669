"""Replay buffers for the off-policy agents (paper Sec. 5.3).

Both buffers store, with every transition, the behaviour log-density ``log pi_hat(a|s)`` of
the action actually taken (computed when it was taken), which BIRIS needs for its ratio.
Each buffer owns its ``np.random.Generator``. ``sample(batch_size)`` returns
``(batch, indices, weights)``; the learner returns TD errors and the training loop hands
them to ``update_priorities`` (a no-op for the uniform buffer).
"""

from biris.buffers.prioritized import PrioritizedReplayBuffer, SumTree
from biris.buffers.uniform import ReplayBuffer, Transition

__all__ = ["PrioritizedReplayBuffer", "ReplayBuffer", "SumTree", "Transition"]
