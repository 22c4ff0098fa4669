"""The built-in layouts of a report, each registered on import (``biris.report.layout``).

- ``table1``: Table 1 of the paper, its details, box plots and rliable's odds.
- ``tradeoff``: BIRIS against the simpler remedies at equal true improvement.
- ``remedies``: every remedy's frontier, and BIRIS against each at equal true improvement.
- ``alpha-fit``: the BIRIS alpha that fits the paper's BIRIS columns of Table 1.
- ``grad-steps``: the bias over gradient steps.
- ``table2``: Table 2, its curves, the published curves and rliable's aggregates.
- ``ablation``: one row per value of the swept parameter, with curves.
- ``curves``: any task's training runs (a user's own sweep, ``biris train --store``).
- ``plain``: the mean of every metric; the layout of any name nobody registered.
"""

from biris.report.layouts import (  # noqa: F401
    ablation,
    alpha_fit,
    curves,
    grad_steps,
    plain,
    remedies,
    table1,
    table2,
    tradeoff,
)
