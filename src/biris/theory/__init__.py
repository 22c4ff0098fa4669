"""The paper's bounds and executable, measured versions of its theorems."""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "bandit": [
            "Theorem1Result",
            "Theorem2Row",
            "is_gradient",
            "simplex_grid",
            "theorem1",
            "theorem2",
        ],
        "bounds": ["finite_class_bound", "theorem4_bound"],
        "construction": [
            "ExampleRow",
            "Theorem3Environment",
            "Theorem3Simulation",
            "appendix_e_example",
            "simulate_theorem3",
            "theorem3_environment",
        ],
        "enumeration": ["Bandit", "enumerate_buffers", "n_buffers"],
        "spg": ["OffPolicySPG", "simulate_reuse_error"],
        "stability": [
            "StabilityResult",
            "StabilityRow",
            "plot_stability",
            "stability",
            "stability_constant",
            "theorem6_bound",
            "theorem6_constants",
        ],
    },
)
