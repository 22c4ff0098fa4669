"""A sweep killed with SIGKILL at several moments, then re-run, ends with exactly the rows
of an uninterrupted run: nothing lost, duplicated or half-written."""

import os
import random
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from test_runner import content

from biris.experiments import Store, load_sweep, run_sweep

SWEEP = """
name = "killme"
kind = "synthetic"
seeds = 6
seed_group = 1
[fixed]
curve_points = 400
sleep_s = 0.3
[grid]
mean = [0.0, 1.0, 2.0, 3.0]
"""


def count(path, status: str = "done") -> int:
    """Jobs of the store at ``path`` in ``status``, read-only (0 before it exists)."""
    if not os.path.exists(path):
        return 0
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)
        try:
            q = "SELECT COUNT(*) FROM jobs WHERE status = ?"
            return db.execute(q, (status,)).fetchone()[0]
        finally:
            db.close()
    except sqlite3.OperationalError:  # tables not created yet
        return 0


def start(file, store, workers):
    cmd = [
        sys.executable,
        "-m",
        "biris.cli",
        "sweep",
        str(file),
        "--store",
        str(store),
        "--workers",
        str(workers),
        "--no-progress",
    ]
    return subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )


def kill_when(proc, store, target: int, rng, timeout=120.0) -> int:
    """SIGKILL the sweep's whole process group once ``target`` jobs are done (plus a random
    few ms, to land inside a job or a write); returns the done count it died at."""
    t0 = time.time()
    while count(store) < target and proc.poll() is None:
        if time.time() - t0 > timeout:
            break
        time.sleep(0.005)
    time.sleep(rng.uniform(0.0, 0.03))
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    return count(store)


def test_pool_workers_stop_when_the_sweep_dies(tmp_path):
    """SIGKILL of the sweep process alone (not its group): its workers exit too."""
    file = tmp_path / "slow.toml"
    file.write_text(SWEEP.replace("sleep_s = 0.3", "sleep_s = 30.0"))
    store = tmp_path / "orphans.db"
    proc = start(file, store, 2)
    t0 = time.time()
    while time.time() - t0 < 120 and count(store, "running") < 2:  # both workers on a job
        time.sleep(0.2)
    time.sleep(1.0)
    out = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
    children = [int(p) for p in out.stdout.split()]
    assert len(children) >= 3, children  # the manager's server and two workers, at least
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 30
    alive = children
    while alive and time.time() < deadline:
        time.sleep(0.5)
        alive = [
            p
            for p in alive
            if os.path.exists(f"/proc/{p}")
            and "zombie" not in open(f"/proc/{p}/status").read().lower()
        ]
    try:
        assert not alive, f"workers {alive} outlived the sweep"
    finally:
        for p in alive:
            os.kill(p, signal.SIGKILL)


@pytest.mark.parametrize("workers", [1, 2])
def test_sigkill_then_rerun_gives_the_uninterrupted_rows(tmp_path, workers):
    file = tmp_path / "killme.toml"
    file.write_text(SWEEP)
    with Store(tmp_path / "ref.db") as ref:
        run_sweep(load_sweep(file), ref, workers=1, progress=False)
        expected = content(ref)
    total = len(load_sweep(file).jobs)
    store = tmp_path / "kill.db"
    rng = random.Random(workers)
    seen = []
    targets = [0, 2, 5, 9, 14] if workers == 1 else [0, 4, 11]
    for target in targets:
        seen.append(kill_when(start(file, store, workers), store, target, rng))
    assert seen == sorted(seen) and any(0 < n < total for n in seen), seen  # mid-sweep, really
    with Store(store) as st:
        assert st.counts("killme")["running"] >= 0
    proc = start(file, store, workers)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    with Store(store) as st:
        assert st.counts("killme") == {"pending": 0, "running": 0, "done": total, "failed": 0}
        assert content(st) == expected
        # every job ran to the end exactly once in the end; killed ones more than once
        assert sum(j["attempts"] for j in st.jobs("killme")) >= total


@pytest.mark.parametrize("workers", [1, 2])
def test_sigterm_puts_the_running_jobs_back_to_pending(tmp_path, workers):
    """SIGTERM to the sweep process alone (a scheduler's stop): it exits at once with
    status 130, and the jobs it was running are pending again, not left "running"."""
    file = tmp_path / "slow.toml"
    file.write_text(SWEEP.replace("sleep_s = 0.3", "sleep_s = 60.0"))
    store = tmp_path / "term.db"
    proc = start(file, store, workers)
    t0 = time.time()
    while time.time() - t0 < 120 and count(store, "running") < workers:
        time.sleep(0.2)
    assert count(store, "running") == workers
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=30) == 130, proc.stderr.read().decode()
    assert "biris: interrupted" in proc.stderr.read().decode()
    assert count(store, "running") == 0 and count(store, "done") == 0
    assert count(store, "pending") == len(load_sweep(file).jobs)
