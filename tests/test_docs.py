"""The documentation matches the code: README's Python example runs, every `biris ...`
command shown in README.md, docs/guide.md and docs/results.md parses, and the API reference
builds with the documented pdoc command."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import tyro

from biris.cli import Command

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "docs" / "guide.md", ROOT / "docs" / "results.md"]


def _blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", path.read_text(), flags=re.S)


def _commands(path: Path) -> list[str]:
    """Every `biris ...` command of the file's bash blocks (continuations joined)."""
    out = []
    for block in _blocks(path, "bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#")[0].strip()
            for part in line.split("&&"):
                part = part.strip()
                if part.startswith("biris "):
                    out.append(part)
    return out


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_documented_command_parses(path):
    commands = _commands(path)
    assert commands, f"no biris command found in {path.name}"
    for cmd in commands:
        args = shlex.split(cmd)[1:]
        try:
            tyro.cli(Command, args=args, config=(tyro.conf.OmitSubcommandPrefixes,))
        except SystemExit as err:
            pytest.fail(f"{path.name}: `{cmd}` does not parse (exit {err.code})")


def test_readme_python_example_runs():
    (code,) = _blocks(ROOT / "README.md", "python")
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == ["PG+IS", "PG+WIS", "PG+IS+BIRIS", "PG+WIS+BIRIS"]
    assert all(float(ln.split()[1]) > 0 for ln in lines[:2])  # the reuse bias is optimistic


# the one command of CONTRIBUTING.md that builds the API reference (the docs extra)
API_COMMAND = ["-m", "pdoc", "biris", "-d", "google", "-o"]


def test_api_reference_builds(tmp_path):
    pytest.importorskip("pdoc", reason="pdoc is not installed: pip install -e '.[docs]'")
    assert " ".join(["python", *API_COMMAND, "site"]) in (ROOT / "CONTRIBUTING.md").read_text()
    proc = subprocess.run(
        [sys.executable, *API_COMMAND, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    pages = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.html")}
    packages = ["agents", "buffers", "experiments", "gridworld", "ope", "regularizers", "theory"]
    assert {"index.html", "biris.html"} | {f"biris/{p}.html" for p in packages} <= pages
    ope = (tmp_path / "biris" / "ope.html").read_text()
    assert 'id="weighted_is"' in ope
    assert '<h6 id="arguments">Arguments:</h6>' in ope  # the Args sections, rendered
    store = (tmp_path / "biris" / "experiments.html").read_text()
    assert 'id="Store.status"' in store  # the methods of classes too


def test_ci_runs_exactly_the_readme_test_command():
    setup = _blocks(ROOT / "README.md", "bash")
    test_line = [line for block in setup for line in block.splitlines() if "pytest" in line]
    assert len(test_line) == 1
    command = test_line[0].split("&&")[-1].strip()
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert command in ci_lines
