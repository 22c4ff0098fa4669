"""Off-policy evaluation: importance-sampling estimators and reuse-bias metrics."""

from biris.ope.estimators import (
    effective_sample_size,
    log_ordinary_is,
    log_ordinary_is_from_weights,
    log_per_decision_is,
    ordinary_is,
    ordinary_is_from_weights,
    per_decision_is,
    prepare_log_ratio,
    step_mask,
    trajectory_log_weights,
    weighted_is,
    weighted_is_from_weights,
    weighted_per_decision_is,
)
from biris.ope.reuse import (
    RELATIVE_FORMS,
    BiasEstimate,
    bootstrap_ci,
    relative_reuse_bias,
    reuse_bias,
    reuse_error,
)

__all__ = [
    "RELATIVE_FORMS",
    "BiasEstimate",
    "bootstrap_ci",
    "effective_sample_size",
    "log_ordinary_is",
    "log_ordinary_is_from_weights",
    "log_per_decision_is",
    "ordinary_is",
    "ordinary_is_from_weights",
    "per_decision_is",
    "prepare_log_ratio",
    "relative_reuse_bias",
    "reuse_bias",
    "reuse_error",
    "step_mask",
    "trajectory_log_weights",
    "weighted_is",
    "weighted_is_from_weights",
    "weighted_per_decision_is",
]
