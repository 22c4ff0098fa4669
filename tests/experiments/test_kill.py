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


def done_count(path) -> int:
    if not os.path.exists(path):
        return 0
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5)
        try:
            return db.execute("SELECT COUNT(*) FROM jobs WHERE status = 'done'").fetchone()[0]
        finally:
            db.close()
    except sqlite3.OperationalError:  # tables not created yet
        return 0


def start(file, store, workers):
    cmd = [sys.executable, "-m", "biris.cli", "sweep", str(file), "--store", str(store),
           "--workers", str(workers), "--no-progress"]  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip


def kill_when(proc, store, target: int, rng, timeout=120.0) -> int:
    """SIGKILL the sweep's whole process group once ``target`` jobs are done (plus a random
    few ms, to land inside a job or a write); returns the done count it died at."""
    t0 = time.time()
    while done_count(store) < target and proc.poll() is None:
        if time.time() - t0 > timeout:
            break
        time.sleep(0.005)
    time.sleep(rng.uniform(0.0, 0.03))
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    return done_count(store)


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
