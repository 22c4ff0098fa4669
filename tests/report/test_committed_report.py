"""docs/results.md's numbers come from the committed store export: regenerating the report
from it gives exactly the committed summary (tables, aggregates and claims)."""

import json
from pathlib import Path

from biris.report import build_report

ROOT = Path(__file__).resolve().parents[2]
STORE = ROOT / "docs" / "results" / "store"
REPORT = ROOT / "docs" / "results" / "report"


def test_committed_report_is_what_the_committed_export_gives(tmp_path):
    build_report(STORE, tmp_path)
    got = json.loads((tmp_path / "summary.json").read_text())
    want = json.loads((REPORT / "summary.json").read_text())
    assert got == want, "run: biris report docs/results/store --out docs/results/report"
    # the same Markdown but for its third line, which names where it was written
    got_md, want_md = (
        p.read_text().splitlines() for p in (tmp_path / "report.md", REPORT / "report.md")
    )
    assert got_md[:2] + got_md[3:] == want_md[:2] + want_md[3:]
