"""Training throughput of biris's SAC/TD3 against SBX and SB3, on one CPU machine.

Every contender is built and warmed up first (the same random warm-up, compilation
excluded), then measured in ``--rounds`` rounds of ``--window`` environment steps each,
contenders taking turns within a round (in a rotating order), so that a slow spell of a
shared machine hits all of them alike. Printed: the median steps/s of each, and ratios
as the median over rounds of the ratio within a round (min-max over rounds beside it).
HalfCheetah-v5, batch 256, 256x256 MLPs, one update per step:

- ``bare``: the training loop's own compiled step (update + next action) on a fixed
  batch, called back to back (no environment, no buffer): the limit of these networks
  and programs on this CPU; with BIRIS too;
- ``ours``: the full training loop (environment, buffer, update, action) for SAC and TD3,
  each also with BIRIS and with PER;
- ``sbx`` / ``sb3``: the same algorithms and hyperparameters in SBX and Stable-Baselines3
  (skipped with a note when not installed: they are benchmark-only dependencies);
- ``sbx bare``: SBX's own compiled update and action programs on a fixed batch, called
  back to back: what ``bare`` is for us, so ``bare / sbx bare`` compares the compiled
  updates alone and ``sbx / sbx bare`` shows what SBX's loop costs it;
- seeds: SAC with 2 seeds batched in one process, against one seed alone and against two
  independent single-seed processes running at once (the most any sharing of this
  machine's cores can give);
- the memory of a 1M-transition Humanoid-v5 buffer (obs 348).

Usage: ``python bench/sac_throughput.py [--rounds 5 --window 300 --warmup 1000 --no-peers]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import time

import jax
import numpy as np

from biris.agents import Batch, Trainer, make_config
from biris.buffers import ReplayBuffer


class Bare:
    """The loop's own compiled programs on a fixed device-resident batch."""

    def __init__(self, cfg):
        self.trainer = trainer = Trainer(cfg)
        trainer.run(until=cfg.warmup + 2)  # compiles the programs
        samples = [buf.sample(cfg.batch_size) for buf in trainer.buffers]
        self.batch = jax.device_put(
            Batch(
                *(np.stack([s[0][k] for s in samples]) for k in range(6)),
                weight=np.stack([s[2] for s in samples]),
            )
        )
        self.state, self.keys = trainer.state, trainer.keys
        self.obs = jax.device_put(trainer.obs)
        self.u = 0
        self.window(4)  # both TD3 programs warm

    def window(self, n: int) -> float:
        """Updates per second over ``n`` updates."""
        t = time.perf_counter()
        for _ in range(n):
            step = self.trainer._steps[self.trainer.agent.is_actor_step(self.u)]
            self.state, self.keys, action, _, _ = step(self.state, self.batch, self.obs, self.keys)
            np.asarray(action)  # the loop needs the action every step
            self.u += 1
        return n / (time.perf_counter() - t)


class Ours:
    """The full training loop, measured window by window after warm-up and compilation."""

    def __init__(self, cfg):
        self.trainer = Trainer(cfg)
        self.trainer.run(until=cfg.warmup + 50)

    def window(self, n: int) -> float:
        t = time.perf_counter()
        self.trainer.run(until=self.trainer.step + n)
        return n / (time.perf_counter() - t)


class Peer:
    """SBX or SB3 with our hyperparameters, ``learn`` continued window by window."""

    def __init__(self, lib: str, algo: str, env_id: str, warmup: int):
        from _peers import peer_model

        self.model = peer_model(lib, algo, env_id, warmup)
        self.model.learn(total_timesteps=warmup + 50)

    def window(self, n: int) -> float:
        t = time.perf_counter()
        self.model.learn(total_timesteps=n, reset_num_timesteps=False)
        return n / (time.perf_counter() - t)


class PeerBare:
    """SBX's own compiled update (``_train``, one gradient step) and its action program on a
    fixed batch, called back to back: SBX's counterpart of ``bare``."""

    def __init__(self, algo: str, env_id: str, warmup: int):
        from _peers import peer_model

        self.algo, self.model = algo, peer_model("sbx", algo, env_id, warmup)
        self.model.learn(total_timesteps=warmup + 50)
        s = self.model.replay_buffer.sample(256)
        gamma = np.full((256,), self.model.gamma, dtype=np.float32)
        from sbx.common.type_aliases import ReplayBufferSamplesNp

        self.data = ReplayBufferSamplesNp(
            s.observations.numpy(),
            s.actions.numpy(),
            s.next_observations.numpy(),
            s.dones.numpy().flatten(),
            s.rewards.numpy().flatten(),
            gamma,
        )
        self.obs = s.observations.numpy()[:1]
        self.u = 0
        self.window(4)  # compiled, both actor-delay branches

    def window(self, n: int) -> float:
        m, pol = self.model, self.model.policy
        t = time.perf_counter()
        for _ in range(n):
            off = (self.u + 1) % m.policy_delay
            if self.algo == "sac":
                pol.qf_state, pol.actor_state, m.ent_coef_state, m.key, _ = m._train(
                    m.tau,
                    m.target_entropy,
                    1,
                    self.data,
                    m.policy_delay,
                    off,
                    pol.qf_state,
                    pol.actor_state,
                    m.ent_coef_state,
                    m.key,
                )
                m.key, k = jax.random.split(m.key)
                np.asarray(pol.sample_action(pol.actor_state, self.obs, k))
            else:
                pol.qf_state, pol.actor_state, m.key, _ = m._train(
                    m.tau,
                    1,
                    self.data,
                    m.policy_delay,
                    off,
                    m.target_policy_noise,
                    m.target_noise_clip,
                    pol.qf_state,
                    pol.actor_state,
                    m.key,
                )
                np.asarray(pol.select_action(pol.actor_state, self.obs))
            self.u += 1
        return n / (time.perf_counter() - t)


