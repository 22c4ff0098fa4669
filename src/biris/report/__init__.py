"""``biris report``: Markdown and self-contained HTML reports read from a results store."""

from biris.report.build import build_report, open_source

__all__ = ["build_report", "open_source"]
