"""Reuse error and reuse bias (paper Definition 1) over many independent buffers.

For a run k (one buffer B_k, one trained policy pi_k = O(pi_0, B_k)):

- reuse error  ``eps_RE,k = J_hat_{B_k}(pi_k) - J(pi_k)``,
- reuse bias   ``eps_RB = E_B[eps_RE]``, estimated by the mean over runs,
- relative reuse bias in two forms:
  ``"ratio_of_means"``: ``(mean J_hat - mean J) / mean J`` (what the paper's code prints
  for Table 1), and ``"mean_of_ratios"``: ``mean_k (J_hat_k - J_k) / J_k``.

Confidence intervals are percentile bootstraps over runs (``scipy.stats.bootstrap``,
paired: a run's J_hat and J are resampled together).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats

from biris._checks import (
    check_array,
    check_finite_array,
    check_int,
    check_real,
    check_same_shape,
)
from biris.errors import InputError

RelativeForm = Literal["ratio_of_means", "mean_of_ratios"]
"""How ``relative_reuse_bias`` relates the bias to J: a ratio of means or a mean of ratios."""
RELATIVE_FORMS: tuple[str, ...] = ("ratio_of_means", "mean_of_ratios")
"""The values of ``RelativeForm``; ``"ratio_of_means"`` is the figure of the paper's Table 1."""


@dataclass(frozen=True)
class BiasEstimate:
    """A point estimate over ``n_runs`` runs and its bootstrap CI (NaN when not asked)."""

    value: float
    ci_low: float
    ci_high: float
    n_runs: int
    confidence: float | None


def _runs(j_hat, j) -> tuple[np.ndarray, np.ndarray]:
    j_hat = np.asarray(check_array("j_hat", j_hat), dtype=np.float64)
    j = np.asarray(check_array("j", j), dtype=np.float64)
    if j_hat.ndim != 1:
        raise InputError(f"j_hat must be a 1-D array of runs, got shape {j_hat.shape}")
    check_same_shape("j", j, "j_hat", j_hat)
    if j_hat.size == 0:
        raise InputError("empty batch: at least one run is needed")
    check_finite_array("j_hat", j_hat)
    check_finite_array("j", j)
    return j_hat, j


def reuse_error(j_hat, j) -> np.ndarray:
    """Per-run reuse error ``J_hat(pi_k) - J(pi_k)`` (Definition 1, eq. (4) of the paper).

    Args:
      j_hat: the estimate ``J_hat(pi_k)`` of each run ``k`` (e.g. IS on its own buffer),
        shape ``(n_runs,)``.
      j: the true return ``J(pi_k)`` of the same runs, shape ``(n_runs,)``.

    Returns:
      The reuse error of each run, shape ``(n_runs,)``.
    """
    j_hat, j = _runs(j_hat, j)
    return j_hat - j


def _takes_axis(statistic) -> bool:
    try:
        params = inspect.signature(statistic).parameters
    except (TypeError, ValueError):  # a builtin without a signature: call it plainly
        return False
    return "axis" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _check_statistic(statistic, samples, vectorized: bool) -> None:
    """Call ``statistic`` on the samples (and, vectorised, on a batch of two) before scipy
    does, so that a statistic of the wrong form is named with the form it must have."""
    form = (
        "statistic(*samples, axis) reducing along axis (one value per resample)"
        if vectorized
        else "statistic(*samples) -> one number"
    )
    try:
        if vectorized:
            out = np.asarray(statistic(*(np.stack([x, x]) for x in samples), axis=-1))
            want = (2,)
        else:
            out = np.asarray(statistic(*samples))
            want = ()
    except Exception as err:
        raise InputError(
            f"statistic must be {form}, for {len(samples)} sample(s) of shape "
            f"{samples[0].shape}; calling it failed: {type(err).__name__}: {err}"
        ) from err
    if out.shape != want:
        raise InputError(
            f"statistic must be {form}; on {len(samples)} sample(s) of shape "
            f"{samples[0].shape} it returned shape {out.shape}"
        )


