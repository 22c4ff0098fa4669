"""Plain-text tables for the command line (Markdown pipe tables, readable as is)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Output:
    """A command's text with a non-zero exit status: what it printed is a result, but not
    the whole of what was asked (a training run that stopped on a NaN loss)."""

    text: str
    status: int


def format_value(v, digits: int = 4) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if v != 0 and (abs(v) < 10 ** (-digits) or abs(v) >= 10 ** (digits + 2)):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}f}"
    return str(v)


def format_mean_std(mean_std, n: int | None = None) -> str:
    """``(mean, std)`` as "mean ± std" with one decimal, as Table 2 prints returns; over
    ``n = 1`` seed the mean alone (a std of one value is no spread)."""
    if n == 1:
        return f"{mean_std[0]:.1f}"
    return f"{mean_std[0]:.1f} ± {mean_std[1]:.1f}"


def count(n, noun: str) -> str:
    """``n`` (an int, or a sequence of ints joined as "1/3") with the noun in the number
    it needs: "1 seed", "5 seeds", "1/3 seeds"."""
    ns = [n] if isinstance(n, int) else list(n)
    return f"{'/'.join(map(str, ns))} {noun if ns == [1] else noun + 's'}"


def markdown_table(rows: Sequence[dict], digits: int = 4) -> str:
    """Rows (dicts with the same keys) as a Markdown table with aligned columns."""
    if not rows:
        return "(no rows)"
    keys = list(rows[0])
    cells = [[format_value(r[k], digits) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    line = lambda items: "| " + " | ".join(s.ljust(w) for s, w in zip(items, widths)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(keys), sep, *(line(c) for c in cells)])
