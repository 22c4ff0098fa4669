"""The MuJoCo claims C7-C11, judged on the Table 2 and ablation sweeps on the paper's
tasks (a sweep on a task of one's own has its own section, and no verdict here)."""

from __future__ import annotations

import numpy as np

from biris._format import count, format_mean_std
from biris.report.aggregates import Improvement
from biris.report.claim import EVIDENCE_WORDS, Claim, Sections, Verdict, register_claim
from biris.report.claims.minigrid import count_verdict
from biris.report.layouts.ablation import AblationData
from biris.report.layouts.table2 import Table2Cell, Table2Data

FULL_STEPS = 1_000_000
"""The paper's budget: a verdict at fewer steps is one of its own budget."""
MIN_SEEDS = 5
"""Fewer seeds per method than this give no usable bootstrap CI: such claims are reported
with the direction the data points but judged not testable."""
_NO_TABLE2 = "no Table 2 sweep in the store"
_NO_ABLATION = "no such ablation sweep in the store"


def p_verdict(
    p: Improvement | None, side: str, saturated: bool, seeds: int = MIN_SEEDS, tied: bool = False
) -> str:
    """The verdict of a claim that X beats Y (``side`` ">") or does not ("not >").

    Args:
      p: rliable's P(X > Y) with its CI, None where rliable had no scores.
      side: the claimed side.
      saturated: every method of the sweep reaches the same score.
      seeds: the fewest seeds of X and Y.
      tied: X and Y score the same in every seed of every task.

    Returns:
      The verdict.
    """
    if saturated:
        return "not testable at this budget: every method reaches the same score (saturated)"
    if tied:
        return "not testable at this budget: both score the same in every seed (saturated)"
    if p is None:  # the pair ran, but rliable had no scores: a task without the paper's figure
        return (
            "not testable at this budget: no CI (rliable scores need every variant of the "
            "sweep on a task of Table 2)"
        )
    if seeds < MIN_SEEDS:
        way = "neither way" if p.p == 0.5 else "against it"
        if p.p != 0.5 and (p.p > 0.5) == (side == ">"):
            way = "the claimed way"
        return (
            f"not testable at this budget: too few seeds for a CI ({seeds}, at least "
            f"{MIN_SEEDS}; P = {p.p:.2f} points {way})"
        )
    if p.low > 0.5 or p.high < 0.5:  # X better than Y, or worse
        return "reproduced" if (p.low > 0.5) == (side == ">") else "not reproduced"
    return f"not testable at this budget: the CI [{p.low:.2f}, {p.high:.2f}] spans 0.5"


def _paper_table2(sections: Sections) -> list[Table2Data]:
    """The Table 2 sweeps cut to the paper's tasks, those with a cell there."""
    return [d for t2 in sections.of(Table2Data) if (d := t2.on_paper_tasks()).cells]


def _budget(t2: Table2Data) -> str:
    envs, steps = sorted({c.env for c in t2.cells}), sorted({c.steps for c in t2.cells})
    seeds = sorted({c.seeds for c in t2.cells})
    return (
        f"sweep {t2.sweep.name}: {', '.join(envs)}; {'/'.join(map(str, steps))} steps, "
        f"{count(seeds, 'seed')} (the paper: 1M, 10)"
    )


def _stops(t2: Table2Data) -> tuple[int, int, int]:
    """The jobs of the sweep that failed, the runs that diverged after an evaluation, and
    those that diverged before their first."""
    return (
        t2.sweep.counts.get("failed", 0),
        sum(c.diverged for c in t2.cells),
        sum(c.diverged_early for c in t2.cells),
    )


def _left_out(t2: Table2Data) -> str:
    """The evidence's note on the jobs that failed and the runs that diverged."""
    n_failed, n_div, n_early = _stops(t2)
    out = ""
    if n_failed:
        verb = "is" if n_failed == 1 else "are"
        out += (
            f"; {count(n_failed, 'job')} of the sweep failed and {verb} not counted "
            "(the sweep's section gives the error)"
        )
    if n_div:
        out += f"; {count(n_div, 'run')} diverged (a NaN loss), counted up to then"
    if n_early:
        its, verb = ("its", "is") if n_early == 1 else ("their", "are")
        out += (
            f"; {count(n_early, 'run')} diverged before {its} first evaluation "
            f"and {verb} not counted"
        )
    return out


def _saturated(t2: Table2Data) -> bool:
    """Every method of the sweep reaches the same score, with no spread."""
    figs = [c.figure for c in t2.cells]
    return (
        len(figs) >= 2 and len({round(f[0], 6) for f in figs}) == 1 and all(f[1] == 0 for f in figs)
    )


