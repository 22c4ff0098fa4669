"""The scripts of examples/ run end to end at a small budget."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(script, *args, timeout=300):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_sac_biris_jax_trains_and_reports_its_reuse_error():
    out = run(
        "sac_biris_jax.py",
        "--total-timesteps",
        "300",
        "--learning-starts",
        "100",
        "--batch-size",
        "32",
        "--hidden",
        "32",
        "--eval-episodes",
        "2",
        "--log-every",
        "150",
    )
    lines = out.splitlines()
    logged = [line for line in lines if "biris_penalty" in line]
    assert [line.split(":")[0] for line in logged] == ["step 150", "step 300"]
    assert any("episodic return" in line for line in lines)
    assert lines[-1].startswith("reuse error ") and "mean Q(s, pi(s))" in lines[-1]


def test_pendulum_offline_reuse_records_trains_and_measures():
    pytest.importorskip("minari")
    out = run(
        "pendulum_offline_reuse.py",
        "--runs",
        "3",
        "--episodes-per-half",
        "5",
        "--true-episodes",
        "40",
        "--steps",
        "30",
    )
    lines = out.splitlines()
    assert lines[0] == "dataset: 30 episodes of 20 steps, log pi_hat logged"
    assert [line.split(":")[0] for line in lines[1:4]] == ["run 0", "run 1", "run 2"]
    assert lines[-2].startswith("reuse bias, training half - J: ")
    assert lines[-1].startswith("held-out half - J: ")
