"""rliable's aggregates with stratified-bootstrap CIs: the probability of improvement and
the IQM, over (runs x tasks) score matrices."""

from __future__ import annotations

import numpy as np

from biris.errors import InputError


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks, ties counting one half: rliable's
    ``metrics.probability_of_improvement`` (the Mann-Whitney U over nx * ny per task),
    from the ranks of each task's pooled scores (ties get their average rank) instead of
    a scipy call per task, which makes its 2000-resample bootstrap over 18 cells of 200
    runs take seconds rather than minutes."""
    from scipy.stats import rankdata

    x, y = np.asarray(scores_x, np.float64), np.asarray(scores_y, np.float64)
    if np.isnan(x).any() or np.isnan(y).any():
        raise InputError("scores contain NaN: give every run a score (e.g. with finite())")
    nx, ny = len(x), len(y)
    ranks = rankdata(np.concatenate([x, y]), axis=0)[:nx]  # (nx, tasks)
    u = ranks.sum(axis=0) - nx * (nx + 1) / 2  # per task: #(x > y) + #(x == y) / 2
    return float((u / (nx * ny)).mean())


def interval_estimates(scores: dict, func, reps: int, seed: int):
    """rliable's stratified bootstrap (runs resampled within each task), 95% CIs."""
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


def rliable_pairs(pairs: dict[str, tuple[np.ndarray, np.ndarray]], reps: int, seed: int):
    """{label: (scores_x, scores_y)} -> [(label, P(X > Y), lo, hi)], runs x tasks each."""
    est, ci = interval_estimates(pairs, probability_of_improvement, reps, seed)
    return [(k, float(est[k]), *map(float, np.ravel(ci[k]))) for k in pairs]


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean over all runs and tasks: rliable's ``aggregate_iqm``
    (scipy's ``trim_mean`` of 25 % on the raveled scores) by the same partition and mean,
    without scipy's per-call wrapper, which took most of a 2000-resample bootstrap."""
    a = np.asarray(scores, np.float64).ravel()
    if a.size == 0 or np.isnan(a).any():
        return np.nan
    low = int(0.25 * a.size)
    return np.mean(np.partition(a, (low, a.size - low - 1))[low : a.size - low])


def rliable_iqm(scores: dict[str, np.ndarray], reps: int, seed: int):
    from rliable import metrics

    def agg(x):
        return np.array([iqm(x), metrics.aggregate_mean(x)])

    est, ci = interval_estimates(scores, agg, reps, seed)
    return {k: (est[k], ci[k]) for k in scores}


def stack_runs(columns: list[np.ndarray]) -> np.ndarray:
    """Tasks' run vectors as a (runs, tasks) matrix, cut to the fewest runs of a task."""
    n = min(len(c) for c in columns)
    return np.stack([np.asarray(c[:n], np.float64) for c in columns], axis=1)


def finite(x: np.ndarray, fill: float) -> np.ndarray:
    return np.nan_to_num(np.asarray(x, np.float64), nan=fill, posinf=-fill, neginf=fill)
