"""A sweep on a real multi-node Ray cluster on this machine (``ray.cluster_utils.Cluster``:
a head and two worker nodes, each its own raylet): a worker node dies mid-job and its job
resumes on the other node from its last checkpoint; the driver is SIGKILLed and a new one
resumes its job; the store holds every job once, with the curves of an uninterrupted local
run, bit for bit (same machine, same shapes).

Timeouts only guard against a hang (they fail the test with what was seen); no assertion
depends on how fast anything ran.
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from biris.agents.checkpoint import CheckpointDir, join
from biris.experiments import Store, expand, run_sweep

ray = pytest.importorskip("ray")
# one xdist worker runs every test that starts Ray: two Ray instances on one machine clash
pytestmark = [pytest.mark.cluster, pytest.mark.xdist_group("ray")]

FIXED = {
    "env": "InvertedPendulum-v5",
    "algo": "td3",
    "steps": 1500,
    "warmup": 200,
    "batch_size": 32,
    "hidden": [32, 32],
    "buffer_size": 5000,
    "eval_every": 500,
    "eval_episodes": 2,
    "reuse_states": 50,
    "checkpoint_every": 500,
}
HANG_S = 300  # a stage that takes longer than this has hung


def sweep_spec(seeds):
    return {"name": "c", "kind": "mujoco", "seeds": seeds, "fixed": FIXED}


def curves(st):
    return {row[:5]: row[5] for row in st.rows("curves")}


def wait_for(what, condition, extra=""):
    deadline = time.monotonic() + HANG_S
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} within {HANG_S} s {extra}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def cluster():
    """Head (no CPU: jobs go to the workers) and two worker nodes of one CPU each."""
    from ray.cluster_utils import Cluster

    c = Cluster(
        initialize_head=True,
        head_node_args={
            "num_cpus": 0,
            "include_dashboard": False,
            # find a dead node in ~3 s rather than Ray's default of ~30 s
            "_system_config": {"health_check_period_ms": 1000, "health_check_failure_threshold": 3},
        },
    )
    workers = [c.add_node(num_cpus=1) for _ in range(2)]
    c.wait_for_nodes()
    ray.init(address=c.address, log_to_driver=False)
    yield c, workers
    ray.shutdown()
    c.shutdown()


def test_a_lost_node_and_a_killed_driver_lose_no_work(cluster, tmp_path):
    c, (node_a, node_b) = cluster
    root = str(tmp_path / "shared-ckpt")  # one folder every node reaches (one machine)
    db = tmp_path / "cluster.db"

    # 1. two jobs, one on each worker node; node A dies once both have checkpointed
    first = expand(sweep_spec(2))
    outcome, errors = {}, []

    def drive():
        try:
            with Store(db) as st:
                outcome["o"] = run_sweep(
                    first, st, backend="ray", retries=3, progress=False, checkpoint_root=root
                )
        except BaseException as err:  # seen by the test, not lost in the thread
            errors.append(err)

    driver = threading.Thread(target=drive, daemon=True)
    driver.start()
    folders = [CheckpointDir(join(root, j.job_id)) for j in first.jobs]
    wait_for("checkpoint of both jobs", lambda: all(f.exists() for f in folders) or errors)
    assert not errors, errors
    c.remove_node(node_a, allow_graceful=False)
    driver.join(HANG_S)
    assert not driver.is_alive(), "the sweep did not finish after a node was lost"
    assert not errors, errors
    assert outcome["o"].ran == 2 and not outcome["o"].failed
    with Store(db) as st:
        jobs = {j["job_id"]: j for j in st.jobs("c")}
    assert len(jobs) == 2 and {j["status"] for j in jobs.values()} == {"done"}
    assert [j["attempts"] for j in jobs.values()] == [1, 1]  # Ray's retry, within one claim
    resumed = [j for j in jobs.values() if "resumed_from" in j["info"]]
    assert len(resumed) == 1, [j["info"] for j in jobs.values()]  # node A's job, and only it
    (moved,) = resumed
    assert 500 <= moved["info"]["resumed_from"] < FIXED["steps"]  # not from step 0
    assert moved["info"]["resumed_from"] % FIXED["checkpoint_every"] == 0
    assert {j["info"]["ray_node"] for j in jobs.values()} == {node_b.node_id}

    # 2. a driver process on the cluster, SIGKILLed mid-job, then the same command again
    (tmp_path / "sweep.toml").write_text(
        'name = "c"\nkind = "mujoco"\nseeds = [0, 1, 2]\n[fixed]\n'
        + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in FIXED.items())
    )
    argv = [
        sys.executable,
        "-m",
        "biris.cli",
        "sweep",
        str(tmp_path / "sweep.toml"),
        "--store",
        str(db),
        "--backend",
        "ray",
        "--address",
        c.address,
        "--checkpoint-root",
        root,
        "--no-progress",
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    third = expand(sweep_spec([0, 1, 2])).jobs[2]
    folder = CheckpointDir(join(root, third.job_id))
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    wait_for("checkpoint of the driver's job", lambda: folder.exists() or proc.poll() is not None)
    assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
    proc.send_signal(signal.SIGKILL)
    proc.wait(HANG_S)
    again = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=HANG_S)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    assert "3 jobs, 2 already done, 1 run now (0 failed)" in again.stdout
    with Store(db) as st:
        jobs = {j["job_id"]: j for j in st.jobs("c")}
        on_cluster = curves(st)
    assert len(jobs) == 3 and {j["status"] for j in jobs.values()} == {"done"}
    assert jobs[third.job_id]["attempts"] == 2  # claimed by each driver
    assert jobs[third.job_id]["info"]["resumed_from"] >= 500
    assert not Path(root).exists() or not any(Path(root).iterdir())  # cleared once recorded

    # 3. the same three jobs run locally, uninterrupted: the same curves, bit for bit
    with Store(tmp_path / "local.db") as st:
        run_sweep(expand(sweep_spec([0, 1, 2])), st, workers=1, progress=False)
        local = curves(st)
    assert len(local) == len(on_cluster) > 0
    assert on_cluster == local
