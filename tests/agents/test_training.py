"""The training loop through the public API: every combination, determinism, seeds batched,
checkpoint/resume, non-finite losses and bad input."""

import time

import jax
import numpy as np
import pytest

from biris.agents import NonFiniteLossError, Trainer, all_combinations, make_config, train
from biris.agents.checkpoint import CHECKPOINT_FILE
from biris.diagnostics import SCALARS, ReuseErrorSignWarning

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
)


def params_equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("cfg", all_combinations(**TINY), ids=lambda c: c.name)
def test_every_combination_trains_and_evaluates(cfg):
    trainer = Trainer(cfg)
    init_actor = jax.device_get(trainer.state.actor)
    result = trainer.run()
    assert result.eval_steps == [120, 240]
    for name, curve in result.curves.items():
        assert curve.shape == (1, 2) and np.isfinite(curve).all(), name
    np.testing.assert_allclose(
        result.curves["reuse_error"], result.curves["q_buffer"] - result.curves["mc_return"]
    )
    assert trainer.updates == 240 - 64 + 1
    assert not params_equal(init_actor, jax.device_get(trainer.state.actor))
    m = trainer.last_metrics
    assert ("biris_penalty" in m) == (cfg.biris_alpha > 0)
    if cfg.replay == "per":  # priorities came from TD errors, not just the initial max
        p = trainer.buffers[0].tree[np.arange(len(trainer.buffers[0]))]
        assert len(np.unique(p)) > 100
    mean, std = result.table2_figure()
    assert mean == result.curves["return_mean"].mean(0).max() and std >= 0


def test_same_seed_repeats_exactly_and_different_seeds_differ():
    cfg = make_config("sac", "per", 0.05, **TINY)
    a, b = Trainer(cfg), Trainer(cfg)
    ra, rb = a.run(), b.run()
    for k in ra.curves:
        np.testing.assert_array_equal(ra.curves[k], rb.curves[k])
    assert params_equal(jax.device_get(a.state), jax.device_get(b.state))
    rc = train(make_config("sac", "per", 0.05, **{**TINY, "seed": 1}))
    assert not np.array_equal(ra.curves["q_buffer"], rc.curves["q_buffer"])


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_seed_alone_equals_seed_in_a_batch(algo):
    """Equal up to float rounding: XLA orders some reductions differently for a vmapped axis
    of 1 and of 2 (ULP-level differences, which training amplifies over many steps)."""
    short = {**TINY, "steps": 120, "eval_every": 60}
    batched = Trainer(make_config(algo, "per", 0.05, **{**short, "seeds": 2}))
    alone = Trainer(make_config(algo, "per", 0.05, **{**short, "seed": 1}))
    rb, ra = batched.run(), alone.run()
    assert rb.seeds == [0, 1] and ra.seeds == [1]
    for k in ra.curves:
        np.testing.assert_allclose(rb.curves[k][1], ra.curves[k][0], rtol=1e-4, atol=1e-4)
    # the two seeds of the batch differ from each other (keys are not shared under vmap)
    assert not np.array_equal(rb.curves["q_buffer"][0], rb.curves["q_buffer"][1])
    actor_b = jax.tree.map(lambda x: x[1], jax.device_get(batched.state.actor))
    actor_a = jax.tree.map(lambda x: x[0], jax.device_get(alone.state.actor))
    for x, y in zip(jax.tree.leaves(actor_b), jax.tree.leaves(actor_a)):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-6)


def test_resume_gives_the_uninterrupted_result(tmp_path):
    cfg = make_config("td3", "per", 0.05, **{**TINY, "seeds": 2, "checkpoint_every": 75})
    full = Trainer(cfg)
    r_full = full.run()
    killed = Trainer(cfg, checkpoint_dir=tmp_path)
    killed.run(until=160)  # "killed" at step 160: the last checkpoint is at step 150
    resumed = Trainer.resume(tmp_path)
    assert resumed.step == 150
    r_res = resumed.run()
    assert r_res.eval_steps == r_full.eval_steps
    for k in r_full.curves:
        np.testing.assert_array_equal(r_full.curves[k], r_res.curves[k])
    assert params_equal(jax.device_get(full.state), jax.device_get(resumed.state))
    assert (tmp_path / CHECKPOINT_FILE).is_file()


