"""Plain-text formatting helpers."""

from biris._format import count, format_mean_std


def test_count_agrees_in_number():
    assert count(1, "seed") == "1 seed"
    assert count(5, "seed") == "5 seeds"
    assert count([1], "seed") == "1 seed"
    assert count([1, 3], "seed") == "1/3 seeds"


def test_mean_std_over_one_seed_is_the_mean_alone():
    assert format_mean_std((12.34, 5.0)) == "12.3 ± 5.0"
    assert format_mean_std((12.34, 0.0), 1) == "12.3"
    assert format_mean_std((12.34, 5.0), 3) == "12.3 ± 5.0"
