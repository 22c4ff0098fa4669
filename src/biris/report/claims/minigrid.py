"""The MiniGrid claims C1-C6, judged on each Table 1 sweep's cells."""

from __future__ import annotations

import math

from biris._format import count
from biris.report.claim import Claim, Verdict, register_claim
from biris.report.layouts.alpha_fit import AlphaFitData
from biris.report.layouts.table1 import Table1Data
from biris.report.layouts.tradeoff import TradeoffData

SIZE_ORDER = (("5x5", "6x6", "8x8", "16x16"), ("5x5-random", "6x6-random"))
"""The grid sizes along which C2 expects the bias to grow."""
_BASES = ("PG+IS", "PG+WIS")
_C5_SIZE_NOT_REPRODUCED = (
    "partly reproduced: the direction, not the size (the paper's BIRIS figure lies inside "
    "our CI in few cells)"
)


def count_verdict(n: int, total: int, partly_at: float = 0.75) -> str:
    """The verdict of a claim that should hold in every one of ``total`` cases.

    Args:
      n: the cases where it holds.
      total: the cases judged.
      partly_at: the share from which it is "partly reproduced".

    Returns:
      "reproduced" (all), "partly reproduced", "not reproduced", or not testable (none).
    """
    if total == 0:
        return "not testable at this budget (no cells)"
    if n == total:
        return "reproduced"
    return "partly reproduced" if n >= partly_at * total else "not reproduced"


def _budget(t1: Table1Data) -> str:
    tasks, sizes, seeds = _grid(t1)
    return f"{len(tasks)} tasks x m in {sizes}, {count(seeds, 'seed')} per cell, 20 Adam steps"


def _grid(t1: Table1Data) -> tuple[list[str], list[int], list[int]]:
    """The tasks (in order), buffer sizes and seed counts of a Table 1 sweep."""
    tasks = list(dict.fromkeys(r.task for r in t1.results))
    return tasks, sorted({r.m for r in t1.results}), sorted({r.seeds for r in t1.results})


def _verdict(
    t1: Table1Data, evidence: str, verdict: str, text: str | None = None, details: str | None = None
) -> Verdict:
    tasks, sizes, seeds = _grid(t1)
    size = (min(seeds), len(tasks), len(sizes))  # more seeds judge first
    return Verdict(verdict, evidence, _budget(t1), size, text, details)


def _rel(t1: Table1Data, task: str, m: int, method: str) -> float | None:
    r = t1.result(task, m, method)
    return None if r is None else r.rel_bias


def _cells(t1: Table1Data, method: str = "PG+IS") -> list[tuple[str, int]]:
    """The (task, m) cells where ``method`` ran."""
    tasks, sizes, _ = _grid(t1)
    return [(t, m) for t in tasks for m in sizes if t1.result(t, m, method) is not None]


def _c1_overestimates(t1: Table1Data, _sections) -> Verdict | None:
    """C1: PG+IS's estimate exceeds the true return in every cell."""
    if not t1.results:
        return None
    cells = [t1.result(t, m, "PG+IS") for t, m in _cells(t1)]
    n = sum(r.mean_j_hat > r.mean_j for r in cells)
    return _verdict(t1, f"{n}/{len(cells)} cells", count_verdict(n, len(cells)))


def _c2_grows_with_size(t1: Table1Data, _sections) -> Verdict | None:
    """C2: along each order of grid sizes, the relative bias grows."""
    if not t1.results:
        return None
    _, sizes, _ = _grid(t1)
    seqs = ok = 0
    for me in _BASES:
        for m in sizes:
            for order in SIZE_ORDER:
                vals = [v for t in order if (v := _rel(t1, t, m, me)) is not None]
                if len(vals) >= 2:
                    seqs += 1
                    ok += all(a < b for a, b in zip(vals, vals[1:]))
    evidence = (
        "increasing along 5x5 < 6x6 < 8x8 < 16x16 (and 5x5-random < 6x6-random) "
        f"in {ok}/{seqs} (estimator, m) sequences"
    )
    return _verdict(t1, evidence, count_verdict(ok, seqs))


def _c3_shrinks_with_buffer(t1: Table1Data, _sections) -> Verdict | None:
    """C3: from the smallest buffer to the largest, the relative bias shrinks."""
    tasks, sizes, _ = _grid(t1)
    if len(sizes) < 2:
        return None
    lo, hi = sizes[0], sizes[-1]
    pairs = [
        (t, me)
        for t in tasks
        for me in _BASES
        if _rel(t1, t, lo, me) is not None and _rel(t1, t, hi, me) is not None
    ]
    n = sum(_rel(t1, t, hi, me) < _rel(t1, t, lo, me) for t, me in pairs)
    evidence = f"smaller at m={hi} in {n}/{len(pairs)} (task, estimator) pairs"
    text = f"it shrinks as the buffer grows from {lo} to {hi}"
    return _verdict(t1, evidence, count_verdict(n, len(pairs)), text)


