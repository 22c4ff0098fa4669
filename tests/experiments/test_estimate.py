"""biris sweep --dry-run: each job's estimated time from measured steps/s, and the total."""

import csv
import json
import statistics
from pathlib import Path

import pytest

from biris.cli import main
from biris.experiments import expand
from biris.experiments.estimate import COMMITTED, Measured, estimate, measurements, summary

ROOT = Path(__file__).resolve().parents[2]


def mujoco(env="Hopper-v5", steps=100_000, **top):
    return expand(
        {
            "name": "m",
            "kind": "mujoco",
            "seeds": 1,
            "fixed": {"env": env, "steps": steps, "algo": "td3"},
            **top,
        }
    )


def measured(env, rate, n=1, label="td3"):
    params = {"env": env, "hidden": [256, 256], "batch_size": 256}
    return Measured("mujoco", label, n, params, {"steps_per_s": rate}, "test")


def test_a_job_is_its_steps_over_the_median_rate_of_jobs_like_it():
    (job,) = mujoco().jobs
    rates = [measured("Hopper-v5", r) for r in (100.0, 200.0, 120.0)]
    rates += [
        measured("Ant-v5", 10.0),
        measured("Hopper-v5", 1.0, n=2),
        measured("Hopper-v5", 1.0, label="sac"),
    ]
    e = estimate(job, rates)
    assert e.seconds == 100_000 / 120.0 and e.basis == "120 steps/s, 3 jobs"
    other = estimate(job, [measured("Ant-v5", 50.0), measured("Walker2d-v5", 70.0)])
    assert other.seconds == 100_000 / 60.0 and other.basis.endswith("on other tasks")
    none = estimate(job, [measured("Hopper-v5", 100.0, n=2)])
    assert none.seconds is None and none.basis == "no measurement"
    text = summary([job, job], [e, none], jobs_at_once=2, cpus_per_job=1)
    assert "estimated job time: 0.23 h in all (1 of 2 jobs; 1 without a measurement)" in text
    assert "measured in test" in text and "CPU-hours at 1 CPUs a job: 0.2" in text


@pytest.mark.skipif(not (COMMITTED / "jobs.csv").is_file(), reason="no committed export")
def test_the_committed_measurements_give_table2_its_figures():
    """The figure of a full-budget SAC job on InvertedPendulum is 1M steps over the median
    steps/s of the committed done SAC jobs on that task (read here straight from the CSV)."""
    with open(COMMITTED / "jobs.csv", newline="") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if r["kind"] == "mujoco"
            and r["label"] == "sac"
            and r["status"] == "done"
            and json.loads(r["params"])["env"] == "InvertedPendulum-v5"
        ]
    rate = statistics.median(json.loads(r["info"])["steps_per_s"] for r in rows)
    sweep = expand(
        {
            "name": "t",
            "kind": "mujoco",
            "seeds": 1,
            "fixed": {"env": "InvertedPendulum-v5", "algo": "sac"},
        }
    )
    e = estimate(sweep.jobs[0], measurements(None))
    assert e.seconds == pytest.approx(1_000_000 / rate, rel=1e-12) and len(rows) >= 5
    assert e.sources == ("docs/results/store (a 2-core CPU, no GPU, two jobs at a time)",)


def test_dry_run_prints_estimates_and_writes_nothing(tmp_path, capsys):
    store = tmp_path / "none.db"
    argv = ["sweep", str(ROOT / "sweeps" / "table2.toml"), "--dry-run", "--store", str(store)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| est. time |" in out and "estimated job time:" in out and "in all (300 of 300" in out
    assert "wall time with" in out and not store.exists()
    assert main([*argv, "--set", "seed_group=10", "--backend", "ray", "--gpus-per-job", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "none of the 30 jobs has a measurement" in out and "no GPU was measured" in out
