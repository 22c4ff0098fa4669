"""Bad input through the real command line, every subcommand: each is refused with exit
status 2 and one line, ``biris: error: ...``, that names what was wrong and what is
allowed; no traceback; and no file written or changed (the folder the command runs in,
listed before and after). Most run in this process (``biris.cli.main``); a handful run
``python -m biris.cli`` to prove the exit status and the absence of a traceback."""

from __future__ import annotations

import csv
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from biris.cli import main
from biris.experiments.store import Store

# its module fixtures are built once: every test of the file on one xdist worker
pytestmark = pytest.mark.xdist_group("bad-input")

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sweeps" / "smoke.toml"
TINY_TRAIN = [
    "--env",
    "InvertedPendulum-v5",
    "--steps",
    "100",
    "--warmup",
    "50",
    "--batch-size",
    "16",
    "--hidden",
    "8",
    "--buffer-size",
    "200",
    "--no-progress",
]


def listing(root: Path) -> dict[str, tuple]:
    """Every file and folder under ``root`` with its size and modification time."""
    out = {}
    for path in sorted(root.rglob("*")):
        st = path.lstat()
        out[str(path.relative_to(root))] = (path.is_dir(), st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A store of the smoke sweep (6 finished jobs) and its CSV export."""
    d = tmp_path_factory.mktemp("built")
    store = d / "s.db"
    args = [
        "sweep",
        str(SMOKE),
        "--store",
        str(store),
        "--workers",
        "1",
        "--no-progress",
        "--set",
        "sleep_s=0",
    ]
    assert main(args) == 0
    assert main(["export", str(store), "--out", str(d / "export")]) == 0
    return SimpleNamespace(store=store, export=d / "export")


# ---- the scene a case runs in: files it may use, made before the listing ------------


def _toml(s, text: str, name: str = "bad.toml") -> str:
    path = s.tmp / name
    path.write_text(text)
    return str(path)


def _damaged(s) -> str:
    """A copy of the store with pages in the middle overwritten."""
    path = s.tmp / "damaged.db"
    data = bytearray(s.store.read_bytes())
    data[4096 * 2 : 4096 * 2 + 3000] = b"\xab" * 3000
    path.write_bytes(bytes(data))
    return str(path)


def _edit(s, table: str, fn) -> str:
    """The export with ``fn(rows)`` applied to ``table``.csv (rows[0] is the header)."""
    path = s.export / f"{table}.csv"
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    rows = fn(rows)
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return str(s.export)


def _set(row: int, column: str, value: str):
    def fn(rows):
        rows[row][rows[0].index(column)] = value
        return rows

    return fn


def _truncate(s, table: str, n_bytes: int) -> str:
    path = s.export / f"{table}.csv"
    path.write_bytes(path.read_bytes()[:-n_bytes])
    return str(s.export)


def _new(s) -> str:
    return str(s.tmp / "n.db")


def _empty_store(s) -> str:
    path = s.tmp / "empty.db"
    Store(path).close()
    return str(path)


def _old_store(s) -> str:
    path = s.tmp / "old.db"
    shutil.copy(s.store, path)
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value = '0' WHERE key = 'schema_version'")
    db.commit()
    db.close()
    return str(path)


INF_SWEEP = 'name = "b"\nkind = "synthetic"\n[grid]\nmean = [inf]\n'
NAN_SWEEP = 'name = "b"\nkind = "synthetic"\n[fixed]\nmean = nan\n'
TABLE1_SWEEP = 'name = "t"\nkind = "table1"\n[fixed]\nlr = 1e300\n'
MUJOCO_SWEEP = (
    'name = "m"\nkind = "mujoco"\n[fixed]\nenv = "InvertedPendulum-v5"\n'
    "buffer_size = 1_000_000_000_000\n"
)
NAME_SWEEP = 'name = "../../x/pwn"\nkind = "synthetic"\n'
DOT_SWEEP = 'name = ".hidden"\nkind = "synthetic"\n'

# (id, argv built in the scene s, what the one line must say)
CASES = [
    # sweep files, overrides and options: refused before the store is opened or made
    (
        "sweep-inf-parameter",
        lambda s: ["sweep", _toml(s, INF_SWEEP), "--store", _new(s)],
        "mean must be in (-inf, inf), got inf",
    ),
    (
        "sweep-nan-parameter",
        lambda s: ["sweep", _toml(s, NAN_SWEEP), "--store", _new(s)],
        "mean must be in (-inf, inf), got nan",
    ),
    (
        "sweep-set-inf",
        lambda s: ["sweep", str(SMOKE), "--store", _new(s), "--set", "sleep_s=inf"],
        "sleep_s must be in [0, inf), got inf",
    ),
    (
        "sweep-absurd-lr",
        lambda s: ["sweep", _toml(s, TABLE1_SWEEP), "--store", _new(s)],
        "lr must be in [0, 1], got 1e+300",
    ),
    (
        "sweep-huge-buffer",
        lambda s: ["sweep", _toml(s, MUJOCO_SWEEP), "--store", _new(s)],
        "buffer_size 1000000000000 needs",
    ),
    (
        "sweep-name-traversal",
        lambda s: ["sweep", _toml(s, NAME_SWEEP), "--store", _new(s)],
        "the sweep name must be 1 to 100 of the characters A-Z a-z 0-9 . _ -",
    ),
    (
        "sweep-name-leading-dot",
        lambda s: ["sweep", _toml(s, DOT_SWEEP), "--store", _new(s)],
        "not starting with '.'",
    ),
    (
        "sweep-set-name-slash",
        lambda s: ["sweep", str(SMOKE), "--store", _new(s), "--set", "name=a/b"],
        "got 'a/b'",
    ),
    (
        "sweep-workers-0",
        lambda s: ["sweep", str(SMOKE), "--store", _new(s), "--workers", "0"],
        "workers must be >= 1, got 0",
    ),
    (
        "sweep-resources-local",
        lambda s: ["sweep", str(SMOKE), "--store", _new(s), "--gpus-per-job", "0.5"],
        "--cpus-per-job and --gpus-per-job are for --backend ray",
    ),
    (
        "sweep-stop-after-inf",
        lambda s: ["sweep", str(SMOKE), "--store", _new(s), "--stop-after", "inf"],
        "--stop-after must be minutes >= 0",
    ),
    (
        "sweep-store-under-a-file",
        lambda s: ["sweep", str(SMOKE), "--store", str(s.file / "n.db")],
        "is a file",
    ),
    (
        "sweep-store-is-a-folder",
        lambda s: ["sweep", str(SMOKE), "--store", str(s.tmp)],
        "--store must be a file path",
    ),
    (
        "sweep-store-not-a-store",
        lambda s: ["sweep", str(SMOKE), "--store", str(s.file)],
        "is not a biris store",
    ),
    (
        "sweep-dry-run-damaged-store",
        lambda s: ["sweep", str(SMOKE), "--dry-run", "--store", _damaged(s)],
        "is damaged",
    ),
    (
        "sweep-incompatible-store",
        lambda s: ["sweep", str(SMOKE), "--store", _old_store(s)],
        "incompatible version of biris (store schema 0",
    ),
    # status
    ("status-missing-store", lambda s: ["status", str(s.tmp / "none.db")], "does not exist"),
    ("status-not-a-store", lambda s: ["status", str(s.file)], "is not a biris store"),
    ("status-damaged-store", lambda s: ["status", _damaged(s)], "is damaged"),
    ("status-store-is-a-folder", lambda s: ["status", str(s.tmp)], "is a folder, not a store file"),
    (
        "status-forget-unknown",
        lambda s: ["status", str(s.store), "--forget", "smok"],
        "no sweep 'smok' in this store (did you mean 'smoke'?)",
    ),
    # export
    (
        "export-out-is-a-file",
        lambda s: ["export", str(s.store), "--out", str(s.file)],
        "--out must be a folder",
    ),
    (
        "export-out-under-a-file",
        lambda s: ["export", str(s.store), "--out", str(s.file / "e")],
        "is a file",
    ),
    (
        "export-digits-0",
        lambda s: ["export", str(s.store), "--out", str(s.tmp / "e"), "--digits", "0"],
        "digits must be an integer in [1, 17], got 0",
    ),
    (
        "export-damaged-store",
        lambda s: ["export", _damaged(s), "--out", str(s.tmp / "e")],
        "is damaged",
    ),
    # import of a hand-edited or cut export: the file and the row are named, no store left
    (
        "import-bad-json",
        lambda s: ["import", _edit(s, "jobs", _set(1, "params", "{oops")), "--store", _new(s)],
        "jobs.csv, row 2: params is not valid JSON",
    ),
    (
        "import-json-of-wrong-type",
        lambda s: ["import", _edit(s, "jobs", _set(2, "seeds", "5")), "--store", _new(s)],
        "jobs.csv, row 3: seeds must be a JSON list",
    ),
    (
        "import-bad-json-spec",
        lambda s: ["import", _edit(s, "sweeps", _set(1, "spec", "[1,")), "--store", _new(s)],
        "sweeps.csv, row 2: spec is not valid JSON",
    ),
    (
        "import-short-row",
        lambda s: [
            "import",
            _edit(s, "sweep_jobs", lambda r: r[:3] + [r[3][:2]] + r[4:]),
            "--store",
            _new(s),
        ],
        "sweep_jobs.csv, row 4: 2 fields, the header has 3",
    ),
    (
        "import-duplicate-row",
        lambda s: ["import", _edit(s, "jobs", lambda r: r + [r[1]]), "--store", _new(s)],
        "jobs.csv, row 8: a duplicate row",
    ),
    (
        "import-unknown-status",
        lambda s: ["import", _edit(s, "jobs", _set(1, "status", "finished")), "--store", _new(s)],
        "jobs.csv, row 2: status must be one of pending, running, done, failed, got 'finished'",
    ),
    (
        "import-truncated-curves",
        lambda s: ["import", _truncate(s, "curves", 7), "--store", _new(s)],
        "curves.csv: truncated (its last row has no line end)",
    ),
    (
        "import-non-numeric-metric",
        lambda s: ["import", _edit(s, "metrics", _set(1, "m0", "abc")), "--store", _new(s)],
        "metrics.csv, row 2: m0 must be a number, got 'abc'",
    ),
    (
        "import-non-integer-seed",
        lambda s: ["import", _edit(s, "curves", _set(3, "seed", "x")), "--store", _new(s)],
        "curves.csv, row 4: seed must be an integer, got 'x'",
    ),
    (
        "import-sweep-name-traversal",
        lambda s: [
            "import",
            _edit(s, "sweeps", _set(1, "sweep", "../../x/pwn")),
            "--store",
            _new(s),
        ],
        "sweeps.csv, row 2: the sweep name must be",
    ),
    (
        "import-store-exists",
        lambda s: ["import", str(s.export), "--store", str(s.store)],
        "exists; import into a new store file",
    ),
    (
        "import-store-under-a-file",
        lambda s: ["import", str(s.export), "--store", str(s.file / "n.db")],
        "is a file",
    ),
    (
        "import-not-an-export",
        lambda s: ["import", str(s.tmp), "--store", _new(s)],
        "is not a store export: missing",
    ),
    # report
    (
        "report-out-is-a-file",
        lambda s: ["report", str(s.store), "--out", str(s.file)],
        "--out must be a folder",
    ),
    (
        "report-out-under-a-file",
        lambda s: ["report", str(s.store), "--out", str(s.file / "r")],
        "is a file",
    ),
    (
        "report-sweep-name-traversal",
        lambda s: [
            "report",
            _edit(s, "sweeps", _set(1, "sweep", "../../pwn")),
            "--out",
            str(s.tmp / "a" / "b" / "r"),
        ],
        "sweeps.csv, row 2: the sweep name must be",
    ),
    (
        "report-damaged-store",
        lambda s: ["report", _damaged(s), "--out", str(s.tmp / "r")],
        "is damaged",
    ),
    (
        "report-bad-export-row",
        lambda s: ["report", _edit(s, "metrics", _set(2, "m1", "1.5x")), "--out", str(s.tmp / "r")],
        "metrics.csv, row 3: m1 must be a number, got '1.5x'",
    ),
    (
        "report-reps",
        lambda s: ["report", str(s.store), "--out", str(s.tmp / "r"), "--reps", "5"],
        "reps must be an integer >= 10, got 5",
    ),
    (
        "report-missing-source",
        lambda s: ["report", str(s.tmp / "nope"), "--out", str(s.tmp / "r")],
        "is neither a store file nor an export folder",
    ),
    (
        "report-store-without-sweeps",
        lambda s: ["report", _empty_store(s), "--out", str(s.tmp / "r")],
        "the store holds no sweep",
    ),
    # train: every output checked before any training
    (
        "train-policy-under-a-file",
        lambda s: ["train", *TINY_TRAIN, "--save-policy", str(s.file / "p.msgpack")],
        "is a file",
    ),
    (
        "train-policy-is-a-folder",
        lambda s: ["train", *TINY_TRAIN, "--save-policy", str(s.tmp)],
        "--save-policy must be a file path",
    ),
    (
        "train-store-is-a-folder",
        lambda s: ["train", *TINY_TRAIN, "--store", str(s.tmp)],
        "--store must be a file path",
    ),
    (
        "train-checkpoint-dir-is-a-file",
        lambda s: ["train", *TINY_TRAIN, "--checkpoint-dir", str(s.file)],
        "--checkpoint-dir must be a folder",
    ),
    (
        "train-tensorboard-is-a-file",
        lambda s: ["train", *TINY_TRAIN, "--tensorboard", str(s.file)],
        "--tensorboard must be a folder",
    ),
    (
        "train-huge-buffer",
        lambda s: ["train", "--env", "InvertedPendulum-v5", "--buffer-size", "1000000000000"],
        "buffer_size 1000000000000 needs",
    ),
    (
        "train-absurd-lr",
        lambda s: ["train", *TINY_TRAIN, "--actor-lr", "1e300"],
        "actor_lr must be in (0, 1], got 1e+300",
    ),
    (
        "train-inf-alpha",
        lambda s: ["train", *TINY_TRAIN, "--biris-alpha", "inf"],
        "biris_alpha must be in [0, 3.40282e+38], got inf",
    ),
    (
        "train-nan-gamma",
        lambda s: ["train", *TINY_TRAIN, "--gamma", "nan"],
        "gamma must be in [0, 1], got nan",
    ),
    (
        "train-hidden-twice",
        lambda s: ["train", "--hidden", "8", "--hidden", "16"],
        "--hidden is given twice; give its values after one --hidden",
    ),
    (
        "train-resume-without-checkpoint",
        lambda s: ["train", "--resume", "--checkpoint-dir", str(s.tmp)],
        "no checkpoint to resume",
    ),
    # the MiniGrid commands
    (
        "table1-absurd-lr",
        lambda s: ["table1", "--lr", "1e300", "--out", str(s.tmp / "o")],
        "lr must be in [0, 1], got 1e+300",
    ),
    (
        "table1-inf-alpha",
        lambda s: ["table1", "--alpha", "inf", "--out", str(s.tmp / "o")],
        "alpha must be in [0, 3.40282e+38], got inf",
    ),
    (
        "table1-inf-delta",
        lambda s: ["table1", "--delta", "inf", "--out", str(s.tmp / "o")],
        "delta must be in (0, 1), got inf",
    ),
    (
        "table1-quick-with-seeds",
        lambda s: ["table1", "--quick", "--seeds", "3", "--out", str(s.tmp / "o")],
        "drop --seeds or --quick",
    ),
    (
        "table1-quick-with-tasks",
        lambda s: [
            "table1",
            "--quick",
            "--tasks",
            "MiniGrid-Empty-5x5-v0",
            "--out",
            str(s.tmp / "o"),
        ],
        "drop --tasks or --quick",
    ),
    (
        "table1-quick-with-sizes",
        lambda s: ["table1", "--quick", "--sizes", "40", "--out", str(s.tmp / "o")],
        "drop --sizes or --quick",
    ),
    (
        "table1-seeds-0",
        lambda s: ["table1", "--seeds", "0", "--out", str(s.tmp / "o")],
        "seeds must be an integer >= 1",
    ),
    (
        "table1-unknown-task",
        lambda s: ["table1", "--tasks", "MiniGrid-Nope-v0", "--out", str(s.tmp / "o")],
        "Supported task ids",
    ),
    (
        "table1-size-1",
        lambda s: ["table1", "--sizes", "1", "--out", str(s.tmp / "o")],
        "m must be an integer >= 2",
    ),
    (
        "table1-store-is-a-folder",
        lambda s: ["table1", "--quick", "--store", str(s.tmp), "--out", str(s.tmp / "o")],
        "--store must be a file path",
    ),
    (
        "table1-out-is-a-file",
        lambda s: ["table1", "--quick", "--out", str(s.file)],
        "--out must be a folder",
    ),
    (
        "table1-tasks-twice",
        lambda s: [
            "table1",
            "--tasks",
            "MiniGrid-Empty-5x5-v0",
            "--tasks",
            "MiniGrid-Empty-8x8-v0",
        ],
        "--tasks is given twice",
    ),
    (
        "tradeoff-absurd-lrs",
        lambda s: ["tradeoff", "--lrs", "1e300", "--out", str(s.tmp / "o")],
        "lr must be in [0, 1], got 1e+300",
    ),
    (
        "grad-steps-out-under-a-file",
        lambda s: ["grad-steps", "--out", str(s.file / "g")],
        "is a file",
    ),
    # theory and bound
    (
        "stability-plot-under-a-file",
        lambda s: ["theory", "stability", "--plot", str(s.file / "s.png")],
        "is a file",
    ),
    (
        "stability-plot-is-a-folder",
        lambda s: ["theory", "stability", "--plot", str(s.folder_png)],
        "plot must be a file path",
    ),
    (
        "stability-inf-step-size",
        lambda s: ["theory", "stability", "--step-sizes", "inf", "--plot", str(s.tmp / "s.png")],
        "step size must be in (0, inf), got inf",
    ),
    (
        "stability-M-twice",
        lambda s: ["theory", "stability", "--M", "0", "--M", "1"],
        "--M is given twice",
    ),
    (
        "bound-inf-eps1",
        lambda s: ["bound", "--m", "30", "--eps1", "inf", "--eps2", "0.1"],
        "eps1 must be in [0, inf), got inf",
    ),
    # table2 and the ablations: outputs checked before the first run trains
    (
        "table2-out-under-a-file",
        lambda s: [
            "table2",
            "--envs",
            "InvertedPendulum-v5",
            *TINY_TRAIN[2:],
            "--out",
            str(s.file / "t"),
        ],
        "is a file",
    ),
    (
        "table2-out-is-a-file",
        lambda s: [
            "table2",
            "--envs",
            "InvertedPendulum-v5",
            *TINY_TRAIN[2:],
            "--out",
            str(s.file),
        ],
        "--out must be a folder",
    ),
    ("evaluate-damaged-policy", lambda s: ["evaluate", str(s.file)], "not a biris policy file"),
    (
        "ablate-betas-twice",
        lambda s: ["ablate", "clip", "--betas", "-1", "--betas", "-2"],
        "--betas is given twice",
    ),
]


@pytest.fixture
def scene(built, tmp_path, monkeypatch):
    """The folder a case runs in (also its working folder, so that a default output path
    would show in the listing): a regular file, a copy of the store and of its export."""
    monkeypatch.chdir(tmp_path)
    s = SimpleNamespace(
        tmp=tmp_path,
        file=tmp_path / "a-file.txt",
        store=tmp_path / "s.db",
        export=tmp_path / "export",
        folder_png=tmp_path / "d.png",
    )
    s.file.write_text("not a folder, not a store\n")
    shutil.copy(built.store, s.store)
    shutil.copytree(built.export, s.export)
    s.folder_png.mkdir()
    return s


def _one_clean_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("biris: error: ") and "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(("argv", "match"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(argv, match, scene, capsys):
    assert_refused(argv, match, scene, capsys)


def assert_refused(argv, match: str, scene, capsys) -> None:
    """Run the case ``argv`` (built in ``scene``) through ``biris.cli.main``: exit status
    2, one line ``biris: error: ...`` that contains ``match``, no traceback, and the
    scene's folder unchanged."""
    args = argv(scene)  # the scene's files are made here, before the listing
    before = listing(scene.tmp)
    assert main(args) == 2
    line = _one_clean_line(capsys.readouterr().err)
    assert match in line
    assert listing(scene.tmp) == before, "a file was written or changed"


def test_enough_bad_inputs_are_tried():
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == len(CASES)


# ---- tyro's own argument errors: status 2, its message (a framed block), no traceback --


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["export", "s.db", "--format", "xml"], "xml"),
        (["train", "--algo", "ppo"], "ppo"),
        (["table1", "--seeds", "many"], "many"),
        (["sweep"], "file"),
    ],
    ids=["choice", "literal", "integer", "missing-positional"],
)
def test_unparsable_arguments_exit_2_without_traceback(argv, match, scene, capsys):
    before = listing(scene.tmp)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert listing(scene.tmp) == before


