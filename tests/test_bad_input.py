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
    """Every file under ``root`` with its size and modification time, and every folder.

    A folder's own time is left out: the preflight proves a folder writable by making and
    removing an entry in it, which leaves nothing but that time changed.
    """
    out = {}
    for path in sorted(root.rglob("*")):
        st = path.lstat()
        is_dir = path.is_dir() and not path.is_symlink()
        out[str(path.relative_to(root))] = (
            (True,) if is_dir else (False, st.st_size, st.st_mtime_ns)
        )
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
TABLE1_SWEEP = 'name = "t"\nkind = "minigrid"\n[fixed]\nlr = 1e300\n'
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


# ---- tyro's own argument errors: the same one line, exit status 2 --------------------


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["export", "s.db", "--format", "xml"], "--format must be one of csv, parquet, got 'xml'"),
        (["train", "--algo", "ppo"], "--algo must be one of sac, td3, got 'ppo'"),
        (["table1", "--seeds", "many"], "--seeds takes an integer or None, got 'many'"),
        (["sweep"], "biris sweep needs FILE; see biris sweep --help"),
    ],
    ids=["choice", "literal", "integer", "missing-positional"],
)
def test_unparsable_arguments_exit_2_without_traceback(argv, match, scene, capsys):
    assert_refused(lambda s: argv, match, scene, capsys)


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


# ---- saved files read against a schema; the library's InputError ----


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The policy file and the checkpoint of one tiny run (one seed), to damage."""
    d = tmp_path_factory.mktemp("trained")
    policy, checkpoint = d / "p.msgpack", d / "ck"
    args = ["train", *TINY_TRAIN, "--save-policy", str(policy), "--checkpoint-dir", str(checkpoint)]
    assert main(args) == 0
    return SimpleNamespace(policy=policy, checkpoint=checkpoint / "checkpoint.npz")


@pytest.fixture
def saved_scene(scene, trained):
    scene.trained = trained
    return scene


def _policy(s, header=None, data=None, raw: bytes | None = None) -> str:
    """The trained policy file with ``header(dict)`` and ``data(dict)`` applied to its
    parsed header and its entries (or ``raw`` bytes instead), written into the scene."""
    import json

    from flax import serialization

    path = s.tmp / "p.msgpack"
    if raw is None:
        entries = serialization.msgpack_restore(s.trained.policy.read_bytes())
        head = json.loads(entries["header"])
        if header is not None:
            header(head)
        entries["header"] = json.dumps(head)
        if data is not None:
            data(entries)
        raw = serialization.msgpack_serialize(entries)
    path.write_bytes(raw)
    return str(path)


def _layer(name: str, fn):
    """An edit of the entries: the out layer's array ``name`` replaced by ``fn(array)``."""

    def edit(entries):
        layer = entries["actor"]["params"]["TorchDense_0"]
        layer[name] = fn(layer[name])

    return edit


def _members(s) -> dict[str, bytes]:
    import zipfile

    with zipfile.ZipFile(s.trained.checkpoint) as z:
        return {info.filename: z.read(info) for info in z.infolist()}


def _checkpoint(s, members=None, meta=None, compression=None) -> str:
    """A checkpoint folder in the scene: the trained checkpoint's members with
    ``members(dict)`` applied and ``meta(dict)`` to its parsed JSON header."""
    import io
    import json
    import zipfile

    import numpy as np

    ms = _members(s)
    if meta is not None:
        head = json.loads(np.load(io.BytesIO(ms["meta.npy"])).tobytes().decode())
        meta(head)
        buf = io.BytesIO()
        np.save(buf, np.frombuffer(json.dumps(head).encode(), np.uint8))
        ms["meta.npy"] = buf.getvalue()
    if members is not None:
        members(ms)
    folder = s.tmp / "ck"
    folder.mkdir(exist_ok=True)
    with zipfile.ZipFile(folder / "checkpoint.npz", "w", compression or zipfile.ZIP_STORED) as z:
        for name, blob in ms.items():
            z.writestr(name, blob)
    return str(folder)


def _npy(shape, descr: str = "<f4", payload: bytes = b"\0" * 64) -> bytes:
    """A .npy member whose header declares ``shape`` and that holds ``payload``."""
    import io

    import numpy as np

    buf = io.BytesIO()
    header = {"descr": descr, "fortran_order": False, "shape": tuple(shape)}
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue() + payload


def _object_npy() -> bytes:
    import io

    import numpy as np

    buf = io.BytesIO()
    np.save(buf, np.array([{}], object), allow_pickle=True)
    return buf.getvalue()


def _cfg(**fields):
    return lambda h: h["config"].update(fields)


def _state(edit):
    return lambda m: edit(m["state"])


def _resume(folder: str) -> list[str]:
    return ["train", "--resume", "--checkpoint-dir", folder, "--no-progress"]


def _folder_as_file(s) -> str:
    (s.tmp / "ck" / "checkpoint.npz").mkdir(parents=True)
    return str(s.tmp / "ck")


def _empty_checkpoint(s) -> str:
    (s.tmp / "ck").mkdir()
    (s.tmp / "ck" / "checkpoint.npz").write_bytes(b"")
    return str(s.tmp / "ck")


def _nan(x):
    import numpy as np

    return np.full_like(x, np.nan)


def _f64(x):
    import numpy as np

    return x.astype(np.float64)


