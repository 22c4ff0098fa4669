"""The short recipes of the docs: each is there, at most 12 lines, and runs as written.

docs/integrations.md's blocks (the SB3 SAC with the callback, WIS with a CI from a
Minari dataset) run in tests/test_integrations_doc.py; the guide's (WIS with a CI from a
list of episodes) runs here and prints the output the guide shows.
"""

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 12


def python_blocks(doc: str) -> list[tuple[str, str | None]]:
    """Each python block of the doc, with the plain output block right after it (if any)."""
    text = (ROOT / "docs" / doc).read_text()
    pattern = r"```python\n(.*?)```\n(?:\n```\n(.*?)```)?"
    return [(code, out or None) for code, out in re.findall(pattern, text, flags=re.S)]


SNIPPETS = {
    "sb3-sac-callback": (
        "integrations.md",
        lambda c: "from stable_baselines3 import SAC" in c and "ReuseErrorCallback(" in c,
    ),
    "minari-wis-ci": ("integrations.md", lambda c: 'from_minari("' in c and "estimate(" in c),
    "episodes-wis-ci": ("guide.md", lambda c: "from biris.ope import estimate" in c),
}


def snippet(name: str) -> tuple[str, str | None]:
    doc, matches = SNIPPETS[name]
    found = [(code, out) for code, out in python_blocks(doc) if matches(code)]
    assert len(found) == 1, f"{name}: {len(found)} blocks of docs/{doc} match"
    return found[0]


@pytest.mark.parametrize("name", sorted(SNIPPETS))
def test_each_recipe_is_there_and_short(name):
    code, _ = snippet(name)
    lines = code.rstrip("\n").splitlines()
    assert len(lines) <= MAX_LINES, f"{name} has {len(lines)} lines:\n{code}"
    assert "estimate(" in code or "ReuseErrorCallback" in code


def test_the_list_of_episodes_recipe_prints_what_the_guide_shows():
    code, shown = snippet("episodes-wis-ci")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "docs/guide.md", "exec"), {"__name__": "__doc__"})
    assert shown is not None and out.getvalue() == shown
