"""``biris import`` and ``biris export`` killed in a real process at a point the test
picks (the ``BIRIS_TEST_PAUSE`` hook: the process writes a marker file there and
waits): SIGTERM and SIGINT leave nothing behind; SIGKILL leaves only a temporary that
the next command removes; the target is never half-made, and an old export stays whole."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from biris.cli import main

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "sweeps" / "smoke.toml"


def _sweep(store: Path, *sets: str) -> None:
    args = ["sweep", str(SMOKE), "--store", str(store), "--workers", "1", "--no-progress"]
    assert main([*args, "--set", "sleep_s=0", *sum((["--set", s] for s in sets), [])]) == 0


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Two stores of different content and the export of the first."""
    d = tmp_path_factory.mktemp("made")
    _sweep(d / "a.db")
    _sweep(d / "b.db", "seeds=5", "n_metrics=4")
    assert main(["export", str(d / "a.db"), "--out", str(d / "export")]) == 0
    return d


def _start(args: list[str], cwd: Path, point: str) -> tuple[subprocess.Popen, Path]:
    """The command in a process that stops at ``point``; returns it once it is there."""
    marker = cwd / f"at-{point}.marker"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "BIRIS_TEST_PAUSE": f"{point}:{marker}"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "biris.cli", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 180  # the start of Python and biris, not a race
    while not marker.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"never reached {point}: {out}{err}")
        time.sleep(0.05)
    marker.unlink()
    return proc, marker


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("point", ["import-rows", "import-rename"])
def test_import_killed_leaves_a_temporary_the_next_import_removes(made, tmp_path, capsys, point):
    proc, _ = _start(["import", str(made / "export"), "--store", "t.db"], tmp_path, point)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    left = _names(tmp_path)
    assert "t.db" not in left and left and all(n.startswith(".t.db.import-") for n in left)
    # the target is not there, and nothing calls the half-made one a store
    assert main(["status", str(tmp_path / "t.db")]) == 2
    err = capsys.readouterr().err
    assert "does not exist (an import into it was cut short" in err
    assert main(["import", str(made / "export"), "--store", str(tmp_path / "t.db")]) == 0
    out = capsys.readouterr().out
    assert "imported 6 jobs" in out and "left by an interrupted import" in out
    assert _names(tmp_path) == ["t.db"]
    assert main(["status", str(tmp_path / "t.db")]) == 0
    assert "| smoke | synthetic | plain  | 0       | 0       | 6    | 0      |" in (
        capsys.readouterr().out
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_import_stopped_by_a_signal_leaves_nothing(made, tmp_path, sig):
    proc, _ = _start(["import", str(made / "export"), "--store", "t.db"], tmp_path, "import-rows")
    os.kill(proc.pid, sig)
    assert proc.wait(timeout=60) == 130, proc.stderr.read()
    assert "biris: interrupted" in proc.stderr.read()
    assert _names(tmp_path) == []


@pytest.mark.parametrize("point", ["export-files", "export-swap"])
def test_export_killed_over_an_old_export_leaves_it_whole(made, tmp_path, capsys, point):
    out = tmp_path / "export"
    assert main(["export", str(made / "a.db"), "--out", str(out)]) == 0
    old = _files(out)
    capsys.readouterr()
    proc, _ = _start(["export", str(made / "b.db"), "--out", "export"], tmp_path, point)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert _files(out) == old  # never new jobs.csv beside old curves.csv
    assert any(n.startswith(".export.export-") for n in _names(tmp_path))
    assert main(["import", str(out), "--store", str(tmp_path / "old.db")]) == 0
    assert "imported 6 jobs" in capsys.readouterr().out
    # the next export removes the temporary and replaces the old export whole
    assert main(["export", str(made / "b.db"), "--out", str(out)]) == 0
    assert _names(tmp_path) == ["export", "old.db"]
    assert main(["import", str(out), "--store", str(tmp_path / "new.db")]) == 0
    assert "imported 9 jobs" in capsys.readouterr().out


def test_export_stopped_by_sigterm_leaves_the_old_export_and_nothing_else(made, tmp_path):
    out = tmp_path / "export"
    assert main(["export", str(made / "a.db"), "--out", str(out)]) == 0
    old = _files(out)
    proc, _ = _start(["export", str(made / "b.db"), "--out", "export"], tmp_path, "export-files")
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=60) == 130, proc.stderr.read()
    assert _files(out) == old and _names(tmp_path) == ["export"]