def test_non_finite_loss_names_seed_and_step(tmp_path):
    cfg = make_config(
        "sac", **{**TINY, "env": "BirisTestNaNReward-v0", "checkpoint_every": 50, "eval_every": 50}
    )
    trainer = Trainer(cfg, checkpoint_dir=tmp_path)
    with pytest.raises(
        NonFiniteLossError, match=r"seed 0: critic_loss became nan at step \d+"
    ) as err:
        trainer.run()
    assert trainer.step > 100
    assert (tmp_path / CHECKPOINT_FILE).is_file()  # the last good checkpoint stays
    e = err.value
    assert (e.seed, e.loss, e.step, e.update) == (0, "critic_loss", trainer.step, trainer.updates)
    assert np.isnan(e.value)
    # the trainer keeps what it had done: the evaluations before the NaN, and its time
    result = trainer.result()
    assert result.eval_steps and max(result.eval_steps) < e.step
    assert np.isfinite(result.curves["return_mean"]).all() and result.wall_s > 0


def test_a_seed_whose_loss_turns_nan_stops_alone_and_the_others_train_on(tmp_path):
    """In a batch of seeds a NaN loss stops its own seed (no env steps, priorities or
    evaluations after it) and the others train to the end as they would alone."""
    short = {**TINY, "env": "BirisTestNaNRewardSeed1-v0", "eval_every": 60}
    cfg = make_config("sac", "per", **{**short, "seeds": 2})
    trainer = Trainer(cfg, checkpoint_dir=tmp_path)
    result = trainer.run()  # no raise: seed 0 is still training
    (d,) = result.diverged
    assert (d["seed"], d["seeds"], d["loss"]) == (1, [1], "critic_loss") and 100 < d["step"]
    assert list(trainer.stopped) == [False, True] and result.eval_steps == [60, 120, 180, 240]
    r = result.curves["return_mean"]
    reached = [t <= d["last_eval"] for t in result.eval_steps]
    assert np.isfinite(r[0]).all() and list(np.isfinite(r[1])) == reached and any(reached)
    alone = train(make_config("sac", "per", **short))
    for k in alone.curves:
        np.testing.assert_allclose(result.curves[k][0], alone.curves[k][0], rtol=1e-3, atol=1e-3)
    # a checkpoint keeps the stop
    resumed = Trainer.resume(tmp_path)
    assert list(resumed.stopped) == [False, True] and resumed.diverged == result.diverged


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"algo": "ppo"}, "algo must be one of"),
        ({"replay": "rank"}, "replay must be one of"),
        ({"biris_alpha": -0.1}, r"biris_alpha must be in \[0, 3.40282e\+38\]"),
        ({"biris_beta": 0.5}, r"biris_beta must be in \(-inf, 0\]"),
        ({"biris_sigma": 0.0}, r"biris_sigma must be in \(0, inf\)"),
        ({"biris_space": "latent"}, "biris_space must be one of 'action', 'pre-tanh'"),
        ({"batch_size": 65}, "batch_size must be <= the transitions stored when learning"),
        ({"env": "NoSuchTask-v5"}, "env must be a registered Gymnasium task id"),
        ({"env": "CartPole-v1"}, "must have a Box"),
        ({"seeds": 0}, "seeds must be an integer >= 1"),
        ({"gamma": float("nan")}, r"gamma must be in \[0, 1\], got nan"),
        ({"tau": float("inf")}, r"tau must be in \(0, 1\], got inf"),
        ({"entropy_coef": float("inf")}, r"entropy_coef must be in \[0, inf\), got inf"),
        ({"actor_lr": 1e300}, r"actor_lr must be in \(0, 1\], got 1e\+300"),
        ({"biris_alpha": 1e39}, r"biris_alpha must be in \[0, 3.40282e\+38\], got 1e\+39"),
        ({"buffer_size": 10**12}, r"buffer_size 1000000000000 needs [0-9.]+ GiB for the replay"),
    ],
)
def test_bad_input_fails_before_training(fields, message):
    with pytest.raises(ValueError, match=message):
        Trainer(make_config(**{"algo": "sac", **TINY, **fields}))


