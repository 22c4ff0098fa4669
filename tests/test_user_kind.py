"""The examples under examples/ run as documented."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _biris(args, tmp_path, **env):
    env = {**os.environ, **env}
    return subprocess.run(
        [sys.executable, "-m", "biris.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )


def test_a_job_kind_of_ones_own_runs_through_sweep_store_and_report(tmp_path):
    path = os.pathsep.join([str(ROOT / "examples"), os.environ.get("PYTHONPATH", "")])
    store = tmp_path / "b.db"
    sweep = str(ROOT / "examples" / "bandit_sweep.toml")
    proc = _biris(
        ["sweep", sweep, "--store", str(store), "--no-progress"], tmp_path, PYTHONPATH=path
    )
    assert proc.returncode == 0, proc.stderr
    assert "4 jobs" in proc.stdout or "4 run" in proc.stdout, proc.stdout
    proc = _biris(["report", str(store), "--out", str(tmp_path / "r")], tmp_path, PYTHONPATH=path)
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "r" / "report.md").read_text()
    assert "Sweep `bandit-reuse` (plain)" in md and "| bandit m=10 | is " in md
    # optimism on its own buffer: J_hat above J, most for the small buffer
    rows = [ln.split("|") for ln in md.splitlines() if ln.startswith("| bandit m=")]
    mean = {(r[1].strip(), r[3].strip()): float(r[5]) for r in rows}
    assert mean[("bandit m=10", "j_hat")] > mean[("bandit m=10", "j")]
    gap = {m: mean[(m, "j_hat")] - mean[(m, "j")] for m in ("bandit m=10", "bandit m=40")}
    assert gap["bandit m=10"] > gap["bandit m=40"]


def test_a_kind_path_that_does_not_import_is_refused_before_work(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nkind = "no_such_module:Kind"\n')
    proc = _biris(["sweep", str(bad), "--store", str(tmp_path / "s.db")], tmp_path)
    assert proc.returncode == 2 and "cannot import module 'no_such_module'" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "s.db").exists()
