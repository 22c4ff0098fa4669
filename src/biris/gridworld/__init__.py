"""Exact MiniGrid MDPs: enumeration from the real env."""

from biris.gridworld.mdp import SUPPORTED_TASKS, GridMDP, build_mdp, goal_reward

__all__ = ["SUPPORTED_TASKS", "GridMDP", "build_mdp", "goal_reward"]
