"""Opt-in (``--runslow`` or ``BIRIS_RUNSLOW=1``): SAC and TD3 actually learn InvertedPendulum."""

import pytest

from biris.agents import make_config, train


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_inverted_pendulum_reaches_900_within_30k_steps(algo, monkeypatch):
    monkeypatch.setenv("BIRIS_FAST_COMPILE", "0")  # full optimisation: this run is long
    cfg = make_config(algo, env="InvertedPendulum-v5", steps=30_000, warmup=1_000)
    result = train(cfg)
    best = result.curves["return_mean"].max()
    assert best >= 900, f"{algo}: best evaluation {best:.1f} < 900 within 30k steps"