def bootstrap_ci(
    statistic,
    *samples,
    confidence: float = 0.95,
    n_resamples: int = 9999,
    seed: int = 0,
    paired: bool = True,
) -> tuple[float, float]:
    """Percentile bootstrap CI of ``statistic(*samples)``, through ``scipy.stats.bootstrap``.

    The statistic takes one of two forms, told apart by whether it has a parameter named
    ``axis`` (or ``**kwargs``):

    - plain: ``statistic(*samples) -> float``, called once per resample with 1-D arrays,
      e.g. ``lambda w, r: np.sum(w * r) / np.sum(w)``;
    - vectorised (scipy's form, much faster): ``statistic(*samples, axis) -> array``,
      called on batches of resamples stacked on the leading axes and reducing along
      ``axis``, e.g. ``lambda x, axis=-1: np.mean(x, axis=axis)``.

    It is called on the samples before the bootstrap starts; one of the wrong form is
    refused then with an ``InputError`` that names the form it must have.

    Args:
      statistic: the function of the samples, plain or vectorised (above).
      *samples: one or more 1-D arrays of runs, each of at least 2 entries; of one length
        when ``paired``.
      confidence: the CI's level, in (0, 1).
      n_resamples: bootstrap resamples.
      seed: the resampling's seed.
      paired: resample the runs, a run's values together (the samples then share their
        length); False: each sample resampled on its own.

    Returns:
      ``(low, high)``.
    """
    check_real("confidence", confidence, low=0.0, high=1.0, low_open=True, high_open=True)
    check_int("n_resamples", n_resamples, minimum=1)
    check_int("seed", seed, minimum=0)
    if not callable(statistic):
        raise InputError(f"statistic must be a function of the samples, got {statistic!r}")
    if not samples:
        raise InputError("bootstrap_ci needs at least one sample after the statistic")
    samples = tuple(
        np.asarray(check_array(f"sample {i}", x), dtype=np.float64) for i, x in enumerate(samples)
    )
    for i, x in enumerate(samples):
        if x.ndim != 1:
            raise InputError(f"sample {i} must be a 1-D array of runs, got shape {x.shape}")
        check_finite_array(f"sample {i}", x)
    n = len(samples[0])
    if paired and any(len(x) != n for x in samples):
        raise InputError(
            "paired samples must have one length (a run's values together), got lengths "
            f"{[len(x) for x in samples]}; pass paired=False to resample each on its own"
        )
    if min(len(x) for x in samples) < 2:
        raise InputError(f"a bootstrap CI needs at least 2 runs, got {min(map(len, samples))}")
    vectorized = _takes_axis(statistic)
    _check_statistic(statistic, samples, vectorized)
    res = stats.bootstrap(
        samples,
        statistic,
        paired=paired,
        vectorized=vectorized,
        confidence_level=confidence,
        n_resamples=n_resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _estimate(statistic, samples, confidence, n_resamples, seed) -> BiasEstimate:
    check_int("seed", seed, minimum=0)
    if confidence is not None:
        check_real("confidence", confidence, low=0.0, high=1.0, low_open=True, high_open=True)
        check_int("n_resamples", n_resamples, minimum=1)
    value = float(statistic(*samples, axis=-1))
    if confidence is None:
        lo = hi = float("nan")
    else:
        lo, hi = bootstrap_ci(
            statistic, *samples, confidence=confidence, n_resamples=n_resamples, seed=seed
        )
    return BiasEstimate(value, lo, hi, len(samples[0]), confidence)


def _mean_error(j_hat, j, axis=-1):
    return np.mean(j_hat - j, axis=axis)


def _ratio_of_means(j_hat, j, axis=-1):
    mean_j = np.mean(j, axis=axis)
    return (np.mean(j_hat, axis=axis) - mean_j) / mean_j


def _mean_of_ratios(j_hat, j, axis=-1):
    return np.mean((j_hat - j) / j, axis=axis)


def reuse_bias(
    j_hat, j, *, confidence: float | None = 0.95, n_resamples: int = 9999, seed: int = 0
) -> BiasEstimate:
    """Reuse bias ``E_B[J_hat(O(B)) - J(O(B))]`` estimated over runs, with a bootstrap CI.

    The reuse bias of Definition 1 (eq. (5) of the paper): the mean over runs of the reuse
    error, each run an independent buffer ``B`` and the policy ``O(B)`` trained on it.

    Args:
      j_hat: the estimate ``J_hat(pi_k)`` of each run ``k`` (e.g. IS on its own buffer),
        shape ``(n_runs,)``.
      j: the true return ``J(pi_k)`` of the same runs, shape ``(n_runs,)``.
      confidence: level of the bootstrap CI in (0, 1), or None for no CI (NaN bounds).
      n_resamples: bootstrap resamples.
      seed: seed of the bootstrap's generator.

    Returns:
      A ``BiasEstimate``: the mean reuse error and its paired bootstrap CI.
    """
    j_hat, j = _runs(j_hat, j)
    return _estimate(_mean_error, (j_hat, j), confidence, n_resamples, seed)


def relative_reuse_bias(
    j_hat,
    j,
    *,
    form: RelativeForm = "ratio_of_means",
    confidence: float | None = 0.95,
    n_resamples: int = 9999,
    seed: int = 0,
) -> BiasEstimate:
    """Relative reuse bias; ``form="ratio_of_means"`` is the paper's Table 1 figure.

    ``ratio_of_means``: ``(mean J_hat - mean J) / mean J``, the figure of Table 1 (and of
    the public MiniGrid script); ``mean_of_ratios``: ``mean((J_hat - J) / J)``.

    Args:
      j_hat: the estimate ``J_hat(pi_k)`` of each run ``k`` (e.g. IS on its own buffer),
        shape ``(n_runs,)``.
      j: the true return ``J(pi_k)`` of the same runs, shape ``(n_runs,)``.
      form: ``"ratio_of_means"`` or ``"mean_of_ratios"``.
      confidence: level of the bootstrap CI in (0, 1), or None for no CI (NaN bounds).
      n_resamples: bootstrap resamples.
      seed: seed of the bootstrap's generator.

    Returns:
      A ``BiasEstimate``: the relative reuse bias and its paired bootstrap CI.

    Raises:
      InputError: when the mean of ``j`` (or, for ``mean_of_ratios``, a run's ``j``) is 0.
    """
    j_hat, j = _runs(j_hat, j)
    if form == "ratio_of_means":
        if np.mean(j) == 0.0:
            raise InputError("relative reuse bias is undefined: the mean of j is 0")
        statistic = _ratio_of_means
    elif form == "mean_of_ratios":
        zero = np.flatnonzero(j == 0.0)
        if zero.size:
            raise InputError(
                f"relative reuse bias (mean_of_ratios) is undefined: j == 0 in run {zero[0]}"
            )
        statistic = _mean_of_ratios
    else:
        raise InputError(f"form must be one of {RELATIVE_FORMS}, got {form!r}")
    return _estimate(statistic, (j_hat, j), confidence, n_resamples, seed)
