"""rliable's aggregates with stratified-bootstrap CIs: the probability of improvement and
the IQM, over (runs x tasks) score matrices."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from biris.errors import InputError


class Interval(NamedTuple):
    """An estimate with its 95% CI.

    Attributes:
      value: the point estimate.
      low: the CI's lower end.
      high: the CI's upper end.
    """

    value: float
    low: float
    high: float


class Improvement(NamedTuple):
    """rliable's probability of improvement of one pair, P(X > Y), with its 95% CI.

    Attributes:
      label: the pair, "X vs Y".
      p: P(X > Y) averaged over tasks (0.5: no difference).
      low: the CI's lower end.
      high: the CI's upper end.
    """

    label: str
    p: float
    low: float
    high: float


class IqmEstimate(NamedTuple):
    """rliable's IQM and mean of one method's scores, each with its 95% CI.

    Attributes:
      iqm: the interquartile mean over all runs and tasks.
      mean: the mean over all runs and tasks.
    """

    iqm: Interval
    mean: Interval


_PAIRWISE_MAX = 1024
"""Up to this many (x, y) pairs per task the U statistic is counted pair by pair, faster
than sorting for a handful of seeds; both give the same exact halves."""


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks, ties counting one half: rliable's
    ``metrics.probability_of_improvement`` (the Mann-Whitney U over nx * ny per task).

    Per task, U counts each x's y below it and half its ties, read from Y's sorted scores
    (two binary searches per x) instead of a scipy call per task, which makes a
    2000-resample bootstrap over 18 cells of 200 runs take seconds rather than minutes.
    The counts are the exact integers and halves of the ranks' U.

    Args:
      scores_x: X's scores, (runs, tasks).
      scores_y: Y's scores, (runs, tasks); the run counts may differ from X's.

    Returns:
      P(X > Y), in [0, 1].
    """
    x, y = np.asarray(scores_x, np.float64), np.asarray(scores_y, np.float64)
    if np.isnan(x).any() or np.isnan(y).any():
        raise InputError("scores contain NaN: give every run a score (e.g. with finite())")
    nx, ny = len(x), len(y)
    if nx * ny <= _PAIRWISE_MAX:  # few runs (Table 2's seeds): count the pairs directly
        gt = (x[:, None] > y[None, :]).sum(axis=(0, 1))
        eq = (x[:, None] == y[None, :]).sum(axis=(0, 1))
        u = gt + 0.5 * eq
    else:
        y_sorted = np.sort(y, axis=0)
        u = np.array(
            [
                (np.searchsorted(ys, xs, "left").sum() + np.searchsorted(ys, xs, "right").sum()) / 2
                for xs, ys in zip(x.T, y_sorted.T)
            ]
        )  # per task: #(y < x) + #(y == x) / 2, summed over x
    return float((u / (nx * ny)).mean())


def interval_estimates(scores: dict, func, reps: int, seed: int):
    """rliable's stratified bootstrap (runs resampled within each task), 95% CIs.

    Args:
      scores: {name: score matrix} (or {name: (X's, Y's)} for a two-sample ``func``).
      func: the aggregate, a function of one entry's scores.
      reps: bootstrap resamples.
      seed: the bootstrap's seed (NumPy's global state is left as it was).

    Returns:
      rliable's (estimates, CIs): {name: func's value}, {name: (lows, highs)}.
    """
    import warnings

    from rliable import library as rly

    # rliable's StratifiedIndependentBootstrap (the two-sample one, used for the
    # probability of improvement) draws with np.random.choice, ignoring random_state:
    # seed NumPy's global generator for the call, and give the caller's state back.
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():  # arch's notice about RandomState, not ours to fix
            warnings.simplefilter("ignore", FutureWarning)
            return rly.get_interval_estimates(
                scores, func, reps=reps, random_state=np.random.RandomState(seed)
            )
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def rliable_pairs(
    pairs: dict[str, tuple[np.ndarray, np.ndarray]], reps: int, seed: int
) -> list[Improvement]:
    """rliable's probability of improvement of each pair, with stratified-bootstrap CIs.

    Args:
      pairs: {label: (scores_x, scores_y)}, each (runs, tasks).
      reps: bootstrap resamples.
      seed: the bootstrap's seed.

    Returns:
      One ``Improvement`` per pair, in the order of ``pairs``.
    """
    est, ci = interval_estimates(pairs, probability_of_improvement, reps, seed)
    return [Improvement(k, float(est[k]), *map(float, np.ravel(ci[k]))) for k in pairs]


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean over all runs and tasks: rliable's ``aggregate_iqm``
    (scipy's ``trim_mean`` of 25 % on the raveled scores) by the same partition and mean,
    without scipy's per-call wrapper, which took most of a 2000-resample bootstrap.

    Args:
      scores: any shape; every entry counts as one run of one task.

    Returns:
      The IQM, NaN for no scores or any NaN among them.
    """
    a = np.asarray(scores, np.float64).ravel()
    if a.size == 0 or np.isnan(a).any():
        return np.nan
    low = int(0.25 * a.size)
    return np.mean(np.partition(a, (low, a.size - low - 1))[low : a.size - low])


def rliable_iqm(scores: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, IqmEstimate]:
    """rliable's IQM and mean of each method's scores, with stratified-bootstrap CIs.

    Args:
      scores: {method: scores}, each (runs, tasks).
      reps: bootstrap resamples.
      seed: the bootstrap's seed.

    Returns:
      {method: its ``IqmEstimate``}, in the order of ``scores``.
    """
    from rliable import metrics

    def agg(x):
        return np.array([iqm(x), metrics.aggregate_mean(x)])

    est, ci = interval_estimates(scores, agg, reps, seed)
    return {
        k: IqmEstimate(*(Interval(est[k][i], ci[k][0][i], ci[k][1][i]) for i in range(2)))
        for k in scores
    }


def stack_runs(columns: list[np.ndarray]) -> np.ndarray:
    """Tasks' run vectors as a (runs, tasks) matrix, cut to the fewest runs of a task.

    Args:
      columns: one vector of run scores per task.

    Returns:
      The (runs, tasks) float64 matrix.
    """
    n = min(len(c) for c in columns)
    return np.stack([np.asarray(c[:n], np.float64) for c in columns], axis=1)


def finite(x: np.ndarray, fill: float) -> np.ndarray:
    """Scores made finite for rliable: NaN and -inf to ``fill``, +inf to ``-fill``.

    Args:
      x: scores.
      fill: the value for a NaN (a very low score, for a score higher = better).

    Returns:
      ``x`` as float64 with no NaN or infinity.
    """
    return np.nan_to_num(np.asarray(x, np.float64), nan=fill, posinf=-fill, neginf=fill)