def read_scalars(folder):
    """Every (tag, step, value) of the TensorBoard event files in ``folder`` (TFRecords)."""
    import struct

    from tensorboardX.proto.event_pb2 import Event

    out = []
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        pos = 0
        while pos < len(data):
            (n,) = struct.unpack("<Q", data[pos : pos + 8])
            event = Event.FromString(data[pos + 12 : pos + 12 + n])
            pos += 12 + n + 4
            for v in event.summary.value:
                out.append((v.tag, event.step, v.simple_value))
    return out


def test_tensorboard_scalars_per_seed(tmp_path):
    pytest.importorskip("tensorboardX")
    cfg = make_config("sac", "uniform", 0.05, seeds=2, **TINY)
    result = Trainer(cfg, tensorboard_dir=tmp_path).run()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed_0", "seed_1"]
    for k, seed in enumerate(result.seeds):
        scalars = read_scalars(tmp_path / f"seed_{seed}")
        ret = [(s, v) for t, s, v in scalars if t == "eval/return_mean"]
        assert ret == [
            (120, pytest.approx(result.curves["return_mean"][k, 0])),
            (240, pytest.approx(result.curves["return_mean"][k, 1])),
        ]
        tags = {t for t, _, _ in scalars}
        assert (
            set(SCALARS)
            | {
                "eval/return_mean",
                "eval/return_std",
                "train/critic_loss",
                "train/actor_loss",
                "perf/steps_per_s",
            }
            <= tags
        )
        assert not {t for t in tags if t.startswith("eval/") and "return" not in t}
        at = {t: [v for tag, _, v in scalars if tag == t] for t in SCALARS}
        np.testing.assert_allclose(at["reuse/error"], result.curves["reuse_error"][k], rtol=1e-5)
        for lo, err, hi in zip(at["reuse/ci_low"], at["reuse/error"], at["reuse/ci_high"]):
            assert lo <= err + 1e-4 and err <= hi + 1e-4 and lo < hi


def test_progress_eta_follows_the_learning_phase(monkeypatch):
    """The ETA goes by the rate of the last 30 s of learning steps, not the run's average:
    a fast warm-up must not promise an ETA the learning phase cannot keep. The steps/s
    shown is the one the trainer gives (the run's, as in the final figure)."""
    import io

    from biris import _progress

    clock = [0.0]
    monkeypatch.setattr(_progress.time, "perf_counter", lambda: clock[0])
    out = io.StringIO()
    progress = _progress.RunProgress(100_000, warmup=60_000, stream=out)
    step = 0
    for rate in [1000] * 60 + [100] * 60:  # one call a second: warm-up, then learning
        clock[0] += 1.0
        step += rate
        progress(step, 123.0)
    assert out.getvalue() == ""  # off a terminal: only evaluations print
    progress.evaluated(step, 123.0, "12.5")
    last = out.getvalue()
    assert "| 123 steps/s |" in last, last
    assert f"ETA {time.strftime('%H:%M:%S', time.gmtime((100_000 - step) / 100))}" in last
    assert last.endswith("| last eval 12.5\n") and "\r" not in last


def test_eta_and_steps_per_s_as_pure_functions():
    import math

    from biris._progress import eta_s, phase, steps_per_s, window_rate

    assert steps_per_s(600, 2.0) == 300.0 and steps_per_s(0, 0.0) == 0.0
    assert math.isnan(window_rate([])) and math.isnan(window_rate([(1.0, 5)]))
    assert math.isnan(window_rate([(1.0, 5), (1.0, 9)]))  # no time between
    assert window_rate([(0.0, 100), (1.0, 150), (4.0, 400)]) == 75.0
    assert phase(99, 100) == "warm-up" and phase(100, 100) == "learning"
    learning = [(10.0, 200), (20.0, 1200)]  # 100 steps/s
    assert eta_s(10_000, 1200, 100, learning) == 88.0
    assert math.isnan(eta_s(10_000, 50, 100, [(0.0, 10), (1.0, 50)]))  # learning to come
    assert eta_s(100, 50, 100, [(0.0, 10), (1.0, 50)]) == 1.25  # a run of warm-up only
    assert math.isnan(eta_s(10_000, 200, 100, learning[:1]))  # one sample: not yet
    assert eta_s(10_000, 10_000, 100, learning) == 0.0


