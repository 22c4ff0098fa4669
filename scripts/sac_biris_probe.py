"""Where SAC+BIRIS's ratio goes as a run proceeds (docs/results.md, "SAC+BIRIS collapse").

Trains one SAC+BIRIS seed without test episodes and, at each stop, scores 8,192 stored
transitions (drawn with a fixed generator) under the current actor:

- the pre-tanh mean |mu| and log-std of the actor on the stored states, per action dimension;
- the BIRIS penalty |ratio - 1| over the sample, its largest log-ratio, and the share of the
  penalty that comes from stored actions with a coordinate beyond +-0.999 (the box's edge);
- where the clip binds: the share of the sample with log pi_hat below beta (the denominator
  is then e^beta) and above 0 (the denominator is then 1), and the median log-ratio;
- the fraction of the last 2,000 stored actions with a coordinate beyond +-0.999.

The ratio is computed as the run computes it (``--space``). The run is deterministic on a
given machine, so the same command prints the same table.

    python scripts/sac_biris_probe.py --space action --stops 30000 34000 38000 39000 40000
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import tyro


@dataclass
class Args:
    space: Literal["action", "pre-tanh"] = "action"
    """--biris-space of the run (and of the ratio printed)."""
    clip: bool = True
    """Clip log pi_hat to [beta, 0] (the paper's formula); --no-clip: the plain ratio."""
    alpha: float = 0.05
    """BIRIS weight."""
    env: str = "HalfCheetah-v5"
    seed: int = 0
    stops: tuple[int, ...] = (30000, 34000, 36000, 37000, 38000, 39000, 40000, 42000, 44000)
    """Steps at which to score the buffer (increasing)."""
    sample: int = 8192
    """Stored transitions scored at each stop."""


def main(args: Args) -> None:
    import jax
    import jax.numpy as jnp

    from biris.agents import Trainer, make_config
    from biris.agents.networks import GaussianActor
    from biris.agents.sac import sac_biris_log_densities
    from biris.regularizers import sac_log_ratio

    if list(args.stops) != sorted(args.stops) or args.stops[0] < 1:
        raise SystemExit(f"--stops must be increasing positive steps, got {args.stops}")
    cfg = make_config(
        "sac",
        env=args.env,
        biris_alpha=args.alpha,
        biris_space=args.space,
        biris_clip=args.clip,
        steps=args.stops[-1],
        eval_every=10**9,
        seed=args.seed,
    )
    trainer = Trainer(cfg)
    net = GaussianActor(cfg.hidden, trainer.buffers[0].action.shape[-1])
    beta = cfg.biris_beta
    np.set_printoptions(precision=2, suppress=True, linewidth=200)
    clip = f"clip in {args.space} space" if args.clip else "no clip"
    print(
        f"SAC+BIRIS alpha {args.alpha}, {clip}, {args.env}, seed "
        f"{args.seed}; {args.sample} stored transitions scored at each stop"
    )
    for stop in args.stops:
        trainer.run(until=stop)
        buf = trainer.buffers[0]
        n = len(buf)
        idx = np.random.default_rng(0).integers(0, n, args.sample)
        obs, act = jnp.asarray(buf.obs[idx]), jnp.asarray(buf.action[idx])
        actor = jax.tree.map(lambda x: x[0], trainer.state.actor)
        mean, log_std = net.apply(actor, obs)
        log_pi, log_hat = sac_biris_log_densities(
            mean, log_std, act, jnp.asarray(buf.behavior_logp[idx]), args.space
        )  # as the run's actor loss computes them
        log_ratio = np.asarray(sac_log_ratio(log_pi, log_hat, beta=beta, clip=args.clip))
        log_hat = np.asarray(log_hat)
        penalty = np.abs(np.expm1(np.minimum(log_ratio, 80.0)))
        edge = (np.abs(buf.action[idx]) > 0.999).any(axis=1)
        recent = np.abs(buf.action[max(n - 2000, 0) : n]) > 0.999
        print(
            f"step {stop}: |mu| per dim {np.abs(np.asarray(mean)).mean(0)}, "
            f"log-std per dim {np.asarray(log_std).mean(0)}"
        )
        print(
            f"    penalty {penalty.mean():.3g}, largest log-ratio {log_ratio.max():.1f}, "
            f"share from edge actions {penalty[edge].sum() / penalty.sum():.2f}, "
            f"last 2,000 actions at the edge {recent.any(axis=1).mean():.3f}"
        )
        print(
            f"    log pi_hat < beta in {np.mean(log_hat < beta):.3f} of the sample, > 0 in "
            f"{np.mean(log_hat > 0):.3f}; median log-ratio {np.median(log_ratio):.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main(tyro.cli(Args))
