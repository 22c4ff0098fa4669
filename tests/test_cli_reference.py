"""docs/cli.md is current, and holds every command, option, default and choice that
``biris ... --help`` prints."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest
import tyro

from biris.cli import Command

ROOT = Path(__file__).resolve().parents[1]
CLI_MD = ROOT / "docs" / "cli.md"


def _script():
    spec = importlib.util.spec_from_file_location(
        "cli_reference", ROOT / "scripts/cli_reference.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _help(path: tuple[str, ...], capsys, monkeypatch) -> str:
    """What ``biris PATH --help`` prints, on a terminal wide enough not to wrap."""
    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit):
        tyro.cli(
            Command,
            args=[*path, "--help"],
            prog="biris",
            config=(tyro.conf.OmitSubcommandPrefixes,),
        )
    return capsys.readouterr().out


def _help_entries(text: str) -> list[dict]:
    """The options of a help text: flags, choices, the default and the help words."""
    entries, current = [], None
    for line in text.splitlines():  # a terminal's boxed layout or a pipe's plain one
        body = line.rstrip()
        if body.startswith("│"):
            body = body[1:].removesuffix("│").rstrip()
        stripped = body.lstrip()
        indent = len(body) - len(stripped)
        if current is not None and stripped and indent > current["at"]:
            current["text"] += " " + stripped
        elif stripped.startswith("-") and set(stripped) - {"-"}:
            parts = re.split(r"\s{2,}", stripped, maxsplit=1)
            current = {"head": parts[0], "text": parts[1] if len(parts) > 1 else "", "at": indent}
            entries.append(current)
        else:
            current = None
    out = []
    for e in entries:
        flags = re.findall(r"--[\w.-]+", e["head"])
        if flags == ["--help"]:
            continue
        text = " ".join(e["text"].split())
        end = re.search(r"\((default: ([^()]*)|repeatable|required)\)$", text)
        assert end is not None, f"no default in the help of {flags}: {text!r}"
        default = end.group(2) if end.group(2) is not None else end.group(1)
        choices = [c for c in re.findall(r"\{([^{}]*)\}", e["head"]) if c != "None"]
        out.append(
            {
                "flags": flags,
                "choices": [c for c in choices if not c.startswith("[")],
                "default": default,
                "help": text[: end.start()].strip(),
            }
        )
    return out


def _section(path: tuple[str, ...]) -> str:
    text = CLI_MD.read_text()
    head = f"## `{' '.join(['biris', *path])}`\n"
    assert head in text, f"docs/cli.md has no section {head.strip()}"
    return text.split(head, 1)[1].split("\n## ", 1)[0]


def _rows(section: str) -> dict[str, list[str]]:
    """The option rows of a section's tables, by their first flag."""
    rows = {}
    for line in section.splitlines():
        if line.startswith("| `--"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[re.findall(r"`(--[\w.-]+)`", cells[0])[0]] = cells
    return rows


def _paths(docs, out=None) -> list[tuple[str, ...]]:
    out = [] if out is None else out
    for cmd in docs:
        out.append(cmd.path)
        _paths(cmd.subcommands, out)
    return out


def test_cli_reference_is_current():
    script = _script()
    assert CLI_MD.read_text() == script.render(), (
        "docs/cli.md is out of date: run python scripts/cli_reference.py"
    )


def test_every_help_option_default_and_choice_is_in_the_reference(capsys, monkeypatch):
    paths = _paths(_script().command_docs())
    top = _help((), capsys, monkeypatch)
    listed = re.search(r"usage: biris \[-h\] \{([^}]*)\}", top).group(1).split(",")
    assert [p[0] for p in paths if len(p) == 1] == listed
    checked = 0
    for path in paths:
        section = _section(path)
        rows = _rows(section)
        entries = _help_entries(_help(path, capsys, monkeypatch))
        for entry in entries:
            where = f"biris {' '.join(path)} {entry['flags'][0]}"
            assert entry["flags"][0] in rows, f"docs/cli.md misses {where}"
            cells = rows[entry["flags"][0]]
            assert re.findall(r"`(--[\w.-]+)`", cells[0]) == entry["flags"], where
            assert cells[2].strip("`") == entry["default"], f"{where}: default"
            for choice in entry["choices"]:
                assert "{" + choice + "}" in cells[1], f"{where}: choices {choice}"
            assert " ".join(entry["help"].split()) == cells[3].replace("\\|", "|"), where
            checked += 1
        shown = {e["flags"][0] for e in entries}
        assert set(rows) == shown, f"biris {' '.join(path)}: options --help does not show"
    assert checked > 100