def _pair(t2: Table2Data, x: str, y: str, side: str) -> tuple[tuple[str, str], str] | None:
    """One pair's evidence and verdict, None where the pair did not run."""
    envs = sorted({c.env for c in t2.cells})
    both = [(a, b) for e in envs if (a := t2.cell(x.lower(), e)) and (b := t2.cell(y.lower(), e))]
    if not both:
        return None
    ran = [c for n in (x.lower(), y.lower()) for e in envs if (c := t2.cell(n, e))]
    seeds = min(c.seeds for c in ran)
    tied = all(
        a.best_per_seed[0] == b.best_per_seed[0] and a.best_per_seed[1] == b.best_per_seed[1] == 0
        for a, b in both
    )
    p = t2.pair(f"{x} vs {y}")
    per_env = ", ".join(f"{a.env} {a.figure[0]:.1f} vs {b.figure[0]:.1f}" for a, b in both)
    ptxt = "" if p is None else f"P({x} > {y}) {p.p:.2f} [{p.low:.2f}, {p.high:.2f}]"
    v = p_verdict(p, side, _saturated(t2), seeds, tied)
    if v in ("reproduced", "not reproduced") and max(c.steps for c in t2.cells) < FULL_STEPS:
        v += f" at this budget ({count(seeds, 'seed')})"  # not the 1M claim
    full = f"{ptxt}: {per_env}" if ptxt else f"{x} vs {y}: {per_env}"
    return (full, ptxt or full), f"{x}: {v}"


def _pairs_verdict(t2: Table2Data, pairs, side: str) -> Verdict | None:
    judged = [j for x, y in pairs if (j := _pair(t2, x, y, side))]
    if not judged:
        return None
    evidence = "; ".join(full for (full, _), _ in judged) + _left_out(t2)
    if len(evidence.split()) > EVIDENCE_WORDS:
        short = "; ".join(brief for (_, brief), _ in judged)
        n_failed, n_div, n_early = _stops(t2)
        items = ["each task's means"]
        items += [count(n_failed, "failed job")] if n_failed else []
        items += [count(n_div + n_early, "diverged run")] if n_div + n_early else []
        listed = " and ".join([", ".join(items[:-1]), items[-1]]) if len(items) > 1 else items[0]
        evidence = f"{short} ({listed} in the Table 2 section)"
    verdict = "; ".join(v for _, v in judged)
    return Verdict(verdict, evidence, _budget(t2), t2.size() + (len(judged),))


def _c7_biris_not_worse(t2: Table2Data, _sections) -> Verdict | None:
    """C7: X+BIRIS beats X in best return (rliable's P(X > Y) above 0.5)."""
    return _pairs_verdict(t2, (("SAC+BIRIS", "SAC"), ("TD3+BIRIS", "TD3")), ">")


def _c8_per_not_better(t2: Table2Data, _sections) -> Verdict | None:
    """C8: X+PER does not beat X (rliable's P(X > Y) not above 0.5)."""
    return _pairs_verdict(t2, (("SAC+PER", "SAC"), ("TD3+PER", "TD3")), "not >")


def _largest_ablation(key: str):
    """A ``select``: of the paper's ablations that vary ``key`` alone, the largest budget
    (most steps, then most seeds; the first of equals)."""

    def select(sections: Sections) -> list[AblationData]:
        found = None
        for a in sections.of(AblationData):
            if a.on_paper_tasks() and set(a.varied) == {key}:
                if found is None or a.size() > found.size():
                    found = a
        return [] if found is None else [found]

    return select


def _ablation_verdict(a: AblationData, ok: bool, verdict: str) -> str:
    """An ablation's verdict ("alike" or not, ``ok``) as its budget allows."""
    steps, seeds = max(r.steps for r in a.rows), min(r.seeds for r in a.rows)
    if seeds < 2:
        return (
            f"not testable at this budget ({verdict} by the rule, but one seed gives "
            "no spread to judge 'alike' against)"
        )
    if seeds < MIN_SEEDS:
        return (
            f"not testable at this budget ({verdict} at {steps} steps, but "
            f"{seeds} seeds, at least {MIN_SEEDS})"
        )
    if steps < FULL_STEPS:  # as C7's: a verdict of its budget, not the 1M claim
        if ok:
            return f"reproduced at this budget ({count(seeds, 'seed')})"
        return f"not reproduced at this budget ({verdict}, {count(seeds, 'seed')})"
    return "reproduced" if ok else f"not reproduced ({verdict})"


def _values(a: AblationData, key: str) -> dict:
    """{value of ``key``: its row} (of rows with equal values, the last)."""
    return {r.key[key]: r for r in a.rows}


def _alike(a: AblationData, key: str, alike) -> tuple[Verdict, bool, float]:
    """Whether the best returns of the values of ``key`` that ``alike`` keeps lie within
    twice the largest std of each other: the verdict ("alike" or not) with its evidence,
    whether they do, and the lowest of them."""
    vals = _values(a, key)
    steps, seeds = sorted({r.steps for r in a.rows}), sorted({r.seeds for r in a.rows})
    same = [r.figure for k, r in vals.items() if alike(k)]
    spread = max(f[0] for f in same) - min(f[0] for f in same)
    noise = max(f[1] for f in same)
    ok = spread <= 2 * noise if noise > 0 else spread == 0
    evidence = ", ".join(
        f"{key} {k:g}: {format_mean_std(r.figure, r.seeds)}" for k, r in sorted(vals.items())
    )
    evidence += f"; spread {spread:.1f} against a largest std of {noise:.1f}"
    budget = f"sweep {a.sweep.name}: {'/'.join(map(str, steps))} steps, {count(seeds, 'seed')}"
    verdict = Verdict("alike" if ok else "not alike", evidence, budget, a.size())
    return verdict, ok, min(f[0] for f in same)


