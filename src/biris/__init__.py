"""biris: measure and control the Reuse Bias of off-policy reinforcement learning.

Reference implementation of "On the Reuse Bias in Off-Policy Reinforcement Learning"
(IJCAI 2023). Subpackages, loaded on first use (``import biris`` then ``biris.ope``):

- ``biris.ope``: importance-sampling estimators (eq. (2)) and the reuse-bias metrics
  (Definition 1).
- ``biris.regularizers``: the BIRIS penalty terms (Sec. 4.2-4.3, Appendix F).
- ``biris.diagnostics``: the actor-critic reuse error (Sec. 4.3) of any agent.
- ``biris.data``: logged episodes as the padded arrays the estimators take.
- ``biris.rollouts``: test episodes of a batched policy in several environments at once.
- ``biris.theory``: the paper's bounds and executable versions of its theorems.
- ``biris.gridworld``: exact MiniGrid MDPs and the Table 1 harness (Sec. 5.2).
- ``biris.agents``: SAC and TD3 with prioritized replay and BIRIS, the trainer (Sec. 5.3).
- ``biris.buffers``: uniform and prioritized replay with behaviour log-densities.
- ``biris.experiments``: sweeps, the results store and the runner (local or Ray).
- ``biris.report``: tables, figures and rliable aggregates read from a store.
- ``biris.published``: the paper's and Tianshou's published numbers.
- ``biris.integrations``: torch forms of the BIRIS terms and Stable-Baselines3's SAC and
  TD3 with BIRIS (the ``sb3`` extra).

The command line (``biris ...``) lives in ``biris.cli``, which the library never imports.
"""

import lazy_loader

from biris import _compilation_cache

__version__ = "0.1.0"

_compilation_cache.enable()  # see biris._compilation_cache: where, and how to turn it off

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submodules=[
        "agents",
        "buffers",
        "data",
        "diagnostics",
        "experiments",
        "gridworld",
        "integrations",
        "ope",
        "published",
        "regularizers",
        "report",
        "rollouts",
        "theory",
    ],
)
