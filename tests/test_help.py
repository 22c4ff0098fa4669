"""Help texts wrap at sentence boundaries: the line breaks of a docstring in the source
do not reach the terminal."""

import re

import pytest

from biris.cli import main
from biris.cli._help import field_docstrings, reflow


def test_reflow_joins_the_lines_of_a_sentence_and_keeps_sentences_apart():
    text = """Show the progress (steps, ETA): a bar on a
    terminal, one line per evaluation elsewhere. Default: on, e.g. in a log
    file or pipe; see Sec. 4.3 too.

    A paragraph, then a list:
    - one item
      going on
    - two"""
    assert reflow(text) == (
        "Show the progress (steps, ETA): a bar on a terminal, one line per evaluation "
        "elsewhere.\nDefault: on, e.g. in a log file or pipe; see Sec. 4.3 too.\n\n"
        "A paragraph, then a list:\n- one item going on\n- two"
    )
    assert reflow("One line.") == "One line."


def test_field_docstrings_are_read_from_the_source():
    from biris.cli.mujoco import Evaluate

    docs = field_docstrings(Evaluate)
    assert docs["file"] == "The saved policy." and "module:factory" in docs["env"]


@pytest.mark.parametrize(
    "argv, sentences",
    [
        (
            ["train"],
            [
                "Show the progress on stderr (steps, steps/s, ETA, last evaluation): a bar on a "
                "terminal, one plain line per evaluation in a log file or pipe.",
                "Record the run in this results store (created if missing): `biris report "
                "STORE` then shows its curves, best return and reuse error.",
            ],
        ),
        (
            ["evaluate"],
            [
                "Task to test on: a registered id, or a dotted path module:factory to a "
                "function or env class of one's own (installed or on PYTHONPATH).",
                "Default: the env the file records",
            ],
        ),
    ],
)
def test_a_sentence_of_help_breaks_only_at_the_terminals_width(
    argv, sentences, capsys, monkeypatch
):
    monkeypatch.setenv("COLUMNS", "300")  # wide enough for each sentence on one line
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    out = capsys.readouterr().out
    for sentence in sentences:
        assert sentence in out, sentence
    if argv == ["evaluate"]:
        assert re.search(r"^[│ ]*Default: the env the file records", out, flags=re.M)
