"""Plain-text formatting helpers."""

from biris._format import count


def test_count_agrees_in_number():
    assert count(1, "seed") == "1 seed"
    assert count(5, "seed") == "5 seeds"
    assert count([1], "seed") == "1 seed"
    assert count([1, 3], "seed") == "1/3 seeds"
