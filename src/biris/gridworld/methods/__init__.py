"""Training methods of the MiniGrid harness, one registered family per module.

- ``biris``: PG on the buffer with the BIRIS penalty (alpha = 0: plain PG);
- ``ppo_clip``: PPO's clipped ratio;
- ``kl_penalty``: a KL(pi_hat || pi) penalty over the visited states;
- ``truncated``: truncated importance weights;
- ``splitting``: sample splitting and cross-fitting.

A family of one's own is a module that calls ``register_family`` (see ``registry``);
importing it makes its name usable in a ``Method`` and in method specs.
"""

from biris.gridworld.methods import biris, kl_penalty, ppo_clip, splitting, truncated  # noqa: F401
from biris.gridworld.methods.registry import (
    SPLITS,
    Family,
    TrainInputs,
    estimate,
    families,
    get_family,
    register_family,
)

__all__ = [
    "SPLITS",
    "Family",
    "TrainInputs",
    "estimate",
    "families",
    "get_family",
    "register_family",
]
