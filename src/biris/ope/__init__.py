"""Off-policy evaluation: importance-sampling estimators and reuse-bias metrics."""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "estimate": ["ESTIMATORS", "Estimate", "estimate"],
        "estimators": [
            "effective_sample_size",
            "log_ordinary_is",
            "log_ordinary_is_from_weights",
            "log_per_decision_is",
            "ordinary_is",
            "ordinary_is_from_weights",
            "per_decision_is",
            "prepare_log_ratio",
            "step_mask",
            "trajectory_log_weights",
            "weighted_is",
            "weighted_is_from_weights",
            "weighted_per_decision_is",
        ],
        "reuse": [
            "RELATIVE_FORMS",
            "BiasEstimate",
            "bootstrap_ci",
            "relative_reuse_bias",
            "reuse_bias",
            "reuse_error",
        ],
    },
)
