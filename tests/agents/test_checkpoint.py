"""Checkpoint files: data only (a pickle is refused, never run), damaged or foreign files
give a clear error, writes are atomic, the wall time carries over, and the MuJoCo state
round-trips exactly through the file."""

import io
import json
import pickle
import shutil

import numpy as np
import pytest

from biris.agents import Trainer, checkpoint, make_config, training
from biris.agents import npz_format as ckpt
from biris.agents.checkpoint import CHECKPOINT_FILE
from biris.agents.config import PAPER_TASKS
from biris.agents.envs import make_env, restore, snapshot
from biris.cli import main

# its module fixtures are built once: every test of the file on one xdist worker
pytestmark = pytest.mark.xdist_group("checkpoint")

TINY = dict(
    env="InvertedPendulum-v5",
    steps=240,
    warmup=64,
    batch_size=32,
    hidden=(16, 16),
    buffer_size=500,
    eval_every=120,
    eval_episodes=2,
    reuse_states=50,
    checkpoint_every=75,
)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A folder with the checkpoint of a 2-seed TD3+PER run stopped at step 160."""
    folder = tmp_path_factory.mktemp("saved")
    Trainer(make_config("td3", "per", 0.05, seeds=2, **TINY), checkpoint_dir=folder).run(160)
    return folder


@pytest.fixture
def copy(saved, tmp_path):
    shutil.copytree(saved, tmp_path / "ck")
    return tmp_path / "ck"


class Payload:
    """Unpickling this creates the file ``marker``: the proof that a load ran code."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_pickle_where_the_checkpoint_belongs_is_refused_and_never_run(tmp_path, capsys):
    marker = tmp_path / "ran"
    folder = tmp_path / "ck"
    folder.mkdir()
    data = pickle.dumps({"config": Payload(marker)})
    pickle.loads(data)["config"].close()  # the payload works: loading it creates the marker
    assert marker.exists()
    marker.unlink()
    (folder / CHECKPOINT_FILE).write_bytes(data)
    with pytest.raises(ValueError, match="is not a biris checkpoint .*pickle files are never read"):
        Trainer.resume(folder)
    assert not marker.exists()
    # the same through the command line: one line, exit 2, nothing run
    assert main(["train", "--resume", "--checkpoint-dir", str(folder), "--no-progress"]) == 2
    assert "not a biris checkpoint" in capsys.readouterr().err
    assert not marker.exists()
    # a pickle inside a zip member named like an array is refused by np.load too
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(b"{}", np.uint8), x=np.array([Payload(marker)], object))
    (folder / CHECKPOINT_FILE).write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="damaged checkpoint"):
        Trainer.resume(folder)
    assert not marker.exists()


def test_an_earlier_pickle_checkpoint_is_named_and_not_read(tmp_path):
    (tmp_path / "checkpoint.pkl").write_bytes(pickle.dumps({"step": 1}))
    with pytest.raises(ValueError, match=r"checkpoint.npz does not exist \(checkpoint.pkl"):
        Trainer.resume(tmp_path)


@pytest.mark.parametrize("cut", [0.5, 0.999, 10])
def test_a_truncated_checkpoint_is_a_clear_error(copy, cut):
    path = copy / CHECKPOINT_FILE
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)] if cut < 1 else data[:cut])
    with pytest.raises(ValueError, match="damaged checkpoint|not a biris checkpoint"):
        Trainer.resume(copy)


def test_a_flipped_byte_is_a_clear_error(copy):
    path = copy / CHECKPOINT_FILE
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="damaged checkpoint"):
        Trainer.resume(copy)


def rewrite_meta(path, edit):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays.pop("meta")).decode())
    edit(meta)
    header = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    with open(path, "wb") as f:
        np.savez(f, meta=header, **arrays)


def test_a_checkpoint_of_another_version_is_refused(copy):
    rewrite_meta(copy / CHECKPOINT_FILE, lambda m: m.update(version=0))
    with pytest.raises(ValueError, match="format version 0; this biris reads version 1"):
        Trainer.resume(copy)
    rewrite_meta(copy / CHECKPOINT_FILE, lambda m: m.update(format="other", version=1))
    with pytest.raises(ValueError, match="not a biris checkpoint"):
        Trainer.resume(copy)


def test_a_checkpoint_whose_arrays_do_not_fit_its_config_is_refused(copy):
    def wider(meta):
        meta["state"]["config"]["hidden"] = [8, 8]

    rewrite_meta(copy / CHECKPOINT_FILE, wider)
    with pytest.raises(ValueError, match=r"network state array 0 must be a float32 array"):
        Trainer.resume(copy)


def test_a_checkpoint_missing_an_array_is_refused(copy):
    path = copy / CHECKPOINT_FILE
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "a.obs"}
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(ValueError, match="damaged checkpoint .*'a.obs' is missing"):
        Trainer.resume(copy)