def test_progress_first_frame_shows_no_eta_from_the_setup(monkeypatch):
    """The first frame comes after the setup and the first compile: its ETA is unknown,
    not the steps left over one step's rate (hours)."""
    import io

    from biris import _progress

    clock = [0.0]
    monkeypatch.setattr(_progress.time, "perf_counter", lambda: clock[0])
    out = io.StringIO()
    progress = _progress.RunProgress(10_000, warmup=0, stream=out)
    clock[0] += 30.0  # building the envs and compiling the first step
    progress(1, 1 / 30)
    assert progress.status(1, 1 / 30) == "0 steps/s | ETA ? | last eval -"
    for step in range(2, 12):
        clock[0] += 1.0
        progress(step, 1.0)
    progress.evaluated(11, 0.4, "1.0")
    assert "ETA 02:46:29" in out.getvalue()  # (10_000 - 11) / 1 step/s, the timed rate
    assert "| 0 steps/s |" in out.getvalue()  # the figure given: the run's


def test_progress_off_a_terminal_is_one_plain_line_per_evaluation(capsys):
    cfg = make_config("sac", "uniform", 0.0, **TINY)
    result = Trainer(cfg, progress=True).run()
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    assert [line.split(" | ")[0] for line in lines] == ["step 120/240", "step 240/240"], lines
    assert all("steps/s | ETA " in line and "| last eval " in line for line in lines)
    # the steps/s shown is the run's figure: at the last step, the final one
    shown = float(lines[-1].split(" | ")[1].split()[0])
    assert shown == pytest.approx(result.steps_per_s, rel=0.05, abs=1.0)


def test_progress_on_a_terminal_is_a_bar(monkeypatch):
    import io

    from biris import _progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    clock = [0.0]
    monkeypatch.setattr(_progress.time, "perf_counter", lambda: clock[0])
    out = Terminal()
    progress = _progress.RunProgress(1000, stream=out)
    assert progress.tty
    for step in range(1, 501):
        clock[0] += 0.01
        progress(step, 100.0)
    progress.evaluated(500, 100.0, "-3.5")
    clock[0] += 5.0
    progress.close(1000, 100.0)
    text = out.getvalue()
    assert "1000/1000" in text and "100 steps/s" in text and "last eval -3.5" in text
    assert "\x1b[" in text  # drawn with terminal control codes


def test_tensorboard_training_scalars_every_log_every_steps(tmp_path):
    pytest.importorskip("tensorboardX")
    for algo in ("sac", "td3"):
        folder = tmp_path / algo
        cfg = make_config(algo, "uniform", 0.05, **TINY)
        trainer = Trainer(cfg, tensorboard_dir=folder, log_every=60)
        trainer.run()
        scalars = read_scalars(folder / "seed_0")
        steps = {t: sorted(s for tag, s, _ in scalars if tag == t) for t, _, _ in scalars}
        # learning starts at step 64 (the warm-up): losses from the log at 120 on
        for tag in ("train/critic_loss", "train/actor_loss", "train/biris_penalty"):
            assert steps[tag] == [120, 180, 240], (algo, tag)
        assert steps["reuse/error"] == steps["reuse/ci_high"] == [120, 240]
        returns = [v for t, _, v in scalars if t == "train/episode_return"]
        finished = trainer.train_returns[0]
        assert returns and np.isfinite(returns).all() and len(returns) <= len(finished)
        assert min(finished) - 1e-4 <= min(returns) and max(returns) <= max(finished) + 1e-4
    with pytest.raises(ValueError, match="log_every must be an integer >= 1"):
        Trainer(cfg, log_every=0)


def test_a_seed_warns_once_when_its_two_reuse_errors_disagree_in_sign():
    import warnings

    trainer = Trainer(make_config("sac", "uniform", 0.0, seeds=2, **TINY))
    with pytest.warns(ReuseErrorSignWarning, match=r"seed 1, step 0: reuse error -3 .* 2 over"):
        trainer.evaluator.warn_on_sign(
            {"reuse_error": np.array([1.0, -3.0]), "reuse_error_init": [2.0, 2.0]}, trainer.step
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trainer.evaluator.warn_on_sign(
            {"reuse_error": np.array([1.0, -3.0]), "reuse_error_init": [2.0, 2.0]}, trainer.step
        )
        trainer.evaluator.warn_on_sign(
            {"reuse_error": np.array([np.nan, 1.0]), "reuse_error_init": [2.0, 2.0]}, trainer.step
        )