def _c9_clip_alike(a: AblationData, _sections) -> Verdict:
    """C9: beta in {-0.5, -1, -2} alike, and beta = -10 below half their lowest."""
    v, ok, lowest = _alike(a, "biris_beta", lambda k: k > -5)
    verdict = v.verdict
    low = [r for k, r in _values(a, "biris_beta").items() if k <= -5]
    if low:
        collapsed = low[0].figure[0] < 0.5 * lowest
        verdict += f"; beta = -10 {'collapses' if collapsed else 'does not collapse'}"
        ok = ok and collapsed
    return Verdict(_ablation_verdict(a, ok, verdict), v.evidence, v.budget, v.size)


def _c10_alpha_alike(a: AblationData, _sections) -> Verdict:
    """C10: every alpha alike."""
    v, ok, _ = _alike(a, "biris_alpha", lambda k: True)
    return Verdict(_ablation_verdict(a, ok, v.verdict), v.evidence, v.budget, v.size)


def _spread_pairs(t2: Table2Data) -> list[tuple[str, Table2Cell, Table2Cell]]:
    """(algorithm, X+BIRIS's cell, X's cell) for each task where both ran."""
    envs = sorted({c.env for c in t2.cells})
    return [
        (algo, a, b)
        for algo in ("sac", "td3")
        for e in envs
        if (a := t2.cell(f"{algo}+biris", e)) and (b := t2.cell(algo, e))
    ]


def _c11_smoother(t2: Table2Data, _sections) -> Verdict | None:
    """C11: X+BIRIS's whole curve (measurable on a saturated task) spreads less."""
    pairs = _spread_pairs(t2)
    if not pairs:
        return None
    n, total = sum(a.smoothness < b.smoothness for _, a, b in pairs), len(pairs)
    seeds = min(min(a.seeds, b.seeds) for _, a, b in pairs)
    # a curve that stays low spreads less: say where smoother is also worse
    low = sum(a.smoothness < b.smoothness and a.figure[0] < b.figure[0] for _, a, b in pairs)
    verdict = count_verdict(n, total, 1.0)
    if seeds < MIN_SEEDS:
        verdict = (
            f"not testable at this budget: too few seeds to measure a spread "
            f"({seeds}, at least {MIN_SEEDS}; lower in {n}/{total} pairs)"
        )
    elif max(c.steps for c in t2.cells) < FULL_STEPS:
        verdict += f" at this budget ({n}/{total} pairs, {count(seeds, 'seed')})"
    if low:
        verdict += (
            f"; in {low} of the {n} lower-spread pairs the +BIRIS best return is "
            "lower too (a curve that stays low spreads less)"
        )
    parts = [f"{x.upper()} {a.env}: {a.smoothness:.1f} vs {b.smoothness:.1f}" for x, a, b in pairs]
    evidence = "mean across-seed std over the curve, +BIRIS vs base: " + "; ".join(parts)
    if len(evidence.split()) > EVIDENCE_WORDS:  # many tasks: the figures, not the pairs
        ratios = [a.smoothness / b.smoothness for _, a, b in pairs if b.smoothness > 0]
        evidence = (
            f"mean across-seed std over the curve lower with +BIRIS in {n}/{total} (task, "
            f"algorithm) pairs; +BIRIS over base, median {np.median(ratios):.2f}, range "
            f"{min(ratios):.2f}-{max(ratios):.2f}"
            if ratios
            else f"mean across-seed std over the curve lower with +BIRIS in {n}/{total} pairs"
        )
    return Verdict(verdict, evidence, _budget(t2), t2.size() + (total,))


for _claim in (
    Claim(
        "C7",
        "SAC+BIRIS >= SAC and TD3+BIRIS >= TD3 in best return",
        Table2Data,
        _c7_biris_not_worse,
        _paper_table2,
        _NO_TABLE2,
    ),
    Claim(
        "C8",
        "PER does not beat uniform replay",
        Table2Data,
        _c8_per_not_better,
        _paper_table2,
        _NO_TABLE2,
    ),
    Claim(
        "C9",
        "beta in {-0.5, -1, -2} alike, beta = -10 collapses (SAC, Ant)",
        AblationData,
        _c9_clip_alike,
        _largest_ablation("biris_beta"),
        _NO_ABLATION,
    ),
    Claim(
        "C10",
        "alpha in {0.01, 0.05, 0.1} performs alike (TD3, HalfCheetah)",
        AblationData,
        _c10_alpha_alike,
        _largest_ablation("biris_alpha"),
        _NO_ABLATION,
    ),
    Claim(
        "C11",
        "BIRIS curves are smoother (lower std across seeds)",
        Table2Data,
        _c11_smoother,
        _paper_table2,
        _NO_TABLE2,
    ),
):
    register_claim(_claim)