# (id, argv built in the scene s, what the one line must say)
SAVED_FILE_CASES = [
    # saved policies: `biris evaluate FILE` refuses each before any episode
    (
        "policy-header-lacks-config",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.pop("config"))],
        "p.msgpack: its header has no 'config'",
    ),
    (
        "policy-file-lacks-actor",
        lambda s: ["evaluate", _policy(s, data=lambda d: d.pop("actor"))],
        "p.msgpack is not a complete biris policy file: it has no 'actor'",
    ),
    (
        "policy-config-unknown-key",
        lambda s: ["evaluate", _policy(s, header=_cfg(colour="red"))],
        "its config has unknown field(s) 'colour'; the allowed fields are algo, replay,",
    ),
    (
        "policy-config-missing-field",
        lambda s: ["evaluate", _policy(s, header=lambda h: h["config"].pop("gamma"))],
        "its config lacks the field(s) 'gamma'",
    ),
    (
        "policy-config-not-an-object",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(config=[1, 2]))],
        "its config must be a JSON object of the config's fields, got list",
    ),
    (
        "policy-hidden-zero",
        lambda s: ["evaluate", _policy(s, header=_cfg(hidden=[0]))],
        "its config: hidden must be one or more integer widths in [1, 65536], got (0,)",
    ),
    (
        "policy-hidden-huge",
        lambda s: ["evaluate", _policy(s, header=_cfg(hidden=[2**40]))],
        "hidden must be one or more integer widths in [1, 65536], got (1099511627776,)",
    ),
    (
        "policy-hidden-not-a-list",
        lambda s: ["evaluate", _policy(s, header=_cfg(hidden="8"))],
        "its config: hidden must be a list of integer widths, got '8'",
    ),
    (
        "policy-steps-a-string",
        lambda s: ["evaluate", _policy(s, header=_cfg(steps="100"))],
        "its config: steps must be an integer, got '100'",
    ),
    (
        "policy-gamma-nan",
        lambda s: ["evaluate", _policy(s, header=_cfg(gamma=float("nan")))],
        "its config: gamma must be in [0, 1], got nan",
    ),
    (
        "policy-five-seeds-one-actor",
        lambda s: [
            "evaluate",
            _policy(s, header=lambda h: (h.update(seeds=[0, 1, 2, 3, 4]), _cfg(seeds=5)(h))),
        ],
        "it holds 1 actor(s) and lists 5 seed(s); it must hold one actor per seed",
    ),
    (
        "policy-seeds-not-the-config's",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(seeds=[0, 1, 2, 3, 4]))],
        "the seeds of its header must list one seed per seed of the config (1), got 5",
    ),
    (
        "policy-seeds-not-integers",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(seeds=["0"]))],
        "the seeds of its header must be a list of integers >= 0, got ['0']",
    ),
    (
        "policy-newer-version",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(version=2))],
        "was written by a newer biris (policy file format version 2); this biris reads version 1",
    ),
    (
        "policy-version-a-string",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(version="1"))],
        "is a policy file of format version '1'; this biris reads version 1",
    ),
    (
        "policy-other-format",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(format="other"))],
        "is not a biris policy file (no 'biris-policy' header)",
    ),
    (
        "policy-header-not-an-object",
        lambda s: ["evaluate", _policy(s, data=lambda d: d.update(header="[1, 2]"))],
        "is not a biris policy file (its header is not a JSON object)",
    ),
    (
        "policy-header-not-json",
        lambda s: ["evaluate", _policy(s, data=lambda d: d.update(header="{oops"))],
        "is not a biris policy file (its header is not a JSON object)",
    ),
    (
        "policy-unknown-header-key",
        lambda s: ["evaluate", _policy(s, header=lambda h: h.update(extra=1))],
        "its header has unknown keys ['extra']; allowed: format, version, config, seeds",
    ),
    (
        "policy-unknown-entry",
        lambda s: ["evaluate", _policy(s, data=lambda d: d.update(code="x"))],
        "has unknown entries ['code']; a policy file holds header, actor",
    ),
    (
        "policy-truncated",
        lambda s: ["evaluate", _policy(s, raw=s.trained.policy.read_bytes()[:500])],
        "p.msgpack is not a biris policy file",
    ),
    (
        "policy-empty-file",
        lambda s: ["evaluate", _policy(s, raw=b"")],
        "p.msgpack is empty (0 bytes), not a biris policy file",
    ),
    (
        "policy-a-checkpoint-instead",
        lambda s: ["evaluate", _policy(s, raw=s.trained.checkpoint.read_bytes())],
        "p.msgpack is not a biris policy file",
    ),
    (
        "policy-a-folder",
        lambda s: ["evaluate", str(s.tmp)],
        "is a folder, not a saved policy file",
    ),
    (
        "policy-float64-weights",
        lambda s: ["evaluate", _policy(s, data=_layer("bias", _f64))],
        "params/TorchDense_0/bias is float64[1, 1], it must be float32[1, 1]",
    ),
    (
        "policy-layer-of-another-width",
        lambda s: ["evaluate", _policy(s, header=_cfg(hidden=[16]))],
        "the actor is not 1 sac actor(s) with hidden [16]: params/MLP_0/TorchDense_0/bias is "
        "float32[1, 8], it must be float32[1, 16]",
    ),
    (
        "policy-actor-of-another-algorithm",
        lambda s: ["evaluate", _policy(s, header=_cfg(algo="td3"))],
        "the actor is not 1 td3 actor(s) with hidden [8]: it holds the arrays",
    ),
    (
        "policy-nan-weights",
        lambda s: ["evaluate", _policy(s, data=_layer("kernel", _nan))],
        "holds NaN or infinite weights (its training diverged)",
    ),
    (
        "policy-on-another-task",
        lambda s: ["evaluate", _policy(s), "--env", "Hopper-v5"],
        "the saved actor does not fit 'Hopper-v5': it takes observations of size 4",
    ),
    # checkpoints: `biris train --resume` refuses each before it trains
    (
        "checkpoint-huge-declared-shape",
        lambda s: _resume(
            _checkpoint(s, members=lambda m: m.update({"a.obs.npy": _npy((1 << 40, 1024))}))
        ),
        "member 'a.obs.npy' declares a float32 array of shape [1099511627776, 1024]",
    ),
    (
        "checkpoint-shape-beyond-its-bytes",
        lambda s: _resume(_checkpoint(s, members=lambda m: m.update({"a.obs.npy": _npy((100,))}))),
        "declares a float32 array of shape [100] (400 bytes), and holds 64 bytes",
    ),
    (
        "checkpoint-object-array",
        lambda s: _resume(_checkpoint(s, members=lambda m: m.update({"a.obs.npy": _object_npy()}))),
        "member 'a.obs.npy' holds Python objects (never read",
    ),
    (
        "checkpoint-compressed-members",
        lambda s: _resume(_checkpoint(s, compression=__import__("zipfile").ZIP_DEFLATED)),
        "is not a stored .npy array",
    ),
    (
        "checkpoint-header-not-bytes",
        lambda s: _resume(_checkpoint(s, members=lambda m: m.update({"meta.npy": _npy((16,))}))),
        "its header is not JSON bytes",
    ),
    (
        "checkpoint-newer-version",
        lambda s: _resume(_checkpoint(s, meta=lambda m: m.update(version=2))),
        "was written by a newer biris (checkpoint format version 2); this biris reads version 1",
    ),
    (
        "checkpoint-header-lacks-state",
        lambda s: _resume(_checkpoint(s, meta=lambda m: m.pop("state"))),
        "is a damaged checkpoint: its header has no 'state'",
    ),
    (
        "checkpoint-lacks-config",
        lambda s: _resume(_checkpoint(s, meta=_state(lambda st: st.pop("config")))),
        "is a damaged checkpoint: it lacks config",
    ),
    (
        "checkpoint-config-unknown-key",
        lambda s: _resume(_checkpoint(s, meta=_state(lambda st: st["config"].update(colour=1)))),
        "its config has unknown field(s) 'colour'; the allowed fields are algo,",
    ),
    (
        "checkpoint-hidden-invalid",
        lambda s: _resume(_checkpoint(s, meta=_state(lambda st: st["config"].update(hidden=[-3])))),
        "its config: hidden must be one or more integer widths in [1, 65536], got (-3,)",
    ),
    (
        "checkpoint-seeds-beyond-its-state",
        lambda s: _resume(_checkpoint(s, meta=_state(lambda st: st["config"].update(seeds=5)))),
        "its config trains 5 seed(s), and its keys holds 1; it must hold one per seed",
    ),
    (
        "checkpoint-step-a-string",
        lambda s: _resume(_checkpoint(s, meta=_state(lambda st: st.update(step="5")))),
        "is a damaged checkpoint: step is a str",
    ),
    (
        "checkpoint-empty-file",
        lambda s: _resume(_empty_checkpoint(s)),
        "checkpoint.npz is empty (0 bytes), not a biris checkpoint",
    ),
    (
        "checkpoint-file-is-a-folder",
        lambda s: _resume(_folder_as_file(s)),
        "checkpoint.npz is a folder, not a checkpoint file",
    ),
]


