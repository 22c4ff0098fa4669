"""The paper's bounds and executable, measured versions of its theorems."""

from biris.theory.bandit import (
    Theorem1Result,
    Theorem2Row,
    is_gradient,
    simplex_grid,
    theorem1,
    theorem2,
)
from biris.theory.bounds import finite_class_bound, theorem4_bound
from biris.theory.construction import (
    ExampleRow,
    Theorem3Environment,
    Theorem3Simulation,
    appendix_e_example,
    simulate_theorem3,
    theorem3_environment,
)
from biris.theory.enumeration import Bandit, enumerate_buffers, n_buffers
from biris.theory.stability import (
    OffPolicySPG,
    StabilityResult,
    StabilityRow,
    plot_stability,
    stability,
    stability_constant,
    theorem6_bound,
    theorem6_constants,
)

__all__ = [
    "Bandit",
    "OffPolicySPG",
    "StabilityResult",
    "StabilityRow",
    "plot_stability",
    "stability",
    "stability_constant",
    "theorem6_bound",
    "theorem6_constants",
    "ExampleRow",
    "Theorem1Result",
    "Theorem2Row",
    "Theorem3Environment",
    "Theorem3Simulation",
    "appendix_e_example",
    "enumerate_buffers",
    "finite_class_bound",
    "is_gradient",
    "n_buffers",
    "simplex_grid",
    "simulate_theorem3",
    "theorem1",
    "theorem2",
    "theorem3_environment",
    "theorem4_bound",
]