# ---- the exit status and the absence of a traceback, through a real process ----------


def _cli(args: list[str], cwd: Path, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run(
        [sys.executable, "-m", "biris.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        **kwargs,
    )


@pytest.mark.parametrize(
    "case_id",
    [
        "sweep-inf-parameter",
        "report-damaged-store",
        "import-bad-json",
        "train-policy-under-a-file",
        "table1-absurd-lr",
        "table1-tasks-twice",
    ],
)
def test_through_a_real_process(case_id, scene):
    argv, match = next((c[1], c[2]) for c in CASES if c[0] == case_id)
    args = argv(scene)
    before = listing(scene.tmp)
    proc = _cli(args, scene.tmp)
    assert proc.returncode == 2, proc.stderr
    assert match in _one_clean_line(proc.stderr) and proc.stdout == ""
    assert listing(scene.tmp) == before


# ---- paths this process may not write: refused up front, read-only stores still read --


def _unprivileged(tmp_path: Path, locked_folder: Path, monkeypatch, capsys):
    """A way to run the command line as a user bound by file permissions: this one; or,
    as root (whom permissions do not bind), the user nobody; or, where nobody cannot run
    this Python, this process with ``os.access`` answering as for a user without write
    permission in ``locked_folder``. Returns run(args, cwd) -> (status, stdout, stderr)."""

    def in_a_process(**kwargs):
        def run(args, cwd):
            proc = _cli(args, cwd, **kwargs)
            return proc.returncode, proc.stdout, proc.stderr

        return run

    if os.geteuid() != 0:
        return in_a_process()
    try:
        import pwd

        nobody = pwd.getpwnam("nobody")
        run = in_a_process(user=nobody.pw_uid, group=nobody.pw_gid)
        if run(["--help"], tmp_path)[0] == 0:
            return run
    except (ImportError, KeyError, OSError):
        pass
    real_access = os.access

    def access(path, mode, *args, **kwargs):
        inside = Path(os.path.abspath(path)).is_relative_to(locked_folder)
        if inside and mode & os.W_OK:
            return False
        return real_access(path, mode, *args, **kwargs)

    monkeypatch.setattr(os, "access", access)

    def run(args, cwd):
        monkeypatch.chdir(cwd)
        status = main(args)
        out = capsys.readouterr()
        return status, out.out, out.err

    return run


@pytest.fixture
def locked(tmp_path):
    """A folder open to all (for nobody), holding a read-only folder and a read-only
    store; permissions restored after the test."""
    base = tmp_path / "open"
    base.mkdir()
    ro = base / "ro"
    ro.mkdir()
    (ro / "inside.txt").write_text("x")
    store = ro / "s.db"
    args = [
        "sweep",
        str(SMOKE),
        "--store",
        str(store),
        "--workers",
        "1",
        "--no-progress",
        "--set",
        "sleep_s=0",
    ]
    assert main(args) == 0
    for p in (tmp_path, base):
        p.chmod(0o777)
    store.chmod(0o444)
    ro.chmod(0o555)
    yield SimpleNamespace(base=base, ro=ro, store=store)
    ro.chmod(0o755)
    store.chmod(0o644)


NO_PERMISSION = "no permission to write in"
READ_ONLY_CASES = [
    (
        "sweep-store-in-read-only-folder",
        lambda L: ["sweep", str(SMOKE), "--store", str(L.ro / "new.db")],
        NO_PERMISSION,
    ),
    (
        "sweep-into-read-only-store",
        lambda L: ["sweep", str(SMOKE), "--store", str(L.store)],
        "is read-only",
    ),
    (
        "status-forget-in-read-only-store",
        lambda L: ["status", str(L.store), "--forget", "smoke"],
        "is read-only",
    ),
    (
        "export-out-in-read-only-folder",
        lambda L: ["export", str(L.store), "--out", str(L.ro / "e")],
        NO_PERMISSION,
    ),
    (
        "import-store-in-read-only-folder",
        lambda L: ["import", str(L.base), "--store", str(L.ro / "n.db")],
        NO_PERMISSION,
    ),
    (
        "report-out-in-read-only-folder",
        lambda L: ["report", str(L.store), "--out", str(L.ro / "r")],
        NO_PERMISSION,
    ),
    (
        "train-policy-in-read-only-folder",
        lambda L: ["train", *TINY_TRAIN, "--save-policy", str(L.ro / "p.msgpack")],
        NO_PERMISSION,
    ),
    (
        "train-checkpoint-dir-in-read-only-folder",
        lambda L: ["train", *TINY_TRAIN, "--checkpoint-dir", str(L.ro / "ck")],
        NO_PERMISSION,
    ),
    (
        "stability-plot-in-read-only-folder",
        lambda L: ["theory", "stability", "--plot", str(L.ro / "s.png")],
        NO_PERMISSION,
    ),
    ("table1-out-in-read-only-folder", lambda L: ["table1", "--out", str(L.ro)], NO_PERMISSION),
]


def test_unwritable_paths_are_refused_and_read_only_stores_read(
    locked, tmp_path, monkeypatch, capsys
):
    run = _unprivileged(tmp_path, locked.ro, monkeypatch, capsys)
    before = listing(locked.base)
    for case_id, argv, match in READ_ONLY_CASES:
        status, out, err = run(argv(locked), locked.base)
        assert status == 2, (case_id, err)
        assert match in _one_clean_line(err), case_id
    # a store on read-only media is read as it is: status and export work
    status, out, err = run(["status", str(locked.store)], locked.base)
    assert status == 0, err
    assert "| smoke | synthetic | plain" in out
    assert listing(locked.base) == before  # no -wal or -shm file beside the store either
    status, out, err = run(
        ["export", str(locked.store), "--out", str(locked.base / "e")], locked.base
    )
    assert status == 0, err
    assert (locked.base / "e" / "jobs.csv").is_file()


def test_enough_unwritable_paths_are_tried():
    assert len(READ_ONLY_CASES) >= 10


# ---- what was silently wrong, now right ---------------------------------------------


def test_store_paths_with_uri_characters_reopen(tmp_path, capsys):
    """'#', '?' and '%' in a store's path: the sweep runs, the store reopens, no stray file."""
    folder = tmp_path / "a#b?c%d"
    store = folder / "s#1?x%20.db"
    args = [
        "sweep",
        str(SMOKE),
        "--store",
        str(store),
        "--workers",
        "1",
        "--no-progress",
        "--set",
        "sleep_s=0",
    ]
    assert main(args) == 0
    assert main(["status", str(store)]) == 0
    assert "| smoke | synthetic | plain" in capsys.readouterr().out
    assert main(args) == 0
    assert "6 already done" in capsys.readouterr().out
    assert sorted(p.name for p in folder.iterdir()) == ["s#1?x%20.db"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a#b?c%d"]


def test_a_failed_report_leaves_no_folder_and_a_damaged_store_no_wal(built, tmp_path, capsys):
    damaged = tmp_path / "d.db"
    data = bytearray(built.store.read_bytes())
    data[4096 * 2 : 4096 * 2 + 3000] = b"\xab" * 3000
    damaged.write_bytes(bytes(data))
    assert main(["report", str(damaged), "--out", str(tmp_path / "x" / "y" / "report")]) == 2
    assert "is damaged" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.db"]


def test_figure_names_come_from_a_safe_slug():
    """A sweep name that reached a store some other way (not through a sweep file or an
    import, which refuse it) still names figures inside the report's folder only."""
    from biris.experiments.sweep import file_slug

    assert file_slug("table2-200k") == "table2-200k"  # a valid name is its own slug
    slugs = {file_slug(n) for n in ("../../x/pwn", "..%2Fx", ".hidden", "a b", "a_b", "")}
    assert len(slugs) == 6  # distinct names keep distinct files
    for slug in slugs:
        assert slug and not slug.startswith(".") and all(c.isalnum() or c in "._-" for c in slug)


# ---- atomic import and export, store integrity, text files ----------------------------


def _drop_last(rows):
    return rows[:-1]


def _manifest(s, fn) -> str:
    """The export with ``fn(manifest)`` applied to its manifest.json (a dict)."""
    import json

    path = s.export / "manifest.json"
    path.write_text(json.dumps(fn(json.loads(path.read_text()))))
    return str(s.export)


def _without(s, name: str) -> str:
    (s.export / name).unlink()
    return str(s.export)


def _replace_bytes(s, name: str, old: bytes, new: bytes) -> str:
    path = s.export / name
    data = path.read_bytes()
    assert old in data
    path.write_bytes(data.replace(old, new, 1))
    return str(s.export)


def _broken(s, *sql: str) -> str:
    """A copy of the store with ``sql`` applied (its CHECK constraints off): what a store
    damaged, or edited outside biris, holds."""
    path = s.tmp / "broken.db"
    shutil.copy(s.store, path)
    db = sqlite3.connect(path)
    db.execute("PRAGMA ignore_check_constraints = 1")
    for statement in sql:
        db.execute(statement)
    db.commit()
    db.close()
    return str(path)


def _zero(s) -> str:
    path = s.tmp / "zero.db"
    path.write_bytes(b"")
    return str(path)


def _legacy_dangling(s) -> str:
    """An export of an earlier biris (no manifest) whose jobs.csv lost a row."""
    _without(s, "manifest.json")
    return _edit(s, "jobs", _drop_last)


STRING_METRIC = "UPDATE metrics SET value = 'abc' WHERE rowid = 1"
DANGLING_METRICS = "DELETE FROM jobs WHERE job_id = (SELECT MIN(job_id) FROM jobs)"
LOST_METRIC = "DELETE FROM metrics WHERE rowid = 1"
UNKNOWN_STATUS = "UPDATE jobs SET status = 'finished' WHERE rowid = 1"
BAD_PARAMS = "UPDATE jobs SET params = '{oops' WHERE rowid = 2"
DANGLING_SWEEP_JOB = "INSERT INTO sweep_jobs VALUES ('smoke', 'no-such-job', 99)"
NOT_A_NUMBER = "metric rows whose value is not a number (or seed not an integer): 1"
MANIFEST_DIFFERS = "not the file manifest.json lists (its sha256 differs)"
PARTIAL = "rows where manifest.json lists"


def _rows_of(table: str, n: int) -> str:
    return f"{table}.csv: {n - 1} rows where manifest.json lists {n}"


# (id, argv built in the scene s, what the one line must say)
STORE_IO_CASES = [
    # an export whose files are not those its manifest lists: each file named
    *(
        (
            f"import-partial-{table}",
            lambda s, t=table: ["import", _edit(s, t, _drop_last), "--store", _new(s)],
            _rows_of(table, n),
        )
        for table, n in (
            ("jobs", 6),
            ("sweep_jobs", 6),
            ("sweeps", 1),
            ("metrics", 12),
            ("curves", 240),
        )
    ),
    *(
        (
            f"import-mixed-{table}",
            lambda s, t=table, c=column, v=value: [
                "import",
                _edit(s, t, _set(1, c, v)),
                "--store",
                _new(s),
            ],
            f"{table}.csv: {MANIFEST_DIFFERS}",
        )
        for table, column, value in (
            ("jobs", "label", "relabelled"),
            ("sweep_jobs", "position", "99"),
            ("sweeps", "kind", "synthetic2"),
            ("metrics", "m0", "0.125"),
            ("curves", "value", "0.125"),
        )
    ),
    (
        "report-partial-metrics",
        lambda s: ["report", _edit(s, "metrics", _drop_last), "--out", str(s.tmp / "r")],
        _rows_of("metrics", 12),
    ),
    (
        "report-mixed-curves",
        lambda s: [
            "report",
            _edit(s, "curves", _set(2, "value", "7.5")),
            "--out",
            str(s.tmp / "r"),
        ],
        f"curves.csv: {MANIFEST_DIFFERS}",
    ),
    (
        "import-refused-into-a-new-folder",
        lambda s: [
            "import",
            _edit(s, "jobs", _set(1, "params", "{oops")),
            "--store",
            str(s.tmp / "x" / "y" / "n.db"),
        ],
        "jobs.csv, row 2: params is not valid JSON",
    ),
    (
        "import-export-missing-a-file",
        lambda s: ["import", _without(s, "curves.csv"), "--store", _new(s)],
        "is not a store export: missing curves.csv",
    ),
    (
        "import-legacy-export-dangling-rows",
        lambda s: ["import", _legacy_dangling(s), "--store", _new(s)],
        "is damaged: metric rows of no job: 6",
    ),
    # the manifest itself
    (
        "import-manifest-not-json",
        lambda s: [
            "import",
            _replace_bytes(s, "manifest.json", b"{", b"{{"),
            "--store",
            _new(s),
        ],
        "manifest.json: not valid JSON",
    ),
    (
        "import-manifest-newer",
        lambda s: ["import", _manifest(s, lambda m: m | {"biris_export": 9}), "--store", _new(s)],
        "written by a newer biris (export format 9, this version reads 1)",
    ),
    (
        "import-manifest-lacks-a-file",
        lambda s: [
            "import",
            _manifest(
                s, lambda m: m | {"files": {k: v for k, v in m["files"].items() if k != "jobs.csv"}}
            ),
            "--store",
            _new(s),
        ],
        "not the files of a CSV export",
    ),
    (
        "import-manifest-bad-entry",
        lambda s: [
            "import",
            _manifest(s, lambda m: m | {"files": m["files"] | {"sweeps.csv": {"rows": -1}}}),
            "--store",
            _new(s),
        ],
        "the entry of sweeps.csv must hold rows (an integer >= 0) and sha256",
    ),
    (
        "report-manifest-of-parquet",
        lambda s: [
            "report",
            _manifest(s, lambda m: m | {"format": "parquet"}),
            "--out",
            str(s.tmp / "r"),
        ],
        "is a Parquet export; import and report read CSV exports",
    ),
    # text that is not UTF-8
    (
        "import-export-not-utf8",
        lambda s: [
            "import",
            _replace_bytes(s, "jobs.csv", b"synthetic", b"synth\xfftic"),
            "--store",
            _new(s),
        ],
        "jobs.csv: not UTF-8 text (byte 0xff on line 2)",
    ),
    (
        "report-export-not-utf8",
        lambda s: [
            "report",
            _replace_bytes(s, "sweeps.csv", b"smoke", b"sm\xe9ke"),
            "--out",
            str(s.tmp / "r"),
        ],
        "sweeps.csv: not UTF-8 text",
    ),
    (
        "sweep-file-not-utf8",
        lambda s: ["sweep", str(_latin1(s)), "--store", _new(s)],
        "is not UTF-8 text (byte 0xe9 on line 2); a sweep file is TOML, which is UTF-8",
    ),
    # files that are not what they should be
    (
        "sweep-file-is-a-folder",
        lambda s: ["sweep", str(s.folder_png)],
        "is a folder, not a sweep file",
    ),
    ("status-zero-byte-store", lambda s: ["status", _zero(s)], "is an empty file (0 bytes)"),
    (
        "sweep-zero-byte-store",
        lambda s: ["sweep", str(SMOKE), "--store", _zero(s)],
        "is an empty file (0 bytes), not a biris store",
    ),
    (
        "report-zero-byte-store",
        lambda s: ["report", _zero(s), "--out", str(s.tmp / "r")],
        "is an empty file (0 bytes)",
    ),
    (
        "export-zero-byte-store",
        lambda s: ["export", _zero(s), "--out", str(s.tmp / "e")],
        "is an empty file (0 bytes)",
    ),
    (
        "sweep-unknown-shipped-name",
        lambda s: ["sweep", "tabel2", "--store", _new(s)],
        "no shipped sweep 'tabel2' (did you mean 'table2'?); shipped: ablate_alpha,",
    ),
    (
        "sweep-shipped-name-escapes",
        lambda s: ["sweep", "reduced/../../x", "--store", _new(s)],
        "no shipped sweep 'reduced/../../x'; shipped: ",
    ),
    (
        "export-into-a-folder-of-other-files",
        lambda s: ["export", str(s.store), "--out", str(s.tmp)],
        "holds files that are not an export's (a-file.txt, d.png, export, s.db)",
    ),
    # a store that the one integrity check calls damaged: refused by every command
    ("status-string-metric", lambda s: ["status", _broken(s, STRING_METRIC)], NOT_A_NUMBER),
    (
        "report-string-metric",
        lambda s: ["report", _broken(s, STRING_METRIC), "--out", str(s.tmp / "r")],
        NOT_A_NUMBER,
    ),
    (
        "export-string-metric",
        lambda s: ["export", _broken(s, STRING_METRIC), "--out", str(s.tmp / "e")],
        NOT_A_NUMBER,
    ),
    (
        "sweep-string-metric",
        lambda s: ["sweep", str(SMOKE), "--store", _broken(s, STRING_METRIC)],
        NOT_A_NUMBER,
    ),
    (
        "sweep-dry-run-string-metric",
        lambda s: ["sweep", str(SMOKE), "--dry-run", "--store", _broken(s, STRING_METRIC)],
        NOT_A_NUMBER,
    ),
    (
        "status-dangling-rows",
        lambda s: ["status", _broken(s, DANGLING_METRICS)],
        "is damaged: metric rows of no job: 6",
    ),
    (
        "sweep-dangling-rows",
        lambda s: ["sweep", str(SMOKE), "--store", _broken(s, DANGLING_METRICS)],
        "curve rows of no job: 40",
    ),
    (
        "sweep-done-job-lost-a-metric",
        lambda s: ["sweep", str(SMOKE), "--store", _broken(s, LOST_METRIC)],
        "done jobs without all their results: 1",
    ),
    (
        "report-done-job-lost-a-metric",
        lambda s: ["report", _broken(s, LOST_METRIC), "--out", str(s.tmp / "r")],
        "metric rows, 40 of 40 curve rows",
    ),
    (
        "status-unknown-status",
        lambda s: ["status", _broken(s, UNKNOWN_STATUS)],
        "SQLite's integrity check: CHECK constraint failed in jobs",
    ),
    (
        "export-bad-json",
        lambda s: ["export", _broken(s, BAD_PARAMS), "--out", str(s.tmp / "e")],
        "JSON cells that do not parse as they should: 1",
    ),
    (
        "sweep-dangling-sweep-job",
        lambda s: ["sweep", str(SMOKE), "--store", _broken(s, DANGLING_SWEEP_JOB)],
        "sweep_jobs rows of no job or no sweep: 1 (first: smoke no-such-job)",
    ),
    (
        "sweep-damaged-pages",
        lambda s: ["sweep", str(SMOKE), "--store", _damaged(s)],
        "is damaged",
    ),
]


def _latin1(s) -> Path:
    path = s.tmp / "latin1.toml"
    path.write_bytes('name = "x"\nkind = "synthetic"  # café\n'.encode("latin-1"))
    return path


@pytest.mark.parametrize(
    ("argv", "match"), [c[1:] for c in STORE_IO_CASES], ids=[c[0] for c in STORE_IO_CASES]
)
def test_store_io_bad_input_is_refused(argv, match, scene, capsys):
    assert_refused(argv, match, scene, capsys)


def test_enough_store_io_cases_are_tried():
    ids = [c[0] for c in STORE_IO_CASES]
    assert len(ids) >= 30 and len(set(ids)) == len(ids)
    assert not set(ids) & {c[0] for c in CASES}


@pytest.fixture
def full_disk(monkeypatch):
    """Every new SQLite connection held at its file's size (``max_page_count``): a write
    that grows the file fails with SQLITE_FULL, "database or disk is full", as on a full
    disk."""
    real = sqlite3.connect

    def connect(*args, **kwargs):
        db = real(*args, **kwargs)
        db.execute("PRAGMA max_page_count = 1")  # never below the file's size: its size
        return db

    monkeypatch.setattr(sqlite3, "connect", connect)
    return monkeypatch


def _enospc(*args, **kwargs):
    raise OSError(28, "No space left on device")


FULL_DISK_CASES = [
    (
        "import-disk-full",
        lambda s: ["import", str(s.export), "--store", _new(s)],
        "cannot import into",
    ),
    (
        "sweep-new-store-disk-full",
        lambda s: ["sweep", str(SMOKE), "--store", str(s.tmp / "new" / "n.db")],
        "cannot make the store",
    ),
]


@pytest.mark.parametrize(
    ("argv", "match"), [c[1:] for c in FULL_DISK_CASES], ids=[c[0] for c in FULL_DISK_CASES]
)
def test_a_full_disk_is_said_and_nothing_is_left(argv, match, scene, full_disk, capsys):
    assert_refused(argv, match + f" {argv(scene)[-1]!r}: the disk is full", scene, capsys)


def test_an_export_on_a_full_disk_leaves_nothing(scene, monkeypatch, capsys):
    monkeypatch.setattr("biris.experiments.export._write_table", _enospc)
    out = str(scene.tmp / "a" / "e")
    argv = ["export", str(scene.store), "--out", out]
    assert_refused(
        lambda s: argv, f"cannot write the export {out!r}: the disk is full", scene, capsys
    )


def test_a_sweep_on_a_full_disk_says_so_and_the_store_stays_whole(scene, full_disk, capsys):
    """Not "cannot rollback - no transaction is active": the disk is full, and the store
    keeps every finished job."""
    args = ["sweep", str(SMOKE), "--store", str(scene.store), "--workers", "1", "--no-progress"]
    assert main([*args, "--set", "name=more", "n_metrics=50", "sleep_s=0"]) == 2
    line = _one_clean_line(capsys.readouterr().err)
    assert "the disk is full (SQLite: database or disk is full); the store is intact" in line
    full_disk.undo()
    with Store(scene.store, create=False) as st:
        st.check()
        assert st.counts("smoke") == {"pending": 0, "running": 0, "done": 6, "failed": 0}
