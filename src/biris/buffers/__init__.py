"""Replay buffers for the off-policy agents (paper Sec. 5.3).

Both buffers store, with every transition, the behaviour log-density ``log pi_hat(a|s)`` of
the action actually taken (computed when it was taken), which BIRIS needs for its ratio.
Each buffer owns its ``np.random.Generator``. ``sample(batch_size)`` returns
``(batch, indices, weights)``; the learner returns TD errors and the training loop hands
them to ``update_priorities`` (a no-op for the uniform buffer).
"""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "prioritized": ["PrioritizedReplayBuffer", "SumTree"],
        "uniform": ["ReplayBuffer", "Transition"],
    },
)
