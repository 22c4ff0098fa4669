"""The paper's claims C1-C11, each judged from a report's sections by a stated rule.

Verdicts: "reproduced", "partly reproduced", "not reproduced", or "not testable at this
budget" (with why). MiniGrid claims (C1-C6, ``claims.minigrid``) count cells of a Table 1
sweep (the one with the most seeds judges; the others are shown as smaller budgets);
MuJoCo claims (C7-C11, ``claims.mujoco``) use rliable's probability of improvement
P(X > Y) with its 95% stratified-bootstrap CI: reproduced when the CI lies on the claimed
side of 0.5, not reproduced when it lies on the other side, not testable when it spans
0.5, when every method scores the same (a saturated task), or with fewer than
``MIN_SEEDS`` seeds. Claims C12-C14 (``claims.remedies``) are ours, not the paper's,
and say so in their text: BIRIS against PPO's clip and a KL penalty at matched true
improvement, and sample splitting. Each claim registers itself (``biris.report.claim``)
on import.
"""

from biris.report.claims import minigrid, mujoco, remedies  # noqa: F401  (C1-C6, C7-C11, C12-C14)
