"""``biris train``, ``biris table2`` and ``biris ablate`` at tiny budgets, and their errors."""

import json

import pytest

from biris.cli import main

TINY = [
    "--steps",
    "120",
    "--warmup",
    "64",
    "--batch-size",
    "32",
    "--hidden",
    "16",
    "16",
    "--buffer-size",
    "500",
    "--eval-every",
    "60",
    "--eval-episodes",
    "2",
    "--no-progress",
]
GRID = ["--workers", "1"]  # tiny runs: one process shares the compiled programs


def test_train_prints_curve_records_the_run_and_saves_the_policy(capsys, tmp_path):
    store, policy = tmp_path / "s.db", tmp_path / "out" / "actor.msgpack"  # a folder to make
    argv = ["train", "--algo", "td3", "--replay", "per", "--biris-alpha", "0.05"]
    argv += [
        "--env",
        "InvertedPendulum-v5",
        "--seeds",
        "2",
        "--store",
        str(store),
        "--save-policy",
        str(policy),
        *TINY,
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "td3+per+biris on InvertedPendulum-v5, seeds 0..1" in text
    assert "reuse error" in text and "Best return" in text
    assert "recorded as sweep train-td3-per-biris-InvertedPendulum-v5" in text
    # the store holds the run as a sweep job would: the report shows it
    assert main(["report", str(store), "--out", str(tmp_path / "r"), "--reps", "50"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert "claims" not in summary  # a user's own task: the paper's claims are not judged
    (sweep,) = summary.values()
    assert sweep["layout"] == "curves" and sweep["counts"]["done"] == 1
    (row,) = sweep["curves"].values()
    assert row["seeds"] == 2 and row["steps"] == 120
    # the saved policy: two actors, tested again
    assert main(["evaluate", str(policy), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "td3+per+biris on InvertedPendulum-v5, 2 episodes per seed" in out and "| 1 " in out


def test_saved_policy_is_refused_when_damaged_or_foreign(tmp_path, capsys):
    bad = tmp_path / "p.msgpack"
    bad.write_bytes(b"\x00not msgpack")
    assert main(["evaluate", str(bad)]) == 2
    assert "not a biris policy file" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "no saved policy" in capsys.readouterr().err


def test_train_resume_from_checkpoint_dir(capsys, tmp_path):
    argv = ["train", "--env", "InvertedPendulum-v5", "--checkpoint-dir", str(tmp_path), *TINY]
    assert main(argv) == 0
    first = capsys.readouterr().out
    assert main(["train", "--resume", "--checkpoint-dir", str(tmp_path), "--no-progress"]) == 0
    assert "sac on InvertedPendulum-v5" in capsys.readouterr().out and first


def _without(base: list[str], args: list[str]) -> list[str]:
    """``base`` less the options ``args`` gives (an option may be given once)."""
    out, drop = [], False
    for token in base:
        if token.startswith("--"):
            drop = token in args
        if not drop:
            out.append(token)
    return out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--biris-alpha", "-1"], "biris_alpha must be in [0, 3.40282e+38]"),
        (["--biris-beta", "0.5"], "biris_beta must be in (-inf, 0]"),
        (["--env", "Nope-v5"], "env must be a registered Gymnasium task id"),
        (["--env", "CartPole-v1"], "Box (continuous) action space"),
        (["--batch-size", "100"], "batch_size must be <= the transitions stored"),
        (["--resume"], "no checkpoint to resume"),
        (["--log-every", "0"], "log_every must be an integer >= 1"),
    ],
)
def test_train_bad_input_is_one_line_and_exit_2(capsys, tmp_path, args, message):
    argv = ["train", *_without(["--env", "InvertedPendulum-v5", *TINY], args), *args]
    if "--resume" in args:
        argv += ["--checkpoint-dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("biris: error: ") and message in err[-1]


def test_train_says_when_its_steps_do_not_exceed_the_warm_up(capsys):
    argv = ["train", "--env", "InvertedPendulum-v5", *TINY, "--warmup", "120"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "biris: warning: --steps 120 does not exceed the warm-up of 120" in err
    assert main(["train", "--env", "InvertedPendulum-v5", *TINY]) == 0
    assert "warning" not in capsys.readouterr().err


def test_default_warm_up_scales_with_the_run():
    from biris.agents import make_config

    def warmup(algo, steps, **kw):
        return make_config(algo, steps=steps, **kw).warmup

    assert warmup("sac", 1_000_000) == 10_000 and warmup("td3", 1_000_000) == 25_000
    assert warmup("sac", 100_000) == 10_000 and warmup("td3", 200_000) == 20_000
    assert warmup("sac", 10_000) == 1_000 and warmup("td3", 20_000) == 2_000
    assert warmup("sac", 1_000) == 256 and warmup("sac", 1_000, batch_size=32) == 100
    assert warmup("td3", 30_000, warmup=5_000) == 5_000  # an explicit one stays


def test_table2_tiny_grid(capsys, tmp_path):
    argv = ["table2", "--envs", "InvertedPendulum-v5", "--seeds", "1", *TINY, *GRID]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    for name in ("SAC", "SAC+PER", "SAC+BIRIS", "TD3", "TD3+PER", "TD3+BIRIS"):
        assert f"| {name} " in text
    rows = (tmp_path / "table2.csv").read_text().splitlines()
    assert len(rows) == 1 + 6
    png = tmp_path / "figures" / "table2_return_mean.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ablations_tiny(capsys, tmp_path):
    base = ["--env", "InvertedPendulum-v5", "--seeds", "1", *TINY, *GRID]
    assert main(["ablate", "clip", "--betas", "-10", *base, "--out", str(tmp_path / "c")]) == 0
    text = capsys.readouterr().out
    assert "Sweep `ablate-clip`" in text and "`--set biris_beta=[-10.0]`" in text
    assert main(["ablate", "alpha", "--alphas", "0.05", *base, "--out", str(tmp_path / "a")]) == 0
    assert "ablate-alpha" in capsys.readouterr().out
    assert main(["ablate", "clip", "--betas", "1.0", *base, "--out", str(tmp_path / "x")]) == 2
    assert "biris_beta must be in" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_ablate_clip_in_pre_tanh_space(capsys, tmp_path):
    argv = [
        "ablate",
        "clip",
        "--betas",
        "-1",
        "--biris-space",
        "pre-tanh",
        "--env",
        "InvertedPendulum-v5",
        "--seeds",
        "1",
        "--out",
        str(tmp_path),
        *TINY,
        *GRID,
    ]
    assert main(argv) == 0
    assert "sac+biris (pre-tanh)" in capsys.readouterr().out
    # a choice tyro checks while parsing: one line naming the choices
    assert main([*argv[:4], "--biris-space", "latent", *argv[6:]]) == 2
    assert "--biris-space must be one of action, pre-tanh, got 'latent'" in capsys.readouterr().err


def test_a_diverged_run_is_printed_recorded_and_exits_1(capsys, tmp_path):
    """A NaN loss (the task's reward turns NaN after 100 steps) stops the run: its
    evaluations before it are printed and recorded, what stopped it is named, and the
    command exits 1 (a result, but not the steps asked for)."""
    store = tmp_path / "s.db"
    nan = [*_without(TINY, ["--steps"]), "--steps", "300", "--env", "BirisTestNaNReward-v0"]
    assert main(["train", *nan, "--store", str(store)]) == 1
    io = capsys.readouterr()
    assert "sac on BirisTestNaNReward-v0, seeds 0..0, 300 steps (seed 0 stopped at step 1" in io.out
    assert "| 60 " in io.out and "(diverged)" in io.out
    assert "Stopped on a NaN or infinite loss" in io.out
    line = "sac on BirisTestNaNReward-v0 diverged: seed 0: critic_loss became nan at step "
    assert f"- {line}" in io.out and f"biris: {line}" in io.err
    assert main(["status", str(store)]) == 0
    status = capsys.readouterr().out
    assert "diverged: train-sac-BirisTestNaNReward-v0: sac seeds [0]: seed 0: critic_loss" in status
