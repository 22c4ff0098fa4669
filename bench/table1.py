"""Time all of Table 1 with biris, and a reference written the way the paper's code works.

Ours: the shipped Table 1 sweep (``biris sweep table1``: one job per (task, m) cell, seeds
and methods batched) over 6 tasks x 3 buffer sizes x 4 methods x 50 seeds (3,600 trained
policies, exact J) into a temporary store, from a cold start (compilation included).

Reference (the paper's design, in JAX with jitted single-network functions so that only
the design differs): one seed after another; buffers from the real gymnasium env with a
CNN pass per step; every gradient step a CNN pass over every stored step of every
trajectory; J from 100 Monte-Carlo episodes of the real env. The whole grid would take
hours, so the reference runs a few (task, m, seed) runs and is extrapolated: per task,
its fastest measured seconds per (method, seed) run at m = ``--ref-m`` (out of
``--ref-seeds`` seeds, so that jit compilation weighs little) times 3 sizes x 4 methods
x 50 seeds. The extrapolation is printed as such. Ours is timed cold.

    python bench/table1.py                 # full grid + reference on every task
    python bench/table1.py --quick         # 5x5 and 8x8, m = 30, 10 seeds (a smoke run)
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import jax
import jax.numpy as jnp
import minigrid  # noqa: F401
import numpy as np
import optax

from biris.experiments.runner import run_sweep
from biris.experiments.store import Store
from biris.experiments.sweep import expand, load_spec
from biris.gridworld import SUPPORTED_TASKS
from biris.gridworld.cell import paper_methods
from biris.gridworld.policy import init_params, make_policy
from biris.gridworld.table1 import TASK_LABELS
from biris.ope import ordinary_is_from_weights, weighted_is_from_weights
from biris.regularizers import biris_penalty_from_weights


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


# ---------------------------------------------------------------- reference, paper-style
NET = make_policy("torch")


@jax.jit
def _probs(params, image):
    return jax.nn.softmax(NET.apply(params, image[None])[0])


def _episode(env, params, rng, record: bool):
    obs, _ = env.reset()
    images, actions, total = [], [], 0.0
    while True:
        p = np.asarray(_probs(params, jnp.asarray(obs["image"])), np.float64)
        if not np.isfinite(p).all():
            raise FloatingPointError("the reference policy's parameters became non-finite")
        a = int(rng.choice(7, p=p / p.sum()))
        if record:
            images.append(obs["image"])
            actions.append(a)
        obs, r, term, trunc, _ = env.step(a)
        total += float(r)
        if term or trunc:
            return images, actions, total


@partial(jax.jit, static_argnames=("estimator", "n_traj"))
def _loss(params, images, actions, traj, logp_hat, returns, alpha, estimator, n_traj):
    logp = jax.nn.log_softmax(NET.apply(params, images))
    step_logp = jnp.take_along_axis(logp, actions[:, None], axis=1)[:, 0]
    log_w = jax.ops.segment_sum(step_logp - logp_hat, traj, num_segments=n_traj + 1)
    real = jnp.arange(n_traj + 1) < n_traj  # the last segment collects the padded steps
    est = ordinary_is_from_weights if estimator == "is" else weighted_is_from_weights
    return -est(log_w, returns, mask=real) + alpha * biris_penalty_from_weights(log_w, mask=real)


def _pad(n: int) -> int:  # bucket stored-step counts so that jit does not recompile per seed
    return 1 << max(8, (n - 1).bit_length())


def reference_run(task: str, m: int, seed: int, methods, n_eval: int = 100) -> float:
    """One seed of one cell, all methods, the paper's way; returns seconds per method."""
    t0 = time.perf_counter()
    env = gym.make(task)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    params0 = jax.tree.map(lambda x: x[0], init_params(NET, [seed]))
    buf = [_episode(env, params0, rng, record=True) for _ in range(m)]
    images = np.concatenate([np.stack(b[0]) for b in buf])
    actions = np.concatenate([b[1] for b in buf]).astype(np.int32)
    traj = np.concatenate([np.full(len(b[1]), i) for i, b in enumerate(buf)]).astype(np.int32)
    returns = jnp.asarray([b[2] for b in buf], jnp.float32)
    n = _pad(len(actions))
    pad = n - len(actions)  # padded steps go to a dummy trajectory m (not in the estimate)
    images = jnp.asarray(np.concatenate([images, np.zeros((pad, 7, 7, 3), np.uint8)]))
    actions = jnp.asarray(np.concatenate([actions, np.zeros(pad, np.int32)]))
    traj = jnp.asarray(np.concatenate([traj, np.full(pad, m, np.int32)]))
    logp_hat = jnp.take_along_axis(
        jax.nn.log_softmax(NET.apply(params0, images)), actions[:, None], axis=1
    )[:, 0]
    for mt in methods:
        params = params0
        adam = optax.adam(mt.lr)
        state = adam.init(params)
        grad = jax.grad(
            lambda p, mt=mt: _loss(
                p,
                images,
                actions,
                traj,
                logp_hat,
                jnp.concatenate([returns, jnp.zeros(1)]),
                mt.alpha,
                mt.estimator,
                m,
            )
        )
        for _ in range(mt.steps):
            updates, state = adam.update(grad(params), state, params)
            params = optax.apply_updates(params, updates)
        j = np.mean([_episode(env, params, rng, record=False)[2] for _ in range(n_eval)])
        assert np.isfinite(j)
    env.close()
    return (time.perf_counter() - t0) / len(methods)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="5x5 and 8x8, m=30, 10 seeds")
    ap.add_argument(
        "--tasks",
        nargs="+",
        default=None,
        help="MiniGrid task ids (default: the six of Table 1; --quick: 5x5, 8x8)",
    )
    ap.add_argument(
        "--ref-m",
        type=int,
        default=None,
        help="buffer size of the reference runs (default: the middle size ours "
        "runs, so both time the same cells)",
    )
    ap.add_argument("--ref-seeds", type=int, default=2, help="reference seeds per task")
    args = ap.parse_args(argv)
    quick_tasks = ("MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0")
    tasks = tuple(args.tasks) if args.tasks else quick_tasks if args.quick else SUPPORTED_TASKS
    sizes = (30,) if args.quick else (30, 40, 50)
    ref_m = sizes[len(sizes) // 2] if args.ref_m is None else args.ref_m
    n_seeds = 10 if args.quick else 50
    methods = paper_methods()
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform}, {len(tasks)} tasks x "
        f"{len(sizes)} sizes x {len(methods)} methods x {n_seeds} seeds",
        flush=True,
    )

    base = load_spec(Path(__file__).resolve().parents[1] / "sweeps" / "table1.toml")
    ours, ref = {}, {}
    with tempfile.TemporaryDirectory() as tmp, Store(Path(tmp) / "s.db") as store:
        for task in tasks:  # one sweep per task, so that each task has its own time
            spec = {
                **base,
                "name": f"bench-{task}",
                "grid": {"task": [task], "m": list(sizes)},
                "seeds": n_seeds,
                "seed_group": n_seeds,
            }
            t0 = time.perf_counter()
            outcome = run_sweep(expand(spec), store, workers=1, progress=False)
            ours[task] = time.perf_counter() - t0
            assert not outcome.failed, outcome.summary()
            print(
                f"  ours {TASK_LABELS.get(task, task)}: {len(sizes) * len(methods) * n_seeds} "
                f"trained policies in {ours[task]:.1f} s (cold for the first task)",
                flush=True,
            )
    runs = len(tasks) * len(sizes) * len(methods) * n_seeds
    total_ours = sum(ours.values())
    print(
        f"ours: {runs} trained policies (exact J) in {total_ours:.1f} s, "
        f"peak RSS {peak_rss_gib():.2f} GiB",
        flush=True,
    )
    for task in tasks:
        per_run = [reference_run(task, ref_m, s, methods) for s in range(args.ref_seeds)]
        sec = float(np.min(per_run))  # the fastest seed: the least compile time in it
        ref[task] = sec * len(sizes) * len(methods) * n_seeds
        print(
            f"  reference {TASK_LABELS.get(task, task)}: {sec:.2f} s per (method, seed) run "
            f"at m={ref_m} -> {ref[task]:.0f} s for its {len(sizes) * len(methods) * n_seeds} "
            f"runs (extrapolated); ratio reference / ours {ref[task] / ours[task]:.0f}x",
            flush=True,
        )
    print(
        f"reference (extrapolated from the fastest of {args.ref_seeds} seed(s) per task, "
        f"so mostly compiled; ours is timed cold): {sum(ref.values()):.0f} s"
    )
    print(f"ratio reference / ours: {sum(ref.values()) / total_ours:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
