"""A claim of the paper as a small rule: ``Claim(id, text, reads, judge)``, registered.

A claim judges the sections (``SectionData``) of one type, each on its own: ``judge``
returns a ``Verdict`` (the verdict, its evidence and budget) or None where the section
holds nothing it can judge. The report lists every registered claim once, judged at its
largest budget (``claims_table``), then the smaller budgets (``claims_by_budget``). The
built-in claims C1-C11 live in ``biris.report.claims``; a user's own registers with
``register_claim``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

from biris.errors import InputError
from biris.report.layout import SectionData

NOT_RUN = "not testable: not run"
"""The verdict of a claim whose sections the report does not hold."""

_T = TypeVar("_T", bound=SectionData)


class Sections(tuple):
    """Every section of a report, in the store's order: what the claims read."""

    def of(self, kind: type[_T]) -> list[_T]:
        """The sections of one type.

        Args:
          kind: a ``SectionData`` subclass.

        Returns:
          Its sections, in the store's order.
        """
        return [d for d in self if isinstance(d, kind)]

    def first(self, kind: type[_T]) -> _T | None:
        """The first section of one type.

        Args:
          kind: a ``SectionData`` subclass.

        Returns:
          The section, or None where the report has none.
        """
        return next(iter(self.of(kind)), None)


EVIDENCE_WORDS = 40
"""The most words of a claim's evidence cell in the claims tables; a rule puts further
figures in ``Verdict.details`` (or, for the per-task means of Table 2, leaves them to that
section)."""


@dataclass(frozen=True)
class Verdict:
    """A claim judged on one section.

    Attributes:
      verdict: "reproduced", "partly reproduced", "not reproduced" or "not testable ..."
        (with why), possibly followed by the budget it holds at.
      evidence: the figures it was judged on.
      budget: the budget judged, as the claims table shows it.
      size: how large that budget is; of a claim's verdicts the largest (compared as
        tuples) is its row of the claims table.
      text: the claim as stated for this budget where it names the budget's values (the
        buffer sizes compared), else None: the claim's ``text``.
      details: further figures the verdict rests on, too many for the evidence cell
        (``EVIDENCE_WORDS``); the claims section gives them after its table. None: none.
    """

    verdict: str
    evidence: str
    budget: str
    size: tuple = ()
    text: str | None = None
    details: str | None = None


@dataclass(frozen=True)
class Claim:
    """A claim of the paper and the rule that judges it.

    Attributes:
      id: its key, "C1" ... (the claims table lists claims in the order registered).
      text: the claim, in words.
      reads: the type of section it judges.
      judge: ``judge(data, sections)``: the verdict on one section of type ``reads``
        (``sections``: every section of the report, for a claim that reads a second
        one), or None where the section holds nothing to judge.
      select: ``select(sections)``: the sections judged; None: every one of type ``reads``.
      not_run: the evidence of its "not run" row where no section is selected; None: no
        row then.
    """

    id: str
    text: str
    reads: type
    judge: Callable[[SectionData, Sections], Verdict | None]
    select: Callable[[Sections], list] | None = None
    not_run: str | None = None


class Judged(NamedTuple):
    """One verdict of one claim: a row of the claims tables.

    Attributes:
      claim: the claim's key and text, "C1 PG+IS overestimates ...".
      verdict: the verdict.
      sweep: the sweep judged (None for a claim not run).
    """

    claim: str
    verdict: Verdict
    sweep: str | None


_CLAIMS: dict[str, Claim] = {}


def register_claim(claim: Claim) -> Claim:
    """Add ``claim`` to the claims every report judges.

    Args:
      claim: the claim; one registered before with the same ``id`` is replaced, in place.

    Returns:
      ``claim``.
    """
    if not isinstance(claim, Claim) or not claim.id or " " in claim.id:
        raise InputError(f"claim must be a Claim with a one-word id, got {claim!r}")
    _CLAIMS[claim.id] = claim
    return claim


def registered_claims() -> tuple[Claim, ...]:
    """Every registered claim.

    Returns:
      The claims, in the order registered.
    """
    return tuple(_CLAIMS.values())


def _judge_one(claim: Claim, sections: Sections) -> list[Judged]:
    """A claim's verdicts on every section it selects, largest budget first."""
    chosen = sections.of(claim.reads) if claim.select is None else claim.select(sections)
    if not chosen:
        if claim.not_run is None:
            return []
        return [Judged(f"{claim.id} {claim.text}", Verdict(NOT_RUN, claim.not_run, "-"), None)]
    out = []
    for data in chosen:
        v = claim.judge(data, sections)
        if v is not None:
            out.append(Judged(f"{claim.id} {v.text or claim.text}", v, data.sweep.name))
    return sorted(out, key=lambda j: tuple(-x for x in j.verdict.size))  # stable: store order


def judge_claims(sections: Iterable[SectionData]) -> list[Judged]:
    """Every claim judged on every section it selects: none where no section is of a
    type that a claim reads (the report holds no paper experiment).

    Args:
      sections: the report's sections, in the store's order.

    Returns:
      The verdicts, claim by claim in the order registered; a claim's largest budget
      first (most steps, then most seeds, then most tasks).
    """
    sections = Sections(sections)
    claims = registered_claims()
    if not any(sections.of(c.reads) for c in claims):
        return []
    return [j for c in claims for j in _judge_one(c, sections)]


def claims_table(judged: list[Judged]) -> list[dict]:
    """One row per claim: its verdict at the largest budget judged, that budget and its
    evidence, and the sweeps of the smaller budgets judged too (``claims_by_budget``).

    Args:
      judged: ``judge_claims``'s verdicts.

    Returns:
      The rows (claim, verdict, budget, evidence, smaller budgets, ``sweep``: the sweep
      judged, None for a claim not run, and ``details``: the verdict's further figures).
    """
    out: list[dict] = []
    for j in judged:
        if out and out[-1]["claim"].split()[0] == j.claim.split()[0]:
            out[-1]["smaller budgets"].append(j.sweep)
            continue
        v = j.verdict
        out.append(
            {
                "claim": j.claim,
                "verdict": v.verdict,
                "budget": v.budget,
                "evidence": v.evidence,
                "smaller budgets": [],
                "sweep": j.sweep,
                "details": v.details,
            }
        )
    for r in out:
        r["smaller budgets"] = ", ".join(r["smaller budgets"]) or "-"
    return out


def claims_by_budget(judged: list[Judged]) -> list[dict]:
    """The claims judged at a smaller budget than ``claims_table``'s: what each smaller
    budget gave, by the same rules.

    Args:
      judged: ``judge_claims``'s verdicts.

    Returns:
      One row (claim, budget, verdict, evidence, details) per (claim, smaller budget),
      largest budget first.
    """
    out, seen = [], set()
    for j in judged:
        key = j.claim.split()[0]
        if key in seen:
            v = j.verdict
            out.append(
                {
                    "claim": j.claim,
                    "budget": v.budget,
                    "verdict": v.verdict,
                    "evidence": v.evidence,
                    "details": v.details,
                }
            )
        seen.add(key)
    return out
