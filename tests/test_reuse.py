"""Reuse error, reuse bias and the two relative forms (Definition 1)."""

import numpy as np
import pytest

from biris.ope import bootstrap_ci, relative_reuse_bias, reuse_bias, reuse_error

J_HAT = np.array([1.0, 3.0, 2.0, 6.0])
J = np.array([1.0, 1.0, 2.0, 2.0])


def test_hand_computed():
    np.testing.assert_allclose(reuse_error(J_HAT, J), [0.0, 2.0, 0.0, 4.0])
    assert reuse_bias(J_HAT, J, confidence=None).value == pytest.approx(1.5)
    # ratio of means: (3 - 1.5) / 1.5 = 1.0; with another J the two forms differ:
    assert relative_reuse_bias(J_HAT, J, confidence=None).value == pytest.approx(1.0)
    j2 = np.array([1.0, 1.0, 2.0, 4.0])
    assert relative_reuse_bias(J_HAT, j2, confidence=None).value == pytest.approx((3 - 2) / 2)
    mor = relative_reuse_bias(J_HAT, j2, form="mean_of_ratios", confidence=None).value
    assert mor == pytest.approx((0 + 2 + 0 + 0.5) / 4)


def test_bootstrap_ci_brackets_estimate_and_is_reproducible():
    rng = np.random.default_rng(0)
    j = rng.uniform(0.5, 1.0, 50)
    j_hat = j + rng.normal(0.2, 0.1, 50)
    est = reuse_bias(j_hat, j, seed=3)
    assert est.ci_low < est.value < est.ci_high
    assert est.ci_low < 0.2 < est.ci_high  # the true bias of this synthetic data
    assert reuse_bias(j_hat, j, seed=3) == est
    rel = relative_reuse_bias(j_hat, j)
    assert rel.ci_low < rel.value < rel.ci_high and rel.n_runs == 50
    lo, hi = bootstrap_ci(lambda x, axis=-1: np.mean(x, axis=axis), j, confidence=0.9)
    assert lo < j.mean() < hi


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: reuse_error([1.0, 2.0], [1.0]), "j must have the shape"),
        (lambda: reuse_error([], []), "empty batch"),
        (lambda: reuse_error([np.nan], [1.0]), "j_hat contains NaN"),
        (lambda: reuse_error([[1.0]], [[1.0]]), "1-D array"),
        (lambda: relative_reuse_bias([1.0, 2.0], [0.0, 0.0]), "mean of j is 0"),
        (lambda: relative_reuse_bias([1.0, 2.0], [0.0, 1.0], form="mean_of_ratios"), "run 0"),
        (lambda: relative_reuse_bias([1.0, 2.0], [1.0, 1.0], form="median"), "form must be one"),
        (lambda: reuse_bias([1.0], [0.5]), "at least 2 runs"),
        (lambda: reuse_bias([1.0, 2.0], [0.5, 1.0], confidence=1.5), "confidence must be in"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
