"""Layout is the formatter's job: no per-line override of ``ruff format`` in the project's
Python files (``# fmt: off`` / ``# fmt: on`` stay allowed around literal data tables)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("src", "tests", "bench", "scripts", "examples")


def test_no_per_line_formatter_override():
    marker = "fmt: " + "skip"  # split, so this file does not match itself
    found = [
        f"{path.relative_to(ROOT)}:{i}"
        for folder in FOLDERS
        for path in sorted((ROOT / folder).rglob("*.py"))
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if marker in line
    ]
    assert not found, f"remove the per-line formatter override at {', '.join(found)}"
