"""Timings of the gridworld tables: ``python bench/gridworld_tables.py [task]``.

Prints, for one task (default Empty-16x16): the MDP build time, exact evaluation of one
policy, of a batch of 50 (passed as one array and through ``jax.vmap``) and its
gradient, sampling 50 seeds x m = 50 trajectories from the tables, and the real env's
step rate. Times are after compilation (compile time shown separately), best of 3.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from biris.gridworld.exact import exact_evaluation
from biris.gridworld.mdp import _build, build_mdp
from biris.gridworld.sampling import sample_visit_counts, sample_visit_counts_env


def _time(fn, *args, repeat: int = 3) -> tuple[float, float]:
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def main(task: str = "MiniGrid-Empty-16x16-v0", seeds: int = 50, m: int = 50) -> None:
    t0 = time.perf_counter()
    _build(task, 0, False, 50_000)
    print(f"{task}: build_mdp (uncached) {time.perf_counter() - t0:.2f} s")
    mdp = build_mdp(task)
    n_s, n_a = mdp.n_states, mdp.n_actions
    pis = jax.random.dirichlet(jax.random.key(0), jnp.ones(n_a), (seeds, n_s))
    pi_hat = jnp.full((n_s, n_a), 1.0 / n_a)

    def one(p):
        return exact_evaluation(mdp, p, pi_hat)

    def j_sum(p):
        return exact_evaluation(mdp, p, pi_hat).expected_return.sum()

    rows = [
        ("exact_evaluation, 1 policy", jax.jit(one), pis[0]),
        (f"exact_evaluation, batch of {seeds} (one array)", jax.jit(one), pis),
        (f"exact_evaluation, {seeds} via jax.vmap", jax.jit(jax.vmap(one)), pis),
        ("grad of J (1 policy)", jax.jit(jax.grad(j_sum)), pis[0]),
        (f"grad of sum J, batch of {seeds}", jax.jit(jax.grad(j_sum)), pis),
    ]
    for name, fn, arg in rows:
        first, best = _time(fn, arg)
        print(f"  {name:44s} {best * 1e3:9.1f} ms   (first call {first:.2f} s)")

    keys = jax.random.split(jax.random.key(1), seeds)
    sample = jax.jit(jax.vmap(lambda p, k: sample_visit_counts(mdp, p, m, k)))
    first, best = _time(sample, pis, keys)
    steps = int(sample(pis, keys).lengths.sum())
    print(
        f"  sample_visit_counts, {seeds} seeds x m={m}      {best * 1e3:9.1f} ms   "
        f"(first call {first:.2f} s; {steps} steps, {steps / best / 1e6:.1f} M steps/s)"
    )
    t0 = time.perf_counter()
    buf = sample_visit_counts_env(task, np.asarray(pi_hat, np.float64), 2, seed=0, mdp=mdp)
    dt = time.perf_counter() - t0
    n = int(buf.lengths.sum())
    print(f"  real env (sample_visit_counts_env)           {n / dt:9.0f} steps/s")


if __name__ == "__main__":
    main(*sys.argv[1:2])
