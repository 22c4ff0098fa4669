"""The benchmark peers (SBX, SB3) built with our hyperparameters, for the bench scripts.

Benchmark-only dependencies (the ``bench`` extra): import this module only where they are
wanted; it raises ImportError when they are not installed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3.common.noise import NormalActionNoise


def peer_model(lib: str, algo: str, env_id: str, warmup: int, seed: int = 0):
    """SBX's or SB3's SAC or TD3 on ``env_id`` with the settings of our configs: 256x256,
    batch 256, buffer 1M, gamma 0.99, tau 0.005, one update per step after ``warmup``
    random steps; SAC lr 1e-3 with a fixed entropy coefficient 0.2; TD3 lr 3e-4,
    exploration noise 0.1, target noise 0.2 clipped at 0.5, actor delay 2."""
    if lib == "sbx":
        import sbx as mod
    else:
        import stable_baselines3 as mod
    env = gym.make(env_id)
    common = dict(
        buffer_size=1_000_000,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        learning_starts=warmup,
        policy_kwargs={"net_arch": [256, 256]},
        seed=seed,
        verbose=0,
    )
    if lib == "sb3":
        common["device"] = "cpu"
    if algo == "sac":
        return mod.SAC("MlpPolicy", env, learning_rate=1e-3, ent_coef=0.2, **common)
    n = env.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(n), 0.1 * np.ones(n))
    return mod.TD3(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        action_noise=noise,
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
        **common,
    )