def peers_available() -> bool:
    try:
        import sbx  # noqa: F401
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


def measure(contenders: dict, rounds: int, window: int) -> dict[str, list[float]]:
    """Rates of every contender, round by round, in a rotating order."""
    names = list(contenders)
    rates = {name: [] for name in names}
    for r in range(rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            rates[name].append(contenders[name].window(window))
    return rates


def ratio(rates, a: str, b: str) -> str:
    """Median over rounds of rate(a) / rate(b) within a round, with its min-max."""
    rs = [x / y for x, y in zip(rates[a], rates[b])]
    return f"{statistics.median(rs):.2f}x (rounds {min(rs):.2f}-{max(rs):.2f})"


def _lone_seed(cfg, window, barrier, queue):
    ours = Ours(cfg)
    barrier.wait()  # both processes measure at the same time
    queue.put(ours.window(window))


def independent_processes(cfg, window: int) -> list[float]:
    """Steps/s of each of two single-seed trainings running at once in two processes."""
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_lone_seed, args=(cfg, window, barrier, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    out = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return out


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
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--window", type=int, default=300, help="env steps (or updates) per window")
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--no-peers", action="store_true", help="skip SBX and SB3")
    args = p.parse_args()
    total = args.warmup + 100 + 2 * args.rounds * args.window
    fields = dict(env=args.env, steps=total, warmup=args.warmup, eval_every=10**9)
    platform = jax.devices()[0].platform
    peers = not args.no_peers and peers_available()
    print(
        f"{args.env}, batch 256, 256x256, {args.warmup} warm-up steps, {args.rounds} rounds "
        f"of {args.window} steps, {os.cpu_count()} CPUs, jax {jax.__version__} on {platform}"
        + ("" if peers else "; SBX/SB3 not run (not installed, or --no-peers)")
    )

    for algo in ("sac", "td3"):
        base, biris = make_config(algo, **fields), make_config(algo, biris_alpha=0.05, **fields)
        contenders = {
            "bare": Bare(base),
            "bare+BIRIS": Bare(biris),
            "ours": Ours(base),
            "ours+BIRIS": Ours(biris),
            "ours+PER": Ours(make_config(algo, "per", **fields)),
        }
        if peers:
            for lib in ("sbx", "sb3"):
                contenders[lib] = Peer(lib, algo, args.env, args.warmup)
            contenders["sbx bare"] = PeerBare(algo, args.env, args.warmup)
        rates = measure(contenders, args.rounds, args.window)
        print(f"\n{algo.upper()}  (median steps/s; bare: updates/s)")
        for name, r in rates.items():
            print(f"  {name:<11} {statistics.median(r):6.1f}")
        print(f"  ours / bare        {ratio(rates, 'ours', 'bare')}   (goal >= 0.90)")
        print(f"  bare+BIRIS time    {ratio(rates, 'bare', 'bare+BIRIS')}   (goal <= 1.10)")
        print(f"  ours+BIRIS time    {ratio(rates, 'ours', 'ours+BIRIS')}")
        print(f"  ours+PER time      {ratio(rates, 'ours', 'ours+PER')}   (goal <= 1.25)")
        if peers:
            print(f"  ours / sbx         {ratio(rates, 'ours', 'sbx')}   (goal >= 1.30)")
            print(f"  ours / sb3         {ratio(rates, 'ours', 'sb3')}")
            print(
                f"  bare / sbx         {ratio(rates, 'bare', 'sbx')}   (ours / sbx if our "
                "loop cost nothing)"
            )
            print(
                f"  bare / sbx bare    {ratio(rates, 'bare', 'sbx bare')}   (compiled update "
                "against compiled update)"
            )
            print(
                f"  sbx / sbx bare     {ratio(rates, 'sbx', 'sbx bare')}   (SBX's loop "
                "against its own update)"
            )

    seeds = {
        "1 seed": Ours(make_config("sac", **fields)),
        "2 seeds batched": Ours(make_config("sac", seeds=2, **fields)),
    }
    rates = measure(seeds, args.rounds, args.window)
    one, two = (statistics.median(r) for r in rates.values())
    apart = independent_processes(make_config("sac", **fields), args.rounds * args.window)
    print(
        f"\nSAC seeds: 1 seed alone {one:.1f} steps/s; 2 seeds batched {two:.1f} per seed "
        f"({two / one - 1:+.1%} per seed, goal >= -10%); 2 independent processes at once "
        f"{np.mean(apart):.1f} per seed ({np.mean(apart) / one - 1:+.1%} per seed: the "
        "most two seeds can get from this machine)"
    )
    declared, resident = humanoid_buffer_memory()
    print(
        f"Humanoid-v5 buffer, 1M transitions: {declared / 2**30:.2f} GiB declared, "
        f"{resident / 2**30:.2f} GiB resident once full (goal <= 3 GiB)"
    )


if __name__ == "__main__":
    main()
