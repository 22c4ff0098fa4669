"""A result's revision says when the code that ran was not the revision's."""

import pytest

from biris import _provenance


@pytest.mark.parametrize("status, want", [("", "abc123"), (" M src/biris/x.py", "abc123-dirty")])
def test_a_changed_tracked_file_marks_the_revision(monkeypatch, status, want):
    answers = {"rev-parse": "abc123", "status": status}
    monkeypatch.setattr(_provenance, "_git", lambda *args: answers[args[0]])
    _provenance.git_revision.cache_clear()
    try:
        assert _provenance.git_revision() == want
    finally:
        _provenance.git_revision.cache_clear()


def test_outside_a_checkout_there_is_no_revision(monkeypatch):
    monkeypatch.setattr(_provenance, "_git", lambda *args: None)
    _provenance.git_revision.cache_clear()
    try:
        assert _provenance.git_revision() is None
    finally:
        _provenance.git_revision.cache_clear()


def test_short_revision_keeps_the_mark():
    assert _provenance.short_revision("0123456789abcdef-dirty") == "0123456789-dirty"
    assert _provenance.short_revision("0123456789abcdef") == "0123456789"
