"""--checkpoint-root: MuJoCo jobs checkpoint under ROOT/<job_id> (a folder or a pyarrow or
fsspec URI) and resume from there; bad roots are refused before any work."""

import uuid

import numpy as np
import pytest

from biris._locations import check_root, join
from biris.agents import Trainer
from biris.agents.checkpoint import CHECKPOINT_FILE, CheckpointDir
from biris.agents.kind import MujocoKind
from biris.cli import main
from biris.experiments import Store, expand, run_sweep

# its module fixtures are built once: every test of the file on one xdist worker
pytestmark = pytest.mark.xdist_group("checkpoint-root")

FIXED = {
    "env": "InvertedPendulum-v5",
    "algo": "td3",
    "replay": "per",
    "steps": 300,
    "warmup": 64,
    "batch_size": 32,
    "hidden": [16, 16],
    "buffer_size": 500,
    "eval_every": 150,
    "eval_episodes": 2,
    "reuse_states": 50,
    "checkpoint_every": 100,
}


def mujoco_sweep(**top):
    return expand({"name": "m", "kind": "mujoco", "seeds": 1, "fixed": FIXED, **top})


def curves(st):
    return {(j, v, s, n, t): x for j, v, s, n, t, x in st.rows("curves")}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    with Store(tmp_path_factory.mktemp("u") / "u.db") as st:
        run_sweep(mujoco_sweep(), st, workers=1, progress=False)
        return curves(st)


def interrupt(sweep, root, step=200):
    """The checkpoint a run of the sweep's job killed after ``step`` left under root."""
    (job,) = sweep.jobs
    cfg = MujocoKind().config(job.params, job.seeds)
    Trainer(cfg, checkpoint_dir=join(root, job.job_id)).run(until=step + 50)
    assert CheckpointDir(join(root, job.job_id)).exists()
    return job


def resume_and_check(sweep, store_path, root, uninterrupted, **kwargs):
    job = interrupt(sweep, root)
    with Store(store_path) as st:
        out = run_sweep(sweep, st, workers=1, progress=False, **kwargs)
        assert out.ran == 1 and not out.failed
        (row,) = st.jobs("m")
        assert row["info"]["resumed_from"] == 200  # from the checkpoint, not from step 0
        assert curves(st) == uninterrupted  # bit for bit
    assert not CheckpointDir(join(root, job.job_id)).exists()  # cleared once recorded


def test_a_local_root_given_to_run_sweep(tmp_path, uninterrupted):
    root = str(tmp_path / "shared" / "ckpt")
    resume_and_check(mujoco_sweep(), tmp_path / "s.db", root, uninterrupted, checkpoint_root=root)
    assert not (tmp_path / "s.db.checkpoints").exists()  # not the default folder


def test_a_file_uri_from_the_sweep_file(tmp_path, uninterrupted):
    root = (tmp_path / "ck").as_uri()  # file:///...
    sweep = mujoco_sweep(checkpoint_root=root)
    assert sweep.checkpoint_root == root and "checkpoint_root" not in sweep.jobs[0].params
    resume_and_check(sweep, tmp_path / "s.db", root, uninterrupted)


def test_an_in_memory_fsspec_filesystem(tmp_path, uninterrupted):
    pytest.importorskip("fsspec")
    root = f"memory://biris-test-{uuid.uuid4().hex}/ckpt"
    resume_and_check(mujoco_sweep(), tmp_path / "s.db", root, uninterrupted, checkpoint_root=root)


def test_the_default_stays_beside_the_store(tmp_path, uninterrupted):
    root = str(tmp_path / "s.db") + ".checkpoints"
    resume_and_check(mujoco_sweep(), tmp_path / "s.db", root, uninterrupted)


def test_a_uri_checkpoint_is_written_atomically_and_resumes(monkeypatch):
    """Only the finished checkpoint is ever visible under its name: the temporary object is
    gone after the move, and a failed write leaves the previous checkpoint whole."""
    fsspec = pytest.importorskip("fsspec")
    root = f"memory://biris-test-{uuid.uuid4().hex}/run"
    sweep = mujoco_sweep()
    (job,) = sweep.jobs
    trainer = Trainer(MujocoKind().config(job.params, job.seeds), checkpoint_dir=root)
    trainer.run(until=150)
    fs, path = fsspec.core.url_to_fs(root)
    assert [p.rsplit("/", 1)[-1] for p in fs.ls(path, detail=False)] == [CHECKPOINT_FILE]
    before = fs.cat(f"{path}/{CHECKPOINT_FILE}")
    from biris.agents import checkpoint

    def fail(f, state):
        f.write(b"PK\x03\x04 part of a checkpoint")
        raise OSError("connection lost")

    monkeypatch.setattr(checkpoint, "write", fail)
    with pytest.raises(OSError, match="connection lost"):
        trainer.save_checkpoint()
    monkeypatch.undo()
    assert fs.cat(f"{path}/{CHECKPOINT_FILE}") == before
    assert [p.rsplit("/", 1)[-1] for p in fs.ls(path, detail=False)] == [CHECKPOINT_FILE]
    resumed = Trainer.resume(root)
    assert resumed.step == 100
    np.testing.assert_array_equal(resumed.obs, Trainer.resume(root).obs)


def test_join_keeps_a_query_at_the_end():
    assert join("s3://bucket/ck?region=eu-west-1", "abc") == "s3://bucket/ck/abc?region=eu-west-1"
    assert join("gs://b/ck/", "abc") == "gs://b/ck/abc"


@pytest.mark.parametrize(
    ("root", "message"),
    [
        ("nosuchscheme://x/y", "checkpoint location 'nosuchscheme://x/y'"),
        ("FILE", "exists and is not a folder"),
    ],
)
def test_a_bad_root_is_refused_before_any_work(tmp_path, capsys, root, message):
    (tmp_path / "FILE").write_text("")
    (tmp_path / "sweep.toml").write_text(
        'name = "m"\nkind = "synthetic"\n[fixed]\ncurve_points = 1\n'
    )
    root = str(tmp_path / root) if root == "FILE" else root
    with pytest.raises(ValueError, match=message):
        check_root(root)
    store = tmp_path / "s.db"
    argv = ["sweep", str(tmp_path / "sweep.toml"), "--store", str(store), "--no-progress"]
    assert main([*argv, "--checkpoint-root", root]) == 2
    assert message.split("'")[0] in capsys.readouterr().err
    assert not store.exists()


def test_bad_run_settings_in_a_sweep_file():
    with pytest.raises(ValueError, match="checkpoint_root must be a folder or a URI"):
        mujoco_sweep(checkpoint_root=3)
    with pytest.raises(ValueError, match=r"gpus_per_job must be a fraction in \(0, 1\]"):
        mujoco_sweep(gpus_per_job=1.5)
    with pytest.raises(ValueError, match=r"cpus_per_job must be in \(0, inf\)"):
        mujoco_sweep(cpus_per_job=0)
    with pytest.raises(ValueError, match="cpus_per_job must be a real number"):
        mujoco_sweep(cpus_per_job="two")
