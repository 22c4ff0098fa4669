"""``biris train``, ``biris table2`` and ``biris ablate`` at tiny budgets, and their errors."""

import json

import pytest

from biris.cli import main

TINY = [
    "--steps", "120", "--warmup", "64", "--batch-size", "32", "--hidden", "16", "16",
    "--buffer-size", "500", "--eval-every", "60", "--eval-episodes", "2", "--no-progress",
]  # fmt: skip


def test_train_prints_curve_and_saves_result(capsys, tmp_path):
    out = tmp_path / "run.json"
    argv = ["train", "--algo", "td3", "--replay", "per", "--biris-alpha", "0.05"]
    argv += ["--env", "InvertedPendulum-v5", "--seeds", "2", "--out", str(out), *TINY]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "td3+per+biris on InvertedPendulum-v5, seeds 0..1" in text
    assert "reuse error" in text and "Table 2 figure" in text
    saved = json.loads(out.read_text())
    assert saved["config"]["biris_alpha"] == 0.05 and saved["eval_steps"] == [60, 120]
    assert len(saved["curves"]["return_mean"]) == 2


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
    ],
)
def test_train_bad_input_is_one_line_and_exit_2(capsys, tmp_path, args, message):
    argv = ["train", *_without(["--env", "InvertedPendulum-v5", *TINY], args), *args]
    if "--resume" in args:
        argv += ["--checkpoint-dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("biris: error: ") and message in err[-1]


def test_table2_tiny_grid(capsys, tmp_path):
    argv = ["table2", "--envs", "InvertedPendulum-v5", "--seeds", "1", *TINY]
    png = tmp_path / "fig2.png"
    assert main([*argv, "--out-dir", str(tmp_path), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    for name in ("sac", "sac+per", "sac+biris", "td3", "td3+per", "td3+biris"):
        assert f"| {name} " in text
    assert len(list(tmp_path.glob("*.json"))) == 6
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ablations_tiny(capsys):
    base = ["--env", "InvertedPendulum-v5", "--seeds", "1", *TINY]
    assert main(["ablate", "clip", "--betas", "-10", *base]) == 0
    text = capsys.readouterr().out
    assert "clip ablation" in text and "-10" in text
    assert main(["ablate", "alpha", "--alphas", "0.05", *base]) == 0
    assert "alpha ablation" in capsys.readouterr().out
    assert main(["ablate", "clip", "--betas", "1.0", *base]) == 2
    assert "biris_beta must be in" in capsys.readouterr().err


def test_ablate_clip_in_pre_tanh_space(capsys, tmp_path):
    argv = ["ablate", "clip", "--betas", "-1", "--biris-space", "pre-tanh", "--env",
            "InvertedPendulum-v5", "--seeds", "1", "--out-dir", str(tmp_path), *TINY]  # fmt: skip
    assert main(argv) == 0
    assert "clip in pre-tanh space" in capsys.readouterr().out
    (saved,) = tmp_path.glob("*.json")
    assert json.loads(saved.read_text())["config"]["biris_space"] == "pre-tanh"
    with pytest.raises(SystemExit) as exit_:  # a choice tyro checks while parsing
        main([*argv[:4], "--biris-space", "latent", *argv[6:]])
    assert exit_.value.code == 2 and "pre-tanh" in capsys.readouterr().err


def test_a_diverged_run_is_printed_saved_and_exits_1(capsys, tmp_path):
    """A NaN loss (the task's reward turns NaN after 100 steps) stops the run: its
    evaluations before it are printed and saved, what stopped it is named, and the
    command exits 1 (a result, but not the steps asked for)."""
    out = tmp_path / "run.json"
    nan = [*_without(TINY, ["--steps"]), "--steps", "300", "--env", "BirisTestNaNReward-v0"]
    assert main(["train", *nan, "--out", str(out)]) == 1
    io = capsys.readouterr()
    assert "sac on BirisTestNaNReward-v0, seeds 0..0, 300 steps (seed 0 stopped at step 1" in io.out
    assert "| 60 " in io.out and "(diverged)" in io.out
    assert "Stopped on a NaN or infinite loss" in io.out
    line = "sac on BirisTestNaNReward-v0 diverged: seed 0: critic_loss became nan at step "
    assert f"- {line}" in io.out and f"biris: {line}" in io.err
    saved = json.loads(out.read_text())
    (d,) = saved["diverged"]
    assert (d["seed"], d["loss"], d["seeds"]) == (0, "critic_loss", [0])
    assert 100 < d["step"] < 300 and saved["eval_steps"][-1] == d["last_eval"] < d["step"]
    # a grid command prints every run, marks the diverged ones, and exits 1 as well
    assert main(["ablate", "clip", "--betas", "-1", "--env", "BirisTestNaNReward-v0", *nan]) == 1
    text = capsys.readouterr().out
    assert "(diverged)" in text and "sac+biris on BirisTestNaNReward-v0 diverged" in text
