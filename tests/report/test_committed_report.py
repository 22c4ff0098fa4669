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
    lines = lambda p: p.read_text().splitlines()[1:]  # noqa: E731 (line 0 names the source)
    assert lines(tmp_path / "report.md")[2:] == lines(REPORT / "report.md")[2:]
