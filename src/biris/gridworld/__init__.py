"""Exact MiniGrid MDPs: enumeration from the real env, exact evaluation, fast sampling.

- :func:`build_mdp` drives the real env to tabulate a task as a deterministic MDP over
  (cell, dir) (:class:`GridMDP`).
- :func:`exact_evaluation` (and :func:`exact_return`, :func:`goal_probability`,
  :func:`trajectory_kl`) evaluate tabular policies exactly by forward dynamic programming.
- :func:`sample_visit_counts` samples behaviour trajectories from the tables as visit
  counts; :func:`sample_visit_counts_env` does the same with the real env.
"""

from biris.gridworld.exact import (
    ExactEvaluation,
    exact_evaluation,
    exact_return,
    goal_probability,
    state_kl,
    trajectory_kl,
)
from biris.gridworld.mdp import SUPPORTED_TASKS, GridMDP, build_mdp, goal_reward
from biris.gridworld.sampling import VisitCounts, sample_visit_counts, sample_visit_counts_env

__all__ = [
    "SUPPORTED_TASKS",
    "ExactEvaluation",
    "GridMDP",
    "VisitCounts",
    "build_mdp",
    "exact_evaluation",
    "exact_return",
    "goal_probability",
    "goal_reward",
    "sample_visit_counts",
    "sample_visit_counts_env",
    "state_kl",
    "trajectory_kl",
]