def test_a_huge_declared_shape_is_refused_before_any_allocation(copy, monkeypatch):
    """A member whose .npy header declares 4 PiB is refused from its header: numpy is never
    asked for the array, and reading the file allocates little beyond its own size."""
    import tracemalloc
    import zipfile

    path = copy / CHECKPOINT_FILE
    with zipfile.ZipFile(path) as z:
        members = {info.filename: z.read(info) for info in z.infolist()}
    head = io.BytesIO()
    header = {"descr": "<f4", "fortran_order": False, "shape": (1 << 40, 1024)}
    np.lib.format.write_array_header_1_0(head, header)
    members["a.obs.npy"] = head.getvalue() + b"\0" * 64
    with zipfile.ZipFile(path, "w") as z:
        for name, blob in members.items():
            z.writestr(name, blob)

    def no_allocation(*args, **kwargs):
        raise AssertionError("numpy was asked for an array of a declared shape")

    monkeypatch.setattr(np, "empty", no_allocation)
    monkeypatch.setattr(np.lib.format, "read_array", no_allocation)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"declares a float32 array of shape \[1099511627776"):
            with open(path, "rb") as f:
                ckpt.read(f, str(path))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 * path.stat().st_size + 2**20


def test_a_checkpoint_from_a_newer_biris_says_so(copy):
    rewrite_meta(copy / CHECKPOINT_FILE, lambda m: m.update(version=ckpt.VERSION + 1))
    with pytest.raises(ValueError, match=f"written by a newer biris .*version {ckpt.VERSION + 1}"):
        Trainer.resume(copy)


def test_resume_restores_what_was_saved(saved):
    """Buffers (with their priorities), RNGs and the MuJoCo state come back as saved; the
    bit-for-bit equality of a resumed run is in test_training.py."""
    a = Trainer.resume(saved)
    b = Trainer.resume(saved)
    assert a.step == 150 and a.updates == 150 - 64 + 1 and a.pending is not None
    for x, y in zip(a.buffers, b.buffers):
        np.testing.assert_array_equal(x.tree.sums, y.tree.sums)
        np.testing.assert_array_equal(x.sample(32)[1], y.sample(32)[1])
    assert len(a.buffers[0]) == 150 and a.buffers[0].max_priority > 1.0


def test_writes_are_atomic(copy, monkeypatch):
    """A write that fails half way leaves the previous checkpoint, whole, and no stray file."""
    before = (copy / CHECKPOINT_FILE).read_bytes()
    trainer = Trainer.resume(copy)

    def fail_half_way(f, state):
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint, "write", fail_half_way)  # as CheckpointDir.save calls it
    with pytest.raises(OSError, match="disk full"):
        trainer.save_checkpoint()
    assert (copy / CHECKPOINT_FILE).read_bytes() == before
    assert sorted(p.name for p in copy.iterdir()) == [CHECKPOINT_FILE]


def test_wall_time_is_carried_into_the_checkpoint(tmp_path, monkeypatch):
    """The checkpoint holds the time trained up to it, so a resumed run's wall time and
    steps/s count the steps before the checkpoint too."""
    now = [100.0]

    def clock():
        now[0] += 1.0
        return now[0]

    cfg = make_config("sac", seeds=1, **{**TINY, "steps": 200, "checkpoint_every": 60})
    trainer = Trainer(cfg, checkpoint_dir=tmp_path)
    monkeypatch.setattr(training, "_clock", clock)
    trainer.run(until=130)  # clock: 101 at the start, 102 at step 60, 103 at step 120
    assert trainer.wall_s == 3.0  # and 104 at the end
    resumed = Trainer.resume(tmp_path)
    assert resumed.step == 120 and resumed.wall_s == 2.0
    result = resumed.run()  # 105 at its start, 106 at step 180, 107 at its end
    assert result.wall_s == 4.0 and result.steps_per_s == 200 / 4.0


def roundtrip(state):
    f = io.BytesIO()
    ckpt.write(f, state)
    f.seek(0)
    return ckpt.read(f, "memory")


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_mujoco_state_through_the_file_continues_bit_for_bit(task):
    rng = np.random.default_rng(0)
    a = make_env(task)
    a.reset(seed=1)
    low, high = a.action_space.low, a.action_space.high
    for _ in range(60):
        if any(a.step(rng.uniform(low, high))[2:4]):
            a.reset()
    snap = roundtrip({"env": snapshot(a)})["env"]
    assert all(isinstance(v, np.ndarray) for v in snap["arrays"].values())
    b = make_env(task)
    b.reset(seed=2)  # another state, which restore replaces
    restore(b, snap)
    for _ in range(200):
        action = rng.uniform(low, high)
        ra, rb = a.step(action), b.step(action)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        if ra[2] or ra[3]:
            np.testing.assert_array_equal(a.reset()[0], b.reset()[0])


def test_a_snapshot_of_another_task_is_refused():
    a = make_env("Hopper-v5")
    a.reset(seed=0)
    snap = roundtrip({"env": snapshot(a)})["env"]
    b = make_env("Walker2d-v5")
    b.reset(seed=0)
    with pytest.raises(ValueError, match=r"does not fit Walker2d-v5: MjData\.\w+ is float64"):
        restore(b, snap)
    with pytest.raises(ValueError, match="saved by MuJoCo 0.0"):
        restore(a, {**snap, "mujoco": "0.0"})


def test_pack_refuses_what_json_and_npz_cannot_hold():
    with pytest.raises(TypeError, match="object arrays"):
        ckpt.pack({"x": np.array([None], object)}, {})
    with pytest.raises(TypeError, match="a set cannot go into a checkpoint"):
        ckpt.pack({"x": {1}}, {})
    state = {"n": np.int64(3), "f": [np.float32(0.5), None, "s"], "a": np.arange(3)}
    back = roundtrip(state)
    assert back["n"] == 3 and back["f"] == [0.5, None, "s"]
    np.testing.assert_array_equal(back["a"], np.arange(3))
