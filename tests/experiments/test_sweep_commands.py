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


class _Registered(Exception):
    """Raised in place of running a sweep: the command's sweep, checked, nothing run."""


def _registered(monkeypatch, tmp_path, argv):
    import biris.experiments.runner as runner

    def capture(sweep, store, **kwargs):
        raise _Registered(sweep)

    monkeypatch.setattr(runner, "run_sweep", capture)
    with pytest.raises(_Registered) as caught:
        main([*argv, "--no-progress", "--out", str(tmp_path / "out")])
    return caught.value.args[0]


@pytest.mark.parametrize(
    ("argv", "file"),
    [
        (["table1"], "table1"),
        (["tradeoff"], "tradeoff"),
        (["remedies"], "remedies"),
        (["grad-steps"], "grad_steps"),
        (["table2"], "table2"),
        (["ablate", "clip"], "ablate_clip"),
        (["ablate", "alpha"], "ablate_alpha"),
    ],
)
def test_a_command_at_its_defaults_registers_its_shipped_sweep(monkeypatch, tmp_path, argv, file):
    """Each flag's default is the shipped sweep's value: no override, the file's jobs."""
    from biris.experiments.sweep import load_sweep

    sweep = _registered(monkeypatch, tmp_path, argv)
    shipped = load_sweep(ROOT / "sweeps" / f"{file}.toml")
    assert [j.job_id for j in sweep.jobs] == [j.job_id for j in shipped.jobs]
    assert sweep.spec == shipped.spec and "set" not in sweep.spec


@pytest.mark.parametrize(
    ("argv", "file", "sets"),
    [
        (
            ["table1", "--tasks", "MiniGrid-Empty-5x5-v0", "--first-seed", "3", "--seeds", "2"]
            + ["--lr", "1e-3", "--init", "flax"],
            "table1",
            ['task=["MiniGrid-Empty-5x5-v0"]', "seeds=[3, 4]", "lr=0.001", 'init="flax"'],
        ),
        (
            ["table1", "--quick"],
            "table1",
            [
                'name="table1-quick"',
                'task=["MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0"]',
                "m=[30]",
                "seeds=20",
            ],
        ),
        (
            ["remedies", "--tasks", "MiniGrid-Empty-5x5-v0", "--seeds", "4"]
            + ["--remedies", "ppo-clip:0.2", "split", "--alphas", "0.1"],
            "remedies",
            ['task=["MiniGrid-Empty-5x5-v0"]', "seeds=4", 'remedies=["ppo-clip:0.2", "split"]']
            + ["alphas=[0.1]"],
        ),
        (
            ["grad-steps", "--checkpoints", "100", "20", "20", "--seeds", "2"],
            "grad_steps",
            ["seeds=2", "checkpoints=[20, 100]"],
        ),
        (
            ["table2", "--envs", "Hopper-v5", "--seeds", "2", "--steps", "30000"]
            + ["--warmup", "5000", "--biris-alpha", "0.1", "--biris-space", "pre-tanh"],
            "table2",
            ["seeds=2", "steps=30000", "warmup=5000"]
            + [f"variant{i}.warmup=5000" for i in range(1, 7)]
            + ['env=["Hopper-v5"]', "variant3.biris_alpha=0.1", 'variant3.biris_space="pre-tanh"']
            + ["variant6.biris_alpha=0.1"],
        ),
        (
            ["ablate", "alpha", "--alphas", "0.1", "--env", "Hopper-v5", "--biris-sigma", "0.5"],
            "ablate_alpha",
            ["biris_alpha=[0.1]", 'env="Hopper-v5"', "biris_sigma=0.5"],
        ),
    ],
)
def test_a_command_registers_its_flags_as_the_overrides_given(
    monkeypatch, tmp_path, argv, file, sets
):
    """The flags become ``--set`` overrides of the shipped sweep, stored as they are: the
    sweep is the file loaded with them."""
    from biris.experiments.sweep import load_sweep

    sweep = _registered(monkeypatch, tmp_path, argv)
    assert sweep.spec["set"] == sets
    loaded = load_sweep(ROOT / "sweeps" / f"{file}.toml", sets)
    assert [j.job_id for j in sweep.jobs] == [j.job_id for j in loaded.jobs]
    assert sweep.spec == loaded.spec
