"""The project's files speak to their readers, not of how the project was made.

Everywhere (code, tests, docs, sweep files, CI): no words about the sessions, issues or
people that made the project. In the reader's prose (README.md, CONTRIBUTING.md, docs/):
no goals of the project or verdicts on them ("met", "not met"), no history of earlier
versions, and no "here" or "this machine" standing for the machine a figure was measured
on (README.md names it: the reference machine). MiniGrid's goal cell is the paper's own
word and stays allowed.

The generated report (docs/results/report/) is checked by its own tests; docs/cli.md is
written from the command line's help, which speaks of the machine a command runs on.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve()

CODE = [
    *sorted(
        p
        for d in ("src", "tests", "bench", "scripts", "examples")
        for p in (ROOT / d).rglob("*.py")
    ),
    *sorted((ROOT / "src" / "biris" / "sweeps").rglob("*.toml")),
    *sorted((ROOT / "examples").glob("*.toml")),
    ROOT / ".ci" / "run",
    ROOT / "pyproject.toml",
]
PROSE = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]

# how the project was made: sessions, issue numbers, the people of its making
PROCESS = [
    r'(?<!scope=")(?<!scope=\')\bsessions?\b',
    r"\bissues? #?\d+\b",
    r"\bthe lead\b",
    r"\blead engineer\b",
    r"\bhelper (?:session|engineer|agent)s?\b",
    r"\bworktrees?\b",
]
# the project's own targets and verdicts on them, history, and "here" for a machine
TARGETS = [r"\bgoals?\b", r"\b(?:not )?met\b"]
HISTORY = [
    r"\b(?:an |the )?earlier (?:version|penalty|release|implementation|code)s?\b",
    r"\bprevious (?:version|release|implementation)s?\b",
    r"\bused to be\b",
]
MACHINE = [
    r"\bthis machine\b",
    r"\bthis (?:VM|CPU|computer|laptop)\b",
    r"\b(?:measured|run|ran|timed|tested|benchmarked|took|compiled?) here\b",
    r"\bhere at \d",
    r"\((?:one|two|\d+) here\)",
    r"\bverdict here\b",
]
# MiniGrid's goal (the paper's word), and code spans, are not the project's targets
ALLOWED_GOAL = [
    r"\b(?:enters?|entering|entered|reach(?:es|ed|ing)?|at|to|into|in|on|of)\s+the\s+goal\b(?!s)",
    r"\bP\(goal\)",
    r"\bgoal[_ -](?:probability|reward|cell|state)s?\b",
    r"\bnon-goal\b",
    r"`[^`\n]*`",
]


def _hits(text: str, patterns: list[str]) -> list[str]:
    return [m.group(0) for p in patterns for m in re.finditer(p, text, flags=re.I)]


def _prose_hits(path: Path) -> list[str]:
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)  # commands and code, not prose
    for allowed in ALLOWED_GOAL:
        text = re.sub(allowed, " ", text, flags=re.I)
    machine = [] if path.name == "cli.md" else MACHINE
    return _hits(text, TARGETS + HISTORY + machine)


@pytest.mark.parametrize(
    "path", [p for p in CODE + PROSE if p != THIS], ids=lambda p: str(p.relative_to(ROOT))
)
def test_no_words_about_how_the_project_was_made(path):
    found = _hits(path.read_text(encoding="utf-8"), PROCESS)
    assert not found, f"{path.relative_to(ROOT)}: {found}"


@pytest.mark.parametrize("path", PROSE, ids=lambda p: str(p.relative_to(ROOT)))
def test_prose_states_findings_not_goals_history_or_here(path):
    found = _prose_hits(path)
    assert not found, f"{path.relative_to(ROOT)}: {found}"


@pytest.mark.parametrize(
    "text",
    [
        "The speed goal against SBX (>= 1.3x steps/s) is not met (1.05-1.36x).",
        "Goals: <= 3 minutes (met), >= 100x (met).",
        "An earlier version counted log-weights within 1e-5 as 0.",
        "at seeds 0-49 with the earlier penalty it was 14 of 40",
        "MuJoCo has been run here at 20k-200k steps.",
        "It runs in about 17 s on this machine.",
        "the training sweeps run as many jobs as there are cores (two here)",
        "| claim of the paper | verdict here |",
    ],
)
def test_the_old_wording_is_refused(text, tmp_path):
    path = tmp_path / "page.md"
    path.write_text(text)
    assert _prose_hits(path)


@pytest.mark.parametrize(
    "text",
    [
        "the mass that enters the goal at step t is paid 1 - 0.9 (t + 1) / max_steps",
        "a policy reaches the goal in only a few episodes; P(goal) and `p_goal`",
        "Every figure was measured on the reference machine (2 CPU cores, 24 GiB, no GPU).",
        "its process cannot be checked from this host",
    ],
)
def test_the_papers_words_and_the_new_wording_pass(text, tmp_path):
    path = tmp_path / "page.md"
    path.write_text(text)
    assert not _prose_hits(path)
