"""scripts/slurm/biris_ray.sbatch: valid bash, and its reading of Slurm's time left."""

import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "slurm" / "biris_ray.sbatch"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")


def test_the_sbatch_script_parses():
    run = subprocess.run(["bash", "-n", str(SCRIPT)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    text = SCRIPT.read_text()
    assert "#SBATCH --time=" in text and "--stop-after" in text and "--checkpoint-root" in text


@pytest.mark.parametrize(
    ("squeue", "minutes"),
    [
        ("1-02:03:04", 1563),
        ("23:59:59", 1439),
        ("45:10", 45),
        ("0:30", 0),
        ("UNLIMITED", 1000000),
    ],
)
def test_minutes_left_reads_squeue(squeue, minutes):
    """Sourced, the script defines its functions and runs nothing."""
    run = subprocess.run(
        ["bash", "-c", f'source "{SCRIPT}" && minutes_left {squeue}'],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == str(minutes)
