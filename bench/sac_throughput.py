"""Training throughput of biris's SAC/TD3 against SBX and SB3, on one CPU machine.

Runs, in one process and for the same number of environment steps after the same random
warm-up (HalfCheetah-v5, batch 256, 256x256 MLPs, one update per step):

- ``bare``: the training loop's own compiled step (update + next action) on a fixed
  batch, called back to back (no environment, no buffer): the limit of these networks
  and programs on this CPU;
- ``ours``: the full training loop (environment, buffer, update, action) for SAC, TD3,
  each with BIRIS and with PER, and SAC with 2 seeds batched;
- ``sbx`` / ``sb3``: the same algorithms and hyperparameters in SBX and Stable-Baselines3
  (skipped with a note when not installed: they are benchmark-only dependencies);
- the memory of a 1M-transition Humanoid-v5 buffer (obs 348).

Usage: ``python bench/sac_throughput.py [--steps 3000 --warmup 1000 --no-peers]``.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np

from biris.agents import Batch, Trainer, make_config
from biris.buffers import ReplayBuffer


def bare_update_ms(cfg, n_updates: int) -> float:
    """Milliseconds per step of the loop's own compiled programs (update + next action) on a
    fixed device-resident batch, called back to back: no environment, no buffer."""
    trainer = Trainer(cfg)
    trainer.run(until=cfg.resolve().warmup + 2)  # compiles the programs
    samples = [buf.sample(cfg.batch_size) for buf in trainer.buffers]
    batch = jax.device_put(
        Batch(
            *(np.stack([s[0][k] for s in samples]) for k in range(6)),
            weight=np.stack([s[2] for s in samples]),
        )
    )
    state, keys, obs = trainer.state, trainer.keys, jax.device_put(trainer.obs)
    for u in range(4):  # both TD3 programs warm
        step = trainer._steps[trainer.agent.is_actor_step(u)]
        state, keys, action, _, _ = step(state, batch, obs, keys)
    np.asarray(action)
    t = time.perf_counter()
    for u in range(n_updates):
        step = trainer._steps[trainer.agent.is_actor_step(u)]
        state, keys, action, _, _ = step(state, batch, obs, keys)
        np.asarray(action)  # the loop needs the action every step
    return (time.perf_counter() - t) / n_updates * 1e3


def ours_steps_per_s(cfg) -> float:
    """Steady-state environment steps per second per seed of the full training loop."""
    trainer = Trainer(cfg)
    start = cfg.resolve().warmup + 50  # warm-up and compilation excluded
    trainer.run(until=start)
    t = time.perf_counter()
    trainer.run(until=cfg.steps - 1)  # stops before the final evaluation
    return (cfg.steps - 1 - start) / (time.perf_counter() - t)


def peer_steps_per_s(lib: str, algo: str, env_id: str, steps: int, warmup: int):
    """SBX or SB3 with our hyperparameters; None when the library is not installed."""
    try:
        if lib == "sbx":
            import sbx as mod
        else:
            import stable_baselines3 as mod
        import gymnasium as gym
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        return None

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = None

        def _on_step(self) -> bool:
            if self.num_timesteps == warmup + 50:
                self.t0 = time.perf_counter()
            return True

    env = gym.make(env_id)
    common = dict(
        buffer_size=1_000_000, batch_size=256, tau=0.005, gamma=0.99, train_freq=1,
        gradient_steps=1, learning_starts=warmup, policy_kwargs={"net_arch": [256, 256]},
        seed=0, verbose=0,
    )  # fmt: skip
    if lib == "sb3":
        common["device"] = "cpu"
    if algo == "sac":
        model = mod.SAC("MlpPolicy", env, learning_rate=1e-3, ent_coef=0.2, **common)
    else:
        n = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n), 0.1 * np.ones(n))
        model = mod.TD3(
            "MlpPolicy", env, learning_rate=3e-4, action_noise=noise, policy_delay=2,
            target_policy_noise=0.2, target_noise_clip=0.5, **common,
        )  # fmt: skip
    clock = Clock()
    model.learn(total_timesteps=steps - 1, callback=clock)
    return (steps - 1 - warmup - 50) / (time.perf_counter() - clock.t0)


def rss_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def humanoid_buffer_memory() -> tuple[int, int]:
    """(bytes the 1M Humanoid buffer declares, resident memory it adds once full)."""
    before = rss_bytes()
    buf = ReplayBuffer(1_000_000, 348, 17, np.random.default_rng(0))
    for name in ("obs", "next_obs", "action", "reward", "terminated", "behavior_logp"):
        getattr(buf, name)[...] = 1.0  # touch every page, as a full buffer would
    return buf.nbytes, rss_bytes() - before


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--steps", type=int, default=3000, help="env steps per run (warm-up incl.)")
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--bare-updates", type=int, default=400)
    p.add_argument("--no-peers", action="store_true", help="skip SBX and SB3")
    args = p.parse_args()
    fields = dict(env=args.env, steps=args.steps, warmup=args.warmup, eval_every=10**9)
    platform = jax.devices()[0].platform
    print(f"{args.env}, batch 256, 256x256, {args.steps} steps ({args.warmup} warm-up), "
          f"{os.cpu_count()} CPUs, jax {jax.__version__} on {platform}")  # fmt: skip

    rows = []
    for algo in ("sac", "td3"):
        base = make_config(algo, **fields)
        bare = bare_update_ms(base, args.bare_updates)
        biris_cfg = make_config(algo, biris_alpha=0.05, **fields)
        bare_biris = bare_update_ms(biris_cfg, args.bare_updates)
        ours = ours_steps_per_s(base)
        ours_biris = ours_steps_per_s(biris_cfg)
        ours_per = ours_steps_per_s(make_config(algo, "per", **fields))
        peers = {}
        for lib in ("sbx", "sb3"):
            peers[lib] = (
                None
                if args.no_peers
                else peer_steps_per_s(lib, algo, args.env, args.steps, args.warmup)
            )
        rows.append((algo, bare, bare_biris, ours, ours_biris, ours_per, peers))
        print(f"\n{algo.upper()}")
        print(f"  bare update        {bare:6.2f} ms  = {1e3 / bare:6.1f} updates/s")
        print(f"  bare update+BIRIS  {bare_biris:6.2f} ms  ({bare_biris / bare - 1:+.1%})")
        print(f"  ours               {ours:6.1f} steps/s = {ours * bare / 1e3:.1%} of bare rate")
        print(f"  ours +BIRIS        {ours_biris:6.1f} steps/s ({ours / ours_biris - 1:+.1%} time)")
        print(f"  ours +PER          {ours_per:6.1f} steps/s ({ours / ours_per - 1:+.1%} time)")
        for lib, v in peers.items():
            if v is None:
                print(f"  {lib:<18} not run (not installed, or --no-peers)")
            else:
                print(f"  {lib:<18} {v:6.1f} steps/s; ours / {lib} = {ours / v:.2f}x")

    one = ours_steps_per_s(make_config("sac", **fields))
    two = ours_steps_per_s(make_config("sac", seeds=2, **fields))
    print(f"\nSAC, 2 seeds batched: {two:.1f} steps/s per seed vs {one:.1f} alone "
          f"({two / one - 1:+.1%} per seed; {2 * two / one:.2f}x total)")  # fmt: skip
    declared, resident = humanoid_buffer_memory()
    print(f"Humanoid-v5 buffer, 1M transitions: {declared / 2**30:.2f} GiB declared, "
          f"{resident / 2**30:.2f} GiB resident once full")  # fmt: skip


if __name__ == "__main__":
    main()
