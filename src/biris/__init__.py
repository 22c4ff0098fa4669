"""biris: measure and control the Reuse Bias of off-policy reinforcement learning.

Reference implementation of "On the Reuse Bias in Off-Policy Reinforcement Learning"
(IJCAI 2023). Subpackages:

- ``biris.ope``: importance-sampling estimators (eq. 1) and the reuse-bias metrics
  (Definition 1).
- ``biris.regularizers``: the BIRIS penalty terms (Sec. 4.2-4.3, Appendix F).
- ``biris.diagnostics``: the actor-critic reuse error (Sec. 4.3) of any agent.
- ``biris.data``: logged episodes as the padded arrays the estimators take.
- ``biris.theory``: the paper's bounds and executable versions of its theorems.
"""

__version__ = "0.1.0"
