"""Exact MiniGrid MDPs: enumeration from the real env, exact evaluation, fast sampling.

- :func:`build_mdp` drives the real env to tabulate a task as a deterministic MDP over
  (cell, dir) (:class:`GridMDP`).
- :func:`exact_evaluation` (and :func:`exact_return`, :func:`goal_probability`,
  :func:`trajectory_kl`) evaluate tabular policies exactly by forward dynamic programming.
- :func:`sample_visit_counts` samples behaviour trajectories from the tables as visit
  counts; :func:`sample_visit_counts_env` does the same with the real env.
"""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "exact": [
            "ExactEvaluation",
            "exact_evaluation",
            "exact_return",
            "goal_probability",
            "state_kl",
            "trajectory_kl",
        ],
        "mdp": ["SUPPORTED_TASKS", "GridMDP", "build_mdp", "goal_reward"],
        "sampling": ["VisitCounts", "sample_visit_counts", "sample_visit_counts_env"],
    },
)
