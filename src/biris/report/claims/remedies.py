"""Claims of ours, not the paper's: C12-C14, judged on a remedies sweep's section.

The rules, stated before any result of the sweep was seen:

- **C12, C13** (BIRIS against PPO's clip, against a KL penalty). Each BIRIS point (alpha
  > 0, per task and estimator) is compared with the family's frontier at the point's
  true improvement by the paired bootstrap of ``biris.gridworld.tradeoff``
  (``matched_verdicts``, 95%). Of the comparable points (inside the family's range of
  true improvement), n are "BIRIS lower"; the verdict is ``count_verdict(n, comparable)``:
  reproduced when BIRIS is lower in every one, partly reproduced from 75% of them, else
  not reproduced; not testable with no comparable point.
- **C14** (sample splitting removes the reuse bias at a cost in improvement). Per task
  and estimator, the ``split`` recipe removes the bias when the 95% CI of its relative
  reuse bias holds 0, and costs improvement when the 95% paired CI of its true
  improvement less the base recipe's (plain PG on the whole buffer, same lr and steps)
  lies below 0. n pairs where both hold: ``count_verdict(n, pairs)``. Cross-fitting is
  given beside it, by the same two tests, in the details.
"""

from __future__ import annotations

from biris._format import count
from biris.report.claim import Claim, Verdict, register_claim
from biris.report.claims.minigrid import count_verdict
from biris.report.layouts.remedies import RemediesData

OURS = "(ours, not the paper's)"
"""How the claims table marks a claim of ours."""


def _budget(d: RemediesData) -> str:
    return (
        f"sweep {d.sweep.name}: {len(d.tasks)} tasks, m = {d.m}, "
        f"{count(d.seeds, 'seed')}, {d.steps} Adam steps"
    )


def _verdict(d: RemediesData, verdict: str, evidence: str, details: str | None = None):
    return Verdict(verdict, evidence, _budget(d), (d.seeds, len(d.tasks)), details=details)


def _against(family: str, label: str):
    """C12/C13's rule for one family (see the module's docstring)."""

    def judge(d: RemediesData, _sections) -> Verdict | None:
        c = d.count(family) if d.points else None
        if c is None:
            return None
        if c.comparable == 0:
            verdict = f"not testable at this budget (no BIRIS point inside {label}'s range)"
        else:
            verdict = count_verdict(c.wins, c.comparable)
        evidence = (
            f"of {c.comparable} BIRIS points inside {label}'s range of true improvement: "
            f"BIRIS lower in {c.wins}, {label} lower in {c.losses}, no clear difference in "
            f"{c.unclear} ({c.outside} outside; paired bootstrap, 95%)"
        )
        by_task = []
        for task in d.tasks:
            mine = [r["verdict"] for r in d.verdicts if r["task"] == task and r["family"] == family]
            by_task.append(
                f"{task} {mine.count('BIRIS lower')}/{mine.count('other lower')}/"
                f"{mine.count('no clear difference')}"
            )
        details = (
            f"Against {label}, per task (BIRIS lower / {label} lower / no clear difference): "
            + ", ".join(by_task)
        )
        return _verdict(d, verdict, evidence, details)

    return judge


def _split_tests(d: RemediesData, family: str) -> tuple[int, int, int, int, float, float]:
    """For one splitting family: its (task, estimator) pairs, those whose relative bias
    CI holds 0, those whose improvement less the base's has its CI below 0, those with
    both, and the mean improvements of the family and of the base."""
    mine = [r for r in d.points if r["family"] == family]
    base = [r for r in d.points if r["family"] == "base"]
    unbiased = [r["rel_bias_lo"] <= 0.0 <= r["rel_bias_hi"] for r in mine]
    costly = [r["vs_base_hi"] < 0.0 for r in mine]
    both = sum(u and c for u, c in zip(unbiased, costly))
    mean = lambda rows: sum(r["improvement"] for r in rows) / max(len(rows), 1)  # noqa: E731
    return len(mine), sum(unbiased), sum(costly), both, mean(mine), mean(base)


def _c14_split(d: RemediesData, _sections) -> Verdict | None:
    """C14: sample splitting's bias CI holds 0, and its improvement is below the base's."""
    if not d.points or not any(r["family"] == "split" for r in d.points):
        return None
    pairs, unbiased, costly, both, imp, base = _split_tests(d, "split")
    evidence = (
        f"bias CI holds 0 in {unbiased}/{pairs} (task, estimator) pairs, improvement below "
        f"the base's (paired 95% CI) in {costly}/{pairs}; mean improvement {imp:.4f} vs "
        f"{base:.4f}"
    )
    details = None
    if any(r["family"] == "cross-fit" for r in d.points):
        pairs, unbiased, costly, both_x, imp_x, _ = _split_tests(d, "cross-fit")
        details = (
            f"Cross-fitting by the same tests: bias CI holds 0 in {unbiased}/{pairs} pairs, "
            f"improvement below the base's in {costly}/{pairs}, both in {both_x}/{pairs}; "
            f"mean improvement {imp_x:.4f} (base {base:.4f})"
        )
    return _verdict(d, count_verdict(both, pairs), evidence, details)


for _claim in (
    Claim(
        "C12",
        f"{OURS} at matched true improvement, BIRIS has a smaller |reuse bias| than PPO's clip",
        RemediesData,
        _against("ppo-clip", "the PPO clip"),
    ),
    Claim(
        "C13",
        f"{OURS} at matched true improvement, BIRIS has a smaller |reuse bias| than a KL penalty",
        RemediesData,
        _against("kl", "the KL penalty"),
    ),
    Claim(
        "C14",
        f"{OURS} sample splitting removes the reuse bias (|bias| within its CI of 0) at a "
        "cost in improvement",
        RemediesData,
        _c14_split,
    ),
):
    register_claim(_claim)
