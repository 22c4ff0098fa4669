"""A job kind of one's own: the reuse bias of a softmax policy trained by IS on a logged
bandit buffer, run by `biris sweep` like the built-in kinds.

    PYTHONPATH=examples biris sweep examples/bandit_sweep.toml --store out/bandit.db
    biris report out/bandit.db --out out/bandit

Per seed: m pulls of a uniform behaviour policy over the arms, a softmax policy trained by
gradient ascent on the buffer's IS estimate, then J_hat on the same buffer and the exact J.
The store gets both per seed; the report's plain layout shows their means.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from biris._checks import check_int, check_real
from biris.experiments.kinds import JobResult, Kind


@dataclass(frozen=True)
class BanditParams:
    arm_means: tuple[float, ...] = (0.2, 0.5, 0.8)
    """Bernoulli arms."""
    m: int = 20
    """Pulls in the buffer."""
    steps: int = 50
    """Gradient steps on the IS estimate."""
    lr: float = 0.5


class BanditReuseKind(Kind):
    name = "bandit-reuse"
    version = "1"
    params = BanditParams

    def normalise(self, params: dict) -> dict:
        p = BanditParams(**{**params, "arm_means": tuple(params.get("arm_means", (0.2, 0.5, 0.8)))})
        if len(p.arm_means) < 2:
            raise ValueError(f"arm_means must list at least 2 arms, got {list(p.arm_means)}")
        for mu in p.arm_means:
            check_real("arm_means", mu, low=0.0, high=1.0)
        check_int("m", p.m, minimum=1)
        check_int("steps", p.steps, minimum=0)
        check_real("lr", p.lr, low=0.0, high=100.0)
        return {**dataclasses.asdict(p), "arm_means": list(p.arm_means)}

    def label(self, params: dict) -> str:
        return f"bandit m={params['m']}"

    def run(self, params, seeds, context) -> JobResult:
        means = np.asarray(params["arm_means"])
        k = len(means)
        out = JobResult()
        for i, seed in enumerate(seeds):
            rng = np.random.default_rng(seed)
            arms = rng.integers(0, k, params["m"])  # uniform behaviour policy
            rewards = rng.random(params["m"]) < means[arms]
            theta = np.zeros(k)
            for _ in range(params["steps"]):  # ascend J_hat = mean(pi(a) / (1/k) * r)
                pi = np.exp(theta - theta.max())
                pi /= pi.sum()
                w = pi[arms] * k * rewards
                grad = (w[:, None] * (np.eye(k)[arms] - pi)).mean(axis=0)
                theta += params["lr"] * grad
            pi = np.exp(theta - theta.max())
            pi /= pi.sum()
            j_hat = float(np.mean(pi[arms] * k * rewards))
            out.metrics += [("is", seed, "j_hat", j_hat), ("is", seed, "j", float(pi @ means))]
            context.report((i + 1) / len(seeds), f"seed {seed}")
        return out