@pytest.mark.parametrize(
    ("argv", "match"), [c[1:] for c in SAVED_FILE_CASES], ids=[c[0] for c in SAVED_FILE_CASES]
)
def test_saved_files_are_read_against_a_schema(argv, match, saved_scene, capsys):
    assert_refused(argv, match, saved_scene, capsys)


def test_the_trained_files_themselves_load(trained):
    from biris.agents import Trainer, load_policy

    cfg, seeds, _ = load_policy(trained.policy)
    assert (cfg.env, cfg.hidden, seeds) == ("InvertedPendulum-v5", (8,), [0])
    assert Trainer.resume(trained.checkpoint.parent).step == cfg.steps


def test_a_diverged_actor_is_left_out_of_the_evaluation(saved_scene, capsys):
    """A seed whose weights are NaN (it diverged in training) gets NaN, not episodes; the
    others are tested."""
    import numpy as np

    def two_seeds(entries):
        import jax

        entries["actor"] = jax.tree.map(
            lambda x: np.concatenate([x, np.full_like(x, np.nan)]), entries["actor"]
        )

    path = _policy(
        saved_scene,
        header=lambda h: (h.update(seeds=[0, 1]), _cfg(seeds=2)(h)),
        data=two_seeds,
    )
    assert main(["evaluate", path, "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "over all 1 episodes (the 1 seed(s) with NaN weights are not tested)" in out
    assert "| 1    | nan" in out


def _ope():
    from biris import ope

    return ope


def _agents():
    import biris.agents

    return biris.agents


def _data():
    from biris import data

    return data


def _diagnostics():
    from biris import diagnostics

    return diagnostics


def _make_env(env_id):
    from biris.agents.envs import make_env

    return make_env(env_id)


def _episodes(n: int = 2, **fields):
    from biris import data

    ep = {"observations": [[0.0], [1.0]], "actions": [0, 1], "rewards": [1.0, 0.0]}
    return data.from_episodes([{**ep, "behavior_logp": [-0.7, -0.7], **fields}] * n)


def _acre(**kwargs):
    from biris import diagnostics

    args = {
        "policy": lambda o: [[0.0]] * len(o),
        "q_fn": lambda o, a: [0.0] * len(o),
        "states": [[0.0] * 4] * 3,
        "env_fn": "InvertedPendulum-v5",
        "episodes": 2,
    }
    args.update(kwargs)
    return diagnostics.actor_critic_reuse_error(**args)


def _rollout(**kwargs):
    from biris import rollouts

    args = {"policy": lambda o: o, "envs": [_make_env("InvertedPendulum-v5")]}
    args.update(kwargs)
    return rollouts.rollout(gamma=0.9, **args)


def _tiny_config(**fields):
    agents = _agents()
    tiny = dict(env="InvertedPendulum-v5", steps=100, warmup=50, batch_size=16, buffer_size=200)
    return agents.make_config("sac", **{**tiny, "hidden": (8,), **fields})


RAGGED = [[0.0, 0.0], [0.0]]
GRID = [[0.0, 0.0], [0.0, 0.0]]

# (id, a call of a public function with one bad argument, what the InputError must say:
# always the argument's name and what is allowed)
API_CASES = [
    # biris.ope
    (
        "ordinary_is-ragged-list",
        lambda: _ope().ordinary_is(RAGGED, RAGGED, RAGGED),
        "target_logp must be an array of real numbers, got a ragged nested list",
    ),
    (
        "weighted_is-a-string",
        lambda: _ope().weighted_is("abc", GRID, GRID),
        "target_logp must be an array of real numbers, got 'abc'",
    ),
    (
        "ordinary_is-none",
        lambda: _ope().ordinary_is(GRID, None, GRID),
        "behavior_logp must be an array of real numbers, got None",
    ),
    (
        "per_decision_is-string-rewards",
        lambda: _ope().per_decision_is(GRID, GRID, [["a", "b"], ["c", "d"]]),
        "rewards must be an array of real numbers, got strings",
    ),
    (
        "ordinary_is-complex",
        lambda: _ope().ordinary_is([[1j, 0.0], [0.0, 0.0]], GRID, GRID),
        "target_logp must be an array of real numbers, got complex numbers",
    ),
    (
        "weighted_per_decision_is-float-lengths",
        lambda: _ope().weighted_per_decision_is(GRID, GRID, GRID, lengths=[1.5, 2.0]),
        "lengths must be an array of integers, got real numbers",
    ),
    (
        "log_ordinary_is-string-mask",
        lambda: _ope().log_ordinary_is(GRID, GRID, GRID, mask="ab"),
        "mask must be an array of booleans, got 'ab'",
    ),
    (
        "trajectory_log_weights-scalar",
        lambda: _ope().trajectory_log_weights(3, 3),
        "target_logp must have shape (n_trajectories, horizon), got shape ()",
    ),
    (
        "effective_sample_size-ragged",
        lambda: _ope().effective_sample_size([[1.0], [1.0, 2.0]]),
        "log_weights must be an array of real numbers, got a ragged nested list",
    ),
    (
        "weighted_is_from_weights-string-returns",
        lambda: _ope().weighted_is_from_weights([0.0, 1.0], "ab"),
        "returns must be an array of real numbers, got 'ab'",
    ),
    (
        "step_mask-shape-an-int",
        lambda: _ope().step_mask(5),
        "shape must be a pair (n, horizon) of integers >= 0, got 5",
    ),
    (
        "reuse_error-strings",
        lambda: _ope().reuse_error(["a", "b"], [1.0, 2.0]),
        "j_hat must be an array of real numbers, got strings",
    ),
    (
        "reuse_bias-negative-seed",
        lambda: _ope().reuse_bias([1.0, 2.0], [1.0, 2.0], seed=-1),
        "seed must be an integer >= 0, got -1",
    ),
    (
        "relative_reuse_bias-no-resamples",
        lambda: _ope().relative_reuse_bias([1.0, 2.0], [1.0, 2.0], n_resamples=0),
        "n_resamples must be an integer >= 1, got 0",
    ),
    (
        "bootstrap_ci-statistic-a-string",
        lambda: _ope().bootstrap_ci("mean", [1.0, 2.0]),
        "statistic must be a function of the samples, got 'mean'",
    ),
    (
        "bootstrap_ci-unpaired-lengths",
        lambda: _ope().bootstrap_ci(lambda x, y, axis: x.mean(axis), [1.0, 2.0], [1.0]),
        "paired samples must have one length (a run's values together), got lengths [2, 1]",
    ),
    # biris.data
    (
        "from_episodes-an-int",
        lambda: _data().from_episodes(5),
        "episodes must be a list of episodes, each a mapping or an object",
    ),
    (
        "from_episodes-a-string",
        lambda: _data().from_episodes("abc"),
        "episodes must be a list of episodes",
    ),
    (
        "from_episodes-ints-as-episodes",
        lambda: _data().from_episodes([1, 2]),
        "episodes[0] must be a mapping or an object, got 1",
    ),
    (
        "from_episodes-ragged-observations",
        lambda: _episodes(observations=[[0.0], [1.0, 2.0]]),
        "episode 0: observations must be an array of numbers, one entry per step, got a ragged",
    ),
    (
        "from_episodes-string-rewards",
        lambda: _episodes(rewards="ab"),
        "episode 0: rewards must be an array of numbers, one entry per step, got 'ab'",
    ),
    (
        "from_episodes-scalar-actions",
        lambda: _episodes(actions=1),
        "episode 0: actions must be an array of numbers, one entry per step, got a scalar",
    ),
    (
        "from_episodes-key-not-a-string",
        lambda: _data().from_episodes([{}], behavior_logp_key=3),
        "behavior_logp_key must be a str, got 3",
    ),
    (
        "from_buffer-a-string",
        lambda: _data().from_buffer("abc"),
        "buffer must be a biris.buffers ReplayBuffer or PrioritizedReplayBuffer, got str",
    ),
    (
        "from_minari-an-int",
        lambda: _data().from_minari(5),
        "minari",
    ),
    (
        "Episodes.split-fraction-a-string",
        lambda: _episodes(4).split("half"),
        "fraction must be a real number, got 'half'",
    ),
    (
        "Episodes.select-out-of-range",
        lambda: _episodes(2).select([9]),
        "indices must be a 1-D list of episode indices in [0, 2), got [9]",
    ),
    (
        "Episodes.log_prob-not-callable",
        lambda: _episodes(2).log_prob(3),
        "fn must be a callable (observations, actions) -> log-densities, got 3",
    ),
    (
        "RecordBehaviorLogProb-not-an-env",
        lambda: _data().RecordBehaviorLogProb("env", lambda o, a: 0.0),
        "env must be a gymnasium.Env, got str",
    ),
    # biris.diagnostics
    (
        "actor_critic_reuse_error-unknown-env-id",
        lambda: _acre(env_fn="Nope-v9"),
        "env_fn 'Nope-v9' is not a registered Gymnasium task id",
    ),
    (
        "actor_critic_reuse_error-env_fn-an-int",
        lambda: _acre(env_fn=5),
        "env_fn must be a callable returning a test env, or a Gymnasium task id (a str), got 5",
    ),
    (
        "actor_critic_reuse_error-policy-not-callable",
        lambda: _acre(policy=3),
        "policy must be a callable obs -> actions, got 3",
    ),
    (
        "actor_critic_reuse_error-q_fn-none",
        lambda: _acre(q_fn=None),
        "q_fn must be a callable (obs, actions) -> values, got None",
    ),
    (
        "actor_critic_reuse_error-ragged-states",
        lambda: _acre(states=[[1.0], [1.0, 2.0]]),
        "states must be an array of real numbers, got a ragged nested list",
    ),
    (
        "actor_critic_reuse_error-reset_seeds-an-int",
        lambda: _acre(reset_seeds=5),
        "reset_seeds must be a list of one seed per episode (2), got 5",
    ),
    (
        "rollout-envs-an-int",
        lambda: _rollout(envs=5),
        "envs must be a list of environments (Gymnasium API), got int",
    ),
    (
        "rollout-negative-seed",
        lambda: _rollout(seeds=[-1]),
        "each of seeds must be an integer >= 0, got -1",
    ),
    (
        "reuse_error_parts-strings",
        lambda: _diagnostics().reuse_error_parts("a", 1.0, [1.0]),
        "q_buffer must be an array of real numbers, got 'a'",
    ),
    (
        "mean_q-policy-not-callable",
        lambda: _diagnostics().mean_q(3, lambda s, a: s, [[0.0]]),
        "policy must be a callable states -> actions, got 3",
    ),
    # the agents' entry points
    (
        "make_env-an-int",
        lambda: _make_env(5),
        "env must be a registered Gymnasium task id (a str) such as Ant-v5",
    ),
    (
        "make_env-unknown-id",
        lambda: _make_env("Nope-v0"),
        "env must be a registered Gymnasium task id such as Ant-v5",
    ),
    (
        "make_agent-config-a-string",
        lambda: _agents().make_agent("sac", 3, 1),
        "cfg must be a biris.agents.ExperimentConfig",
    ),
    (
        "make_agent-obs_dim-0",
        lambda: _agents().make_agent(_tiny_config(), 0, 1),
        "obs_dim must be an integer >= 1, got 0",
    ),
    (
        "make_agent-hidden-0",
        lambda: _agents().make_agent(_tiny_config(hidden=(0,)), 3, 1),
        "hidden must be one or more integer widths in [1, 65536], got (0,)",
    ),
    (
        "make_config-unknown-field",
        lambda: _agents().make_config("sac", colour="red"),
        "unknown config field(s) 'colour'; the allowed fields are algo, replay,",
    ),
    (
        "make_config-unknown-algo",
        lambda: _agents().make_config("ppo"),
        "algo must be one of 'sac', 'td3', got 'ppo'",
    ),
    (
        "Trainer-config-a-dict",
        lambda: _agents().Trainer({"algo": "sac"}),
        "cfg must be a biris.agents.ExperimentConfig",
    ),
    (
        "Trainer-hidden-huge",
        lambda: _agents().Trainer(_tiny_config(hidden=(10**12,))),
        "hidden must be one or more integer widths in [1, 65536], got (1000000000000,)",
    ),
    (
        "Trainer-hidden-strings",
        lambda: _agents().Trainer(_tiny_config(hidden=("8",))),
        "hidden must be one or more integer widths in [1, 65536], got ('8',)",
    ),
    (
        "Trainer-env-an-int",
        lambda: _agents().Trainer(_tiny_config(env=5)),
        "env must be a Gymnasium task id (a non-empty str), got 5",
    ),
    (
        "Trainer-checkpoint_dir-an-int",
        lambda: _agents().Trainer(_tiny_config(), checkpoint_dir=5),
        "checkpoint_dir must be a folder path or a URI (str or os.PathLike), got int",
    ),
    (
        "Trainer-wrappers-an-int",
        lambda: _agents().Trainer(_tiny_config(), wrappers=5),
        "wrappers must be a sequence of callables env -> env, got 5",
    ),
    (
        "Trainer.resume-an-int",
        lambda: _agents().Trainer.resume(5),
        "checkpoint_dir must be a folder path or a URI (str or os.PathLike), got int",
    ),
    (
        "run_training-config-a-string",
        lambda: _agents().run_training("sac"),
        "cfg must be a biris.agents.ExperimentConfig",
    ),
    (
        "run_training-resume-a-string",
        lambda: _agents().run_training(_tiny_config(), resume="yes"),
        "resume must be True, False or None, got 'yes'",
    ),
    (
        "run_training-progress-an-int",
        lambda: _agents().run_training(_tiny_config(), progress=5),
        "progress must be a callable (fraction, message) or None, got 5",
    ),
    (
        "evaluate_policy-policy-none",
        lambda: _agents().evaluate_policy(None),
        "policy must be a Policy or a saved policy's path, got None",
    ),
    (
        "evaluate_policy-episodes-0",
        lambda: _agents().evaluate_policy("p.msgpack", n_eval_episodes=0),
        "n_eval_episodes must be an integer >= 1, got 0",
    ),
    (
        "evaluate_policy-deterministic-a-string",
        lambda: _agents().evaluate_policy("p.msgpack", deterministic="yes"),
        "deterministic must be True or False, got 'yes'",
    ),
    (
        "load_policy-path-an-int",
        lambda: _agents().load_policy(5),
        "path must be a file path (str or os.PathLike), got 5",
    ),
    (
        "save_policy-path-a-folder",
        lambda: _agents().save_policy(".", _tiny_config(), [0], {}),
        "path must be a file path, '.' is a folder",
    ),
    (
        "save_policy-config-a-string",
        lambda: _agents().save_policy("p.msgpack", "sac", [0], {}),
        "cfg must be a biris.agents.ExperimentConfig",
    ),
    (
        "save_policy-seeds-an-int",
        lambda: _agents().save_policy("p.msgpack", _tiny_config(), 5, {}),
        "seeds must be a list of integers >= 0, got 5",
    ),
    (
        "save_policy-actor-not-the-config's",
        lambda: _agents().save_policy("p.msgpack", _tiny_config(), [0], {"w": [1.0]}),
        "actor: the actor is not 1 sac actor(s) with hidden [8] (its layers are not there)",
    ),
]


@pytest.mark.parametrize(
    ("call", "match"), [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES]
)
def test_the_library_raises_input_error_naming_the_argument(call, match, tmp_path, monkeypatch):
    from biris.errors import InputError

    monkeypatch.chdir(tmp_path)  # a relative path a case names is here; nothing is written
    with pytest.raises(InputError) as info:
        call()
    assert match in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_enough_saved_file_and_api_cases_are_tried():
    ids = [c[0] for c in SAVED_FILE_CASES + API_CASES]
    assert len(SAVED_FILE_CASES) >= 12 and len(API_CASES) >= 25 and len(set(ids)) == len(ids)


# ---- outputs checked before any work, bounds, parse errors ----------------------------


PROC = "/proc/nope"  # a folder no process can make: refused by the preflight's probe
NO_FOLDER = "no folder can be made in '/proc'"
HUGE = "100000000000"  # a count no machine has the memory for
TINY_BUDGET = ["--envs", "InvertedPendulum-v5", *TINY_TRAIN[2:]]
ABLATE_BUDGET = ["--env", "InvertedPendulum-v5", *TINY_TRAIN[2:]]
ROOT_SWEEP = 'name = "r"\nkind = "synthetic"\ncheckpoint_root = "file:///proc/x"\n'
GRID_SWEEP = (  # 10^12 grid points: refused before the grid is walked
    'name = "g"\nkind = "synthetic"\n[grid]\n'
    + "".join(f"{k} = {list(range(1000))}\n" for k in ("mean", "n_metrics", "curve_points"))
    + f"sleep_s = {[i / 10 for i in range(1000)]}\n"
)
EPISODES_SWEEP = (
    'name = "e"\nkind = "mujoco"\n[fixed]\nenv = "InvertedPendulum-v5"\n'
    "eval_episodes = 1_000_000_000\n"
)


def _table1(s, *extra):
    return ["table1", "--quick", *extra, "--out", str(s.tmp / "o")]


def _sweep(s, *extra):
    return ["sweep", str(SMOKE), "--store", _new(s), *extra]


# (id, argv built in the scene s, what the one line must say)
PREFLIGHT_CASES = [
    # train: each output, before any training
    (
        "train-policy-in-proc",
        lambda s: ["train", *TINY_TRAIN, "--save-policy", f"{PROC}/x.msgpack"],
        f"--save-policy: cannot write '{PROC}/x.msgpack': {NO_FOLDER}",
    ),
    (
        "train-store-text-file",
        lambda s: ["train", *TINY_TRAIN, "--store", str(s.file)],
        "is not a biris store",
    ),
    (
        "train-store-damaged",
        lambda s: ["train", *TINY_TRAIN, "--store", _damaged(s)],
        "is damaged",
    ),
    (
        "train-store-in-proc",
        lambda s: ["train", *TINY_TRAIN, "--store", f"{PROC}/s.db"],
        f"--store: cannot write '{PROC}/s.db': {NO_FOLDER}",
    ),
    (
        "train-store-under-a-file",
        lambda s: ["train", *TINY_TRAIN, "--store", str(s.file / "s.db")],
        "is a file, not a folder",
    ),
    (
        "train-checkpoint-dir-in-proc",
        lambda s: ["train", *TINY_TRAIN, "--checkpoint-dir", f"{PROC}/ck"],
        f"--checkpoint-dir: cannot write '{PROC}/ck': {NO_FOLDER}",
    ),
    (
        "train-checkpoint-dir-under-a-file",
        lambda s: ["train", *TINY_TRAIN, "--checkpoint-dir", str(s.file / "ck")],
        "is a file, not a folder",
    ),
    (
        "train-tensorboard-in-proc",
        lambda s: ["train", *TINY_TRAIN, "--tensorboard", f"{PROC}/tb"],
        f"--tensorboard: cannot write '{PROC}/tb': {NO_FOLDER}",
    ),
    (
        "train-tensorboard-under-a-file",
        lambda s: ["train", *TINY_TRAIN, "--tensorboard", str(s.file / "tb")],
        "is a file, not a folder",
    ),
    # the MiniGrid commands: --store and --out
    (
        "table1-store-text-file",
        lambda s: _table1(s, "--store", str(s.file)),
        "is not a biris store",
    ),
    ("table1-store-damaged", lambda s: _table1(s, "--store", _damaged(s)), "is damaged"),
    (
        "table1-out-in-proc",
        lambda s: ["table1", "--quick", "--out", f"{PROC}/o"],
        f"--out: cannot write '{PROC}/o': {NO_FOLDER}",
    ),
    (
        "tradeoff-store-text-file",
        lambda s: ["tradeoff", "--store", str(s.file), "--out", str(s.tmp / "o")],
        "is not a biris store",
    ),
    ("tradeoff-out-in-proc", lambda s: ["tradeoff", "--out", f"{PROC}/o"], NO_FOLDER),
    (
        "grad-steps-store-damaged",
        lambda s: ["grad-steps", "--store", _damaged(s), "--out", str(s.tmp / "o")],
        "is damaged",
    ),
    (
        "grad-steps-store-is-a-folder",
        lambda s: ["grad-steps", "--store", str(s.tmp), "--out", str(s.tmp / "o")],
        "--store must be a file path",
    ),
    ("grad-steps-store-in-proc", lambda s: ["grad-steps", "--store", f"{PROC}/s.db"], NO_FOLDER),
    # table2 and the ablations
    (
        "table2-store-text-file",
        lambda s: ["table2", *TINY_BUDGET, "--store", str(s.file), "--out", str(s.tmp / "t")],
        "is not a biris store",
    ),
    ("table2-out-in-proc", lambda s: ["table2", *TINY_BUDGET, "--out", f"{PROC}/t"], NO_FOLDER),
    (
        "ablate-clip-store-damaged",
        lambda s: ["ablate", "clip", *ABLATE_BUDGET, "--store", _damaged(s)],
        "is damaged",
    ),
    (
        "ablate-alpha-out-in-proc",
        lambda s: ["ablate", "alpha", *ABLATE_BUDGET, "--out", f"{PROC}/a"],
        NO_FOLDER,
    ),
    # theory stability --plot
    (
        "stability-plot-in-proc",
        lambda s: ["theory", "stability", "--plot", f"{PROC}/s.png"],
        NO_FOLDER,
    ),
    (
        "stability-plot-not-png",
        lambda s: ["theory", "stability", "--plot", str(s.tmp / "s.jpg")],
        "--plot must be a path ending in .png",
    ),
    # sweep: --store and the checkpoint root (option or sweep file)
    (
        "sweep-checkpoint-root-uri-in-proc",
        lambda s: _sweep(s, "--checkpoint-root", "file:///proc/x"),
        "--checkpoint-root 'file:///proc/x' cannot be written",
    ),
    (
        "sweep-checkpoint-root-empty",
        lambda s: _sweep(s, "--checkpoint-root", ""),
        "--checkpoint-root must be a folder or a URI (s3://..., file:///...), got ''",
    ),
    (
        "sweep-checkpoint-root-blank",
        lambda s: _sweep(s, "--checkpoint-root", "  "),
        "--checkpoint-root must be a folder or a URI",
    ),
    (
        "sweep-checkpoint-root-is-a-file",
        lambda s: _sweep(s, "--checkpoint-root", str(s.file)),
        "exists and is not a folder",
    ),
    (
        "sweep-checkpoint-root-in-proc",
        lambda s: _sweep(s, "--checkpoint-root", f"{PROC}/ck"),
        f"--checkpoint-root: cannot write '{PROC}/ck': {NO_FOLDER}",
    ),
    (
        "sweep-checkpoint-root-unknown-scheme",
        lambda s: _sweep(s, "--checkpoint-root", "nosuch://x/y"),
        "checkpoint location 'nosuch://x/y'",
    ),
    (
        "sweep-file-checkpoint-root-in-proc",
        lambda s: ["sweep", _toml(s, ROOT_SWEEP), "--store", _new(s)],
        "checkpoint_root 'file:///proc/x' cannot be written",
    ),
    ("sweep-store-in-proc", lambda s: ["sweep", str(SMOKE), "--store", f"{PROC}/s.db"], NO_FOLDER),
    ("sweep-store-damaged", lambda s: ["sweep", str(SMOKE), "--store", _damaged(s)], "is damaged"),
    # the other commands' outputs get the same probe
    ("report-out-in-proc", lambda s: ["report", str(s.store), "--out", f"{PROC}/r"], NO_FOLDER),
    ("export-out-in-proc", lambda s: ["export", str(s.store), "--out", f"{PROC}/e"], NO_FOLDER),
    (
        "import-store-in-proc",
        lambda s: ["import", str(s.export), "--store", f"{PROC}/n.db"],
        NO_FOLDER,
    ),
    # counts that size memory: refused before anything is allocated
    ("sweep-seeds-huge", lambda s: _sweep(s, "--set", f"seeds={HUGE}"), f"seeds {HUGE} needs"),
    (
        "sweep-curve-points-huge",
        lambda s: _sweep(s, "--set", "curve_points=99999999999999999999"),
        "curve_points 99999999999999999999 needs",
    ),
    ("sweep-n-metrics-huge", lambda s: _sweep(s, "--set", f"n_metrics={HUGE}"), "n_metrics"),
    (
        "sweep-grid-too-large",
        lambda s: ["sweep", _toml(s, GRID_SWEEP), "--store", _new(s)],
        "the number of jobs 1000000000000 needs",
    ),
    (
        "sweep-eval-episodes-huge",
        lambda s: ["sweep", _toml(s, EPISODES_SWEEP), "--store", _new(s)],
        "for the simulated tasks",
    ),
    ("table1-seeds-huge", lambda s: ["table1", "--seeds", HUGE], f"seeds {HUGE} needs"),
    ("table1-size-huge", lambda s: ["table1", "--sizes", HUGE], f"m {HUGE} needs"),
    ("tradeoff-seeds-huge", lambda s: ["tradeoff", "--seeds", HUGE], f"seeds {HUGE} needs"),
    ("grad-steps-seeds-huge", lambda s: ["grad-steps", "--seeds", HUGE], f"seeds {HUGE} needs"),
    (
        "table2-seeds-huge",
        lambda s: ["table2", *TINY_BUDGET, "--seeds", HUGE],
        f"seeds {HUGE} needs",
    ),
    (
        "table2-eval-episodes-huge",
        lambda s: ["table2", *TINY_BUDGET, "--eval-episodes", HUGE],
        "for the simulated tasks",
    ),
    (
        "train-seeds-huge",
        lambda s: ["train", *TINY_TRAIN, "--seeds", HUGE],
        "for the simulated tasks",
    ),
    (
        "train-evaluations-huge",
        lambda s: ["train", *TINY_TRAIN, "--steps", HUGE, "--eval-every", "1"],
        "for the evaluation curves",
    ),
    (
        "train-hidden-huge",
        lambda s: ["train", *TINY_TRAIN[:8], *TINY_TRAIN[10:], "--hidden", *["65536"] * 4],
        "for the networks",
    ),
    (
        "train-hidden-too-wide",
        lambda s: ["train", *TINY_TRAIN[:8], *TINY_TRAIN[10:], "--hidden", HUGE, HUGE],
        "hidden must be one or more integer widths in [1, 65536]",
    ),
    (
        "theorem3-buffers-huge",
        lambda s: ["theory", "theorem3", "--buffers", HUGE],
        f"buffers {HUGE} needs",
    ),
    (
        "example-buffer-size-huge",
        lambda s: ["theory", "example", "--buffer-sizes", "10", HUGE],
        f"buffer size {HUGE} needs",
    ),
    # a list option given no value: named, not the grid axis it fills
    ("table1-no-tasks", lambda s: ["table1", "--tasks"], "--tasks needs at least one value"),
    ("table1-no-sizes", lambda s: ["table1", "--sizes"], "--sizes needs at least one value"),
    ("tradeoff-no-tasks", lambda s: ["tradeoff", "--tasks"], "--tasks needs at least one value"),
    ("grad-steps-no-checkpoints", lambda s: ["grad-steps", "--checkpoints"], "--checkpoints needs"),
    ("table2-no-envs", lambda s: ["table2", "--envs"], "--envs needs at least one value"),
    ("ablate-clip-no-betas", lambda s: ["ablate", "clip", "--betas"], "--betas needs at least"),
    ("ablate-alpha-no-alphas", lambda s: ["ablate", "alpha", "--alphas"], "--alphas needs"),
]

# tyro's parse errors: each class, each command at least once
PARSE_CASES = [
    ("parse-no-command", [], "biris needs a command, one of: table1, tradeoff"),
    ("parse-unknown-command", ["trian"], "unknown command 'trian' (did you mean 'train'?)"),
    (
        "parse-unknown-option",
        ["train", "--stpes", "3"],
        "biris train has no option --stpes (did you mean --steps?)",
    ),
    ("parse-bad-integer", ["train", "--steps", "1e3"], "--steps takes an integer, got '1e3'"),
    ("parse-missing-value", ["train", "--steps"], "--steps needs a value: an integer"),
    ("parse-flag-given-a-value", ["train", "--no-progress=3"], "--no-progress takes no value"),
    ("parse-evaluate-missing-file", ["evaluate"], "biris evaluate needs FILE"),
    ("parse-evaluate-bad-episodes", ["evaluate", "p", "--episodes", "x"], "--episodes takes an"),
    ("parse-table1-choice", ["table1", "--init", "jax"], "--init must be one of torch, flax"),
    (
        "parse-table1-bad-size",
        ["table1", "--sizes", "a"],
        "--sizes takes integers or None, got 'a'",
    ),
    ("parse-tradeoff-bad-float", ["tradeoff", "--alphas", "x"], "--alphas takes numbers"),
    ("parse-grad-steps-bad-list", ["grad-steps", "--checkpoints", "1.5"], "--checkpoints takes"),
    ("parse-theory-missing-command", ["theory"], "biris theory needs a command, one of: theorem1"),
    (
        "parse-theory-unknown-command",
        ["theory", "stabilty"],
        "unknown command 'stabilty' of biris theory (did you mean 'stability'?)",
    ),
    ("parse-theory-option-first", ["theory", "--m", "3"], "give one of theorem1, theorem2"),
    ("parse-theorem1", ["theory", "theorem1", "--arm-means", "a"], "--arm-means takes numbers"),
    ("parse-theorem2", ["theory", "theorem2", "--m", "many"], "--m takes an integer, got 'many'"),
    ("parse-theorem3", ["theory", "theorem3", "--eps", "small"], "--eps takes a number"),
    ("parse-example", ["theory", "example", "--seed", "x"], "--seed takes an integer"),
    ("parse-stability", ["theory", "stability", "--M", "x"], "--M takes numbers, got 'x'"),
    ("parse-bound-missing-options", ["bound", "--m", "3"], "biris bound needs --eps1, --eps2"),
    ("parse-bound-bad-float", ["bound", "--m", "3", "--eps1", "x", "--eps2", "1"], "--eps1 takes"),
    ("parse-table2-choice", ["table2", "--biris-space", "x"], "--biris-space must be one of"),
    (
        "parse-ablate-missing-command",
        ["ablate"],
        "biris ablate needs a command, one of: clip, alpha",
    ),
    ("parse-ablate-unknown", ["ablate", "clips"], "(did you mean 'clip'?)"),
    ("parse-ablate-clip", ["ablate", "clip", "--betas", "z"], "--betas takes numbers, got 'z'"),
    ("parse-ablate-alpha", ["ablate", "alpha", "--env"], "--env needs a value: a string"),
    ("parse-sweep-missing-file", ["sweep"], "biris sweep needs FILE; see biris sweep --help"),
    (
        "parse-sweep-choice",
        ["sweep", "x", "--backend", "spark"],
        "--backend must be one of local, ray",
    ),
    ("parse-status-extra", ["status", "a", "b"], "biris status takes no argument 'b' here"),
    ("parse-export-choice", ["export", "s.db", "--format", "xml"], "--format must be one of csv"),
    ("parse-import-missing-source", ["import"], "biris import needs SOURCE"),
    ("parse-report-bad-reps", ["report", "x", "--reps", "many"], "--reps takes an integer"),
]


@pytest.mark.parametrize(
    ("argv", "match"),
    [c[1:] for c in PREFLIGHT_CASES],
    ids=[c[0] for c in PREFLIGHT_CASES],
)
def test_outputs_and_counts_are_refused_before_any_work(argv, match, scene, capsys):
    assert_refused(argv, match, scene, capsys)


@pytest.mark.parametrize(
    ("argv", "match"), [c[1:] for c in PARSE_CASES], ids=[c[0] for c in PARSE_CASES]
)
def test_parse_errors_are_one_line(argv, match, scene, capsys):
    assert_refused(lambda s: argv, match, scene, capsys)


def test_a_parse_error_suggests_only_the_commands_own_options(scene, capsys):
    """`--out` is an option of other commands, not of status: tyro's box suggested it."""
    assert_refused(
        lambda s: ["status", "--outt"], "biris status has no option --outt;", scene, capsys
    )
    assert main(["status", "--outt"]) == 2
    assert "did you mean" not in capsys.readouterr().err


def test_enough_preflight_bound_and_parse_cases():
    ids = [c[0] for c in PREFLIGHT_CASES + PARSE_CASES]
    assert len(ids) >= 35 and len(set(ids)) == len(ids)
    assert not set(ids) & {c[0] for c in CASES}


@pytest.mark.parametrize(
    "case_id",
    ["train-policy-in-proc", "sweep-checkpoint-root-uri-in-proc", "sweep-seeds-huge"],
)
def test_preflight_through_a_real_process(case_id, scene):
    argv, match = next((c[1], c[2]) for c in PREFLIGHT_CASES if c[0] == case_id)
    args = argv(scene)
    before = listing(scene.tmp)
    proc = _cli(args, scene.tmp)
    assert proc.returncode == 2, proc.stderr
    assert match in _one_clean_line(proc.stderr) and proc.stdout == ""
    assert listing(scene.tmp) == before


@pytest.mark.parametrize("case_id", ["parse-unknown-option", "parse-theory-missing-command"])
def test_parse_errors_through_a_real_process(case_id, scene):
    argv, match = next((c[1], c[2]) for c in PARSE_CASES if c[0] == case_id)
    proc = _cli(argv, scene.tmp)
    assert proc.returncode == 2, proc.stderr
    assert match in _one_clean_line(proc.stderr) and proc.stdout == ""


def test_help_is_still_the_full_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage: biris train" in out and "--save-policy" in out


def test_a_bad_save_policy_is_refused_before_the_trainer_is_made(scene, capsys, monkeypatch):
    import biris.agents.driver as driver

    def never(*args, **kwargs):
        raise AssertionError("the trainer was made: the output was checked after the work")

    monkeypatch.setattr(driver, "make_trainer", never)
    monkeypatch.setattr(driver, "train_to_end", never)
    argv = ["train", "--env", "InvertedPendulum-v5", "--save-policy", f"{PROC}/x.msgpack"]
    assert_refused(lambda s: argv, "--save-policy: cannot write", scene, capsys)
    argv = ["train", "--env", "InvertedPendulum-v5", "--store", str(scene.file)]
    assert_refused(lambda s: argv, "is not a biris store", scene, capsys)


def test_a_uri_checkpoint_root_is_probed_and_left_as_it_was(tmp_path):
    from biris._locations import check_root, probe_root

    root = (tmp_path / "a" / "b").as_uri()
    probe_root(check_root(root))
    assert list(tmp_path.iterdir()) == []  # the folders the probe made are gone
    (tmp_path / "c").mkdir()
    probe_root(check_root((tmp_path / "c").as_uri()))
    assert [p.name for p in tmp_path.iterdir()] == ["c"] and not any((tmp_path / "c").iterdir())


def _option_paths(cls) -> set[str]:
    """The options of a command's config that take a path (its positionals aside)."""
    import dataclasses
    import typing

    import tyro

    out = set()
    hints = typing.get_type_hints(cls, include_extras=True)
    for f in dataclasses.fields(cls):
        tp, marks = hints[f.name], []
        while typing.get_origin(tp) is typing.Annotated:
            tp, *more = typing.get_args(tp)
            marks += more
        if any(m is tyro.conf.Positional for m in marks):
            continue
        if dataclasses.is_dataclass(tp):
            out |= _option_paths(tp)
        elif Path in (tp, *typing.get_args(tp)):
            out.add("--" + f.name.replace("_", "-"))
    return out


def test_every_path_option_of_a_command_is_in_its_preflight():
    """Each command that writes lists each of its path options as an output."""
    import dataclasses

    from biris.agents.config import ExperimentConfig
    from biris.cli import mujoco, theory
    from biris.cli.minigrid import (
        GradStepsCommand,
        RemediesCommand,
        Table1Command,
        TradeoffCommand,
    )

    budget = mujoco.Budget()
    commands = [
        mujoco.Train(config=ExperimentConfig()),
        mujoco.Table2(budget=budget),
        mujoco.AblateClip(budget=budget),
        mujoco.AblateAlpha(budget=budget),
        Table1Command(),
        TradeoffCommand(),
        RemediesCommand(),
        GradStepsCommand(),
        theory.StabilityCommand(),
    ]
    for cmd in commands:
        listed = {o.option for o in cmd.outputs()}
        assert listed == _option_paths(type(cmd)), type(cmd).__name__
        assert dataclasses.is_dataclass(cmd)


def test_at_least_150_bad_inputs_are_tried_in_all():
    """Every table of cases together, each case named once."""
    tables = (
        CASES,
        READ_ONLY_CASES,
        STORE_IO_CASES,
        FULL_DISK_CASES,
        SAVED_FILE_CASES,
        API_CASES,
        PREFLIGHT_CASES,
        PARSE_CASES,
    )
    ids = [c[0] for table in tables for c in table]
    assert len(ids) >= 150 and len(set(ids)) == len(ids)
