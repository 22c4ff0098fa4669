"""Learning check against a peer: SBX's SAC or TD3 with our hyperparameters on one task.

Trains SBX (a benchmark-only dependency: the ``bench`` extra) with the settings of our
reduced sweeps (256x256, batch 256, lr 1e-3 for SAC and 3e-4 for TD3, fixed entropy
coefficient 0.2, one update per step, the given random warm-up) and prints the mean
deterministic test return every ``--eval-every`` steps, the same protocol as
``biris train``, so a learning curve of ours can be set beside it at equal steps.

Usage: ``python bench/peer_learning.py [--algo sac --env HalfCheetah-v5 --steps 30000
--warmup 5000 --seed 0]``.
"""

from __future__ import annotations

import argparse


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=("sac", "td3"), default="sac")
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--steps", type=int, default=30_000)
    p.add_argument("--warmup", type=int, default=5_000)
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    try:
        import gymnasium as gym
        from _peers import peer_model
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.evaluation import evaluate_policy
    except ImportError:
        raise SystemExit("needs the bench extra: pip install torch==2.13.0 -e '.[bench]'") from None

    model = peer_model("sbx", args.algo, args.env, args.warmup, args.seed)
    eval_env = gym.make(args.env)

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0:
                mean, std = evaluate_policy(
                    self.model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True
                )
                print(
                    f"sbx {args.algo} {args.env} seed {args.seed} step {self.num_timesteps}: "
                    f"test return {mean:.1f} +- {std:.1f}",
                    flush=True,
                )
            return True

    model.learn(args.steps, callback=Evaluate())


if __name__ == "__main__":
    main()