def _c4_wis_smaller(t1: Table1Data, _sections) -> Verdict | None:
    """C4: WIS's |relative bias| is below IS's in every cell."""
    if not t1.results:
        return None
    pairs = [(t, m) for t, m in _cells(t1) if t1.result(t, m, "PG+WIS") is not None]
    n = sum(abs(_rel(t1, t, m, "PG+WIS")) < abs(_rel(t1, t, m, "PG+IS")) for t, m in pairs)
    return _verdict(t1, f"{n}/{len(pairs)} cells", count_verdict(n, len(pairs)))


def _c5_costs(t1: Table1Data, sections) -> tuple[str, str]:
    """C5's evidence on the cost: the mean true improvements, then (the details) rliable's
    odds, the trade-off and, where the store holds an alpha-fit sweep, what one alpha
    fitted to the paper's BIRIS figures gives."""
    cells = _cells(t1)
    mean = {}
    for me in (*_BASES, "PG+IS+BIRIS", "PG+WIS+BIRIS"):
        imp = [r.improvement for t, m in cells if (r := t1.result(t, m, me)) is not None]
        mean[me] = sum(imp) / len(imp) if imp else math.nan
    odds = "; ".join(
        f"{o.label}: P(smaller |error|) {o.smaller_error.p:.2f} "
        f"[{o.smaller_error.low:.2f}, {o.smaller_error.high:.2f}], "
        f"P(larger improvement) {o.larger_improvement.p:.2f} "
        f"[{o.larger_improvement.low:.2f}, {o.larger_improvement.high:.2f}]"
        for o in t1.odds
    )
    tr = next((d for d in sections.of(TradeoffData) if d.points), None)
    trade = (
        "Against fewer or smaller steps at equal true improvement (paired bootstrap, "
        f"95%), of {tr.comparable} points: BIRIS lower in {tr.wins}, the remedies lower in "
        f"{tr.losses}, no clear difference in {tr.unclear}"
        if tr
        else "No tradeoff sweep in the store (fewer or smaller steps)"
    )
    fit = next((d for d in sections.of(AlphaFitData) if d.fits), None)
    if fit:  # the alpha fitted to the paper's BIRIS figures, after seeing the results
        trade += ". " + fit.c5_sentence()
    return (
        f"mean true improvement PG+IS {mean['PG+IS']:.4f} -> +BIRIS {mean['PG+IS+BIRIS']:.4f}, "
        f"PG+WIS {mean['PG+WIS']:.4f} -> +BIRIS {mean['PG+WIS+BIRIS']:.4f}",
        f"{odds}. {trade}" if odds else trade,
    )


def _c5_biris_reduces(t1: Table1Data, sections) -> Verdict | None:
    """C5: BIRIS lowers |bias| in almost every cell, by about the paper's figure."""
    if not t1.results:
        return None
    pairs = [
        (r, t1.result(t, m, me))
        for t, m in _cells(t1)
        for me in _BASES
        if (r := t1.result(t, m, me + "+BIRIS")) is not None
    ]
    n = sum(abs(b.rel_bias) < abs(x.rel_bias) for b, x in pairs)
    inside = sum(b.rel_bias_lo <= b.paper_rel_bias <= b.rel_bias_hi for b, _ in pairs)
    verdict = count_verdict(n, len(pairs))
    if pairs and n >= 0.9 * len(pairs):
        verdict = "reproduced" if inside >= len(pairs) / 2 else _C5_SIZE_NOT_REPRODUCED
    costs, details = _c5_costs(t1, sections)
    evidence = (
        f"|bias| lower in {n}/{len(pairs)} (cell, estimator) pairs; the paper's BIRIS figure "
        f"inside our 95% CI in {inside}/{len(pairs)}; {costs}"
    )
    return _verdict(t1, evidence, verdict, details=details)


def _c6_bound_holds(t1: Table1Data, _sections) -> Verdict | None:
    """C6: Theorem 4's bound covers at least 1 - delta of the runs in every cell."""
    if not t1.results:
        return None
    delta = max(r.delta for r in t1.results)
    cov = min(r.bound_coverage for r in t1.results)
    evidence = f"lowest coverage over {len(t1.results)} (cell, method) pairs: {cov:.3f}"
    verdict = "reproduced" if cov >= 1 - delta else "not reproduced"
    text = f"Theorem 4's bound holds with frequency >= 1 - delta ({1 - delta:g})"
    return _verdict(t1, evidence, verdict, text)


for _claim in (
    Claim(
        "C1",
        "PG+IS overestimates (mean J_hat > mean J) in every cell",
        Table1Data,
        _c1_overestimates,
    ),
    Claim("C2", "the relative reuse bias grows with grid size", Table1Data, _c2_grows_with_size),
    Claim("C3", "it shrinks as the buffer grows", Table1Data, _c3_shrinks_with_buffer),
    Claim("C4", "WIS has a smaller reuse bias than IS", Table1Data, _c4_wis_smaller),
    Claim(
        "C5",
        "BIRIS reduces the reuse bias of IS and WIS in almost every cell; its cost",
        Table1Data,
        _c5_biris_reduces,
    ),
    Claim("C6", "Theorem 4's bound holds with frequency >= 1 - delta", Table1Data, _c6_bound_holds),
):
    register_claim(_claim)
