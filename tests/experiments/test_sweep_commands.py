"""``biris sweep``, ``biris status`` and ``biris export`` through the command line."""

from pathlib import Path

import pytest

from biris.cli import main
from biris.experiments.store import Store

ROOT = Path(__file__).resolve().parents[2]


def test_sweep_status_export(tmp_path, capsys):
    store = tmp_path / "s.db"
    smoke = str(ROOT / "sweeps" / "smoke.toml")
    assert main(["sweep", smoke, "--store", str(store), "--dry-run"]) == 0
    assert "smoke (synthetic): 6 jobs" in capsys.readouterr().out and not store.exists()
    args = ["sweep", smoke, "--store", str(store), "--workers", "1", "--set", "sleep_s=0"]
    assert main(args + ["--stop-after", "0"]) == 0  # no job starts: all stay pending
    assert "0 run now (0 failed)" in (out := capsys.readouterr().out) and "6 not started" in out
    assert main(args + ["--stop-after", "-1"]) == 2
    assert "--stop-after must be minutes >= 0, got -1" in capsys.readouterr().err
    assert main(args) == 0
    assert "6 run now (0 failed)" in capsys.readouterr().out
    assert main(args) == 0
    assert "6 already done, 0 run now" in capsys.readouterr().out
    assert main(["sweep", smoke, "--store", str(store), "--dry-run", "--set", "sleep_s=0"]) == 0
    assert capsys.readouterr().out.count("| done ") == 6
    assert main(["status", str(store)]) == 0
    assert "| smoke | synthetic | plain  | 0       | 0       | 6    | 0      |" in (
        capsys.readouterr().out
    )
    assert main(["export", str(store), "--out", str(tmp_path / "e")]) == 0
    assert sorted(p.name for p in (tmp_path / "e").iterdir()) == [
        "curves.csv",
        "jobs.csv",
        "manifest.json",
        "metrics.csv",
        "sweep_jobs.csv",
        "sweeps.csv",
    ]
    # a new machine: import the export, and the sweep has nothing left to run
    new = tmp_path / "new.db"
    assert main(["import", str(tmp_path / "e"), "--store", str(new)]) == 0
    assert "imported 6 jobs" in capsys.readouterr().out
    assert main(["sweep", smoke, "--store", str(new), "--workers", "1", "--set", "sleep_s=0"]) == 0
    assert "6 already done, 0 run now" in capsys.readouterr().out
    assert main(["import", str(tmp_path / "e"), "--store", str(new)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["import", str(tmp_path), "--store", str(tmp_path / "x.db")]) == 2
    assert "not a store export" in capsys.readouterr().err and not (tmp_path / "x.db").exists()
    # a superseded sweep is forgotten, then its jobs pruned
    assert main(["status", str(new), "--forget", "smok"]) == 2
    assert "no sweep 'smok'" in capsys.readouterr().err
    assert main(["status", str(new), "--forget", "smoke", "--prune"]) == 0
    out = capsys.readouterr().out
    assert "forgot sweep smoke" in out and "pruned 6 jobs" in out


def test_failed_jobs_exit_1_with_their_error(tmp_path, capsys):
    """Failed jobs are a result (printed, status 1), not bad input (status 2)."""
    store = tmp_path / "f.db"
    smoke = str(ROOT / "sweeps" / "smoke.toml")
    args = [
        "sweep",
        smoke,
        "--store",
        str(store),
        "--workers",
        "1",
        "--set",
        "fail=true",
        "--no-progress",
    ]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "6 failed" in out and "synthetic failure" in out and "re-run to retry" in out
    assert main(["status", str(store)]) == 0
    assert capsys.readouterr().out.count("failed: smoke") == 6


def test_bad_sweeps_write_nothing(tmp_path, capsys):
    store = tmp_path / "never.db"
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\nkind = "synthetic"\n[fixed]\nsleep = 1\n')
    assert main(["sweep", str(bad), "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter" in err and "did you mean 'sleep_s'" in err
    assert main(["sweep", str(tmp_path / "missing.toml"), "--store", str(store)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["status", str(store)]) == 2
    assert not store.exists()


def test_repeated_set_adds_up_and_the_store_holds_them_all(tmp_path, capsys):
    """--set a=1 --set b=2 applies both (it kept only the last): the form the sweep files'
    headers and docs/results.md show."""
    store, smoke = tmp_path / "s.db", str(ROOT / "sweeps" / "smoke.toml")
    args = [
        "sweep",
        smoke,
        "--store",
        str(store),
        "--workers",
        "1",
        "--no-progress",
        "--set",
        "sleep_s=0",
        "--set",
        "seeds=2",
        "--set",
        "name=smoke-two",
        "n_metrics=1",
    ]
    assert main(args) == 0
    assert "sweep smoke-two: 3 jobs" in capsys.readouterr().out  # 2 seeds in groups of 2
    with Store(store, create=False) as st:
        (sw,) = st.sweeps()
        assert sw["sweep"] == "smoke-two"
        assert sw["spec"]["set"] == ["sleep_s=0", "seeds=2", "name=smoke-two", "n_metrics=1"]
        assert {j["params"]["n_metrics"] for j in st.jobs()} == {1}
    assert main(["status", str(store), "--forget", "smoke-two", "--forget", "smoke-two"]) == 2
    assert "no sweep 'smoke-two'" in capsys.readouterr().err  # both forgets ran: the second


def test_a_kind_named_as_code_is_said_to_run_that_code(tmp_path, capsys):
    """A 'module:Class' kind imports its module (running its code) to check the sweep,
    also under --dry-run: by design, and said in the help and the dry run's output."""
    file = tmp_path / "own.toml"
    file.write_text('name = "own"\nkind = "biris.experiments.kinds:SyntheticKind"\n')
    assert main(["sweep", str(file), "--store", str(tmp_path / "s.db"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "note: kind 'biris.experiments.kinds:SyntheticKind' is code: checking this sweep " in out
    assert "imported 'biris.experiments.kinds', which ran that module" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["own.toml"]
    assert main(["sweep", str(ROOT / "sweeps" / "smoke.toml"), "--dry-run"]) == 0
    assert "note: kind" not in capsys.readouterr().out  # a built-in kind runs no such code
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    assert "runs that module's code, also under --dry-run" in " ".join(
        capsys.readouterr().out.split()
    )
